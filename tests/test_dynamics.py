"""Dynamics: Rayleigh fit, exactness and stability of the per-mode propagator, convergence."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from modalmorph.dynamics.superposition import integrate, propagators, rayleigh_coefficients
from modalmorph.options import DEFAULTS


def test_rayleigh_hits_both_target_ratios():
    lam = np.linspace(0.5, 40.0, 30)
    a, b = rayleigh_coefficients(lam, 2.0, (0.1, 0.6))
    c = a + b * lam
    zeta = c / (2 * np.sqrt(lam + 2.0))
    assert zeta[0] == pytest.approx(0.1) and zeta[-1] == pytest.approx(0.6)
    assert np.all(c > 0)


def test_propagator_is_the_exact_solution():
    lam, c, k, dt = np.array([3.0]), np.array([0.4]), 2.0, 0.7
    P = propagators(lam, c, k, dt)[0]
    sol = solve_ivp(lambda t, s: [s[1], -c[0] * s[1] - (lam[0] + k) * s[0]], (0, dt), [1.0, -0.5],
                    rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(P @ [1.0, -0.5], sol.y[:, -1], rtol=1e-9)


@pytest.mark.parametrize("dt", [0.1, 1.0, 10.0, 1000.0])
def test_propagator_stable_for_any_step_with_default_damping(dt):
    lam = np.concatenate([[0.0, 1e-3], np.geomspace(1.0, 1e6, 200)])
    a, b = rayleigh_coefficients(lam, DEFAULTS.k, DEFAULTS.damping)
    P = propagators(lam, a + b * lam, DEFAULTS.k, dt)
    radius = np.max(np.abs(np.linalg.eigvals(P)), axis=1)
    assert np.all(radius < 1.0)


def test_undamped_propagator_conserves_energy():
    lam, k, dt = np.array([5.0]), 1.0, 0.3
    P = propagators(lam, np.zeros(1), k, dt)[0]
    assert abs(np.linalg.det(P)) == pytest.approx(1.0)


def test_integration_settles_on_the_modal_target():
    lam = np.array([0.0, 0.0, 1.0, 4.0, 30.0])
    d = np.array([0.5, -1.0, 0.3, 0.2, -0.1])
    traj = integrate(lam, d, 2.0, (0.7, 1.0), 1.0, 200, 0.0, 0.0,
                     settled=lambda x: np.max(np.abs(x - d)) < 1e-8)
    assert traj.converged
    np.testing.assert_allclose(traj.x[0], 0.0)
    np.testing.assert_allclose(traj.x[-1], d, atol=1e-8)


def test_initial_conditions_follow_cx_and_cv():
    lam, d = np.array([1.0, 2.0]), np.array([1.0, -2.0])
    traj = integrate(lam, d, 2.0, (0.7, 1.0), 1e-6, 1, 0.25, 3.0)
    np.testing.assert_allclose(traj.x[0], 0.25 * d)
    np.testing.assert_allclose((traj.x[1] - traj.x[0]) / 1e-6, 3.0 * 0.25 * d, rtol=1e-4)
