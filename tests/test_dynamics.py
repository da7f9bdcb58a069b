"""Dynamics: damping fit, exact propagators, spectral bound, stop-test bound, modal target, rigid part."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from modalmorph.dynamics.rigid import fit_rigid
from modalmorph.dynamics.superposition import (P3, XI, XI_DOT, amplitude, damping, expm_stack,
                                               initial_state, march, propagators, ramp_time,
                                               rayleigh_coefficients, settle, spectral_radius,
                                               system_matrices)
from modalmorph.dynamics.target import conditioned_target, robust_weights
from modalmorph.options import DEFAULTS


def test_rayleigh_hits_both_target_ratios():
    lam = np.linspace(0.5, 40.0, 30)
    a, b = rayleigh_coefficients(lam, 2.0, (0.1, 0.6))
    c = a + b * lam
    zeta = c / (2 * np.sqrt(lam + 2.0))
    assert zeta[0] == pytest.approx(0.1) and zeta[-1] == pytest.approx(0.6)
    assert np.all(c > 0)


def test_damping_below_the_band_takes_the_low_ratio():
    band = np.array([1.0, 5.0, 40.0])
    lam = np.array([0.0, 0.3, 1.0, 40.0])
    c = damping(lam, band, 2.0, (0.2, 0.9))
    zeta = c / (2 * np.sqrt(lam + 2.0))
    np.testing.assert_allclose(zeta, [0.2, 0.2, 0.2, 0.9])


def _rhs(kappa, c, tau):
    def f(t, z):
        xi, v, p1, p2, p3 = z
        return [v, -kappa * xi - c * v + kappa * p3, (1 - p1) / tau, (p1 - p2) / tau, (p2 - p3) / tau]
    return f


@pytest.mark.parametrize("kappa, c", [(3.0, 0.4), (2.0, 8.0), (50.0, 0.1)])
def test_propagator_is_the_exact_solution_with_the_onset(kappa, c):
    tau, t = 1.7, 2.3
    z0 = np.array([0.2, -0.5, 0.1, 0.05, 0.0, 1.0])
    P = propagators(np.array([kappa]), np.array([c]), tau, t)[0]
    sol = solve_ivp(_rhs(kappa, c, tau), (0, t), z0[:5], rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose((P @ z0)[:5], sol.y[:, -1], atol=1e-8)


def test_onset_is_the_third_order_lag():
    tau = ramp_time(2.0)
    t = np.linspace(0, 30, 7)[1:]
    z = np.array([propagators(np.array([3.0]), np.array([1.0]), tau, s)[0] @ initial_state(1, 0, 0)[0]
                  for s in t])
    x = t / tau
    np.testing.assert_allclose(z[:, P3], 1 - np.exp(-x) * (1 + x + x * x / 2), rtol=1e-10)


def test_composed_steps_equal_one_exact_step():
    kappa, c = np.array([2.0, 7.0, 400.0]), np.array([0.5, 3.0, 0.2])
    z0 = initial_state(3, 0.3, -1.0)
    steps = march(propagators(kappa, c, 2.0, 0.37), z0, 20)
    direct = np.einsum("rij,rj->ri", propagators(kappa, c, 2.0, 20 * 0.37), z0)
    np.testing.assert_allclose(steps[-1], direct, atol=1e-12)


@pytest.mark.parametrize("zeta", [0.005, 0.3, 1.0, 3.0])
def test_spectral_radius_is_the_true_bound(zeta):
    kappa = np.array([1.0])
    c = 2 * zeta * np.sqrt(kappa)
    P = propagators(kappa, c, 0.5, 1.0)[0]
    measured = np.max(np.abs(np.linalg.eigvals(P[:5, :5])))
    assert spectral_radius(kappa, c, 0.5, 1.0)[0] == pytest.approx(measured, rel=1e-6)
    if zeta == 3.0:       # overdamped: far above the e^(-c dt / 2) = 0.05 of an underdamped mode
        assert measured > 0.8 > np.exp(-c[0] / 2)


@pytest.mark.parametrize("dt", [0.1, 1.0, 10.0, 1000.0])
def test_propagator_stable_for_any_step_with_default_damping(dt):
    lam = np.concatenate([[0.0, 1e-3], np.geomspace(1.0, 1e6, 200)])
    c = damping(lam, lam[2:], DEFAULTS.k, DEFAULTS.damping)
    radius = spectral_radius(lam + DEFAULTS.k, c, ramp_time(DEFAULTS.k), dt)
    assert np.all(radius < 1.0)
    P = propagators(lam + DEFAULTS.k, c, ramp_time(DEFAULTS.k), dt)
    assert np.all(np.max(np.abs(np.linalg.eigvals(P)), axis=1) <= 1.0 + 1e-12)


def test_undamped_free_motion_conserves_energy():
    """With the load fully on and c = 0, (xi'^2 + kappa (xi - 1)^2) / 2 is invariant; a wrong sign
    of kappa in the system matrix would make it grow."""
    kappa = np.array([5.0])
    z = np.array([[1.4, 0.3, 1.0, 1.0, 1.0, 1.0]])
    energy = lambda z: 0.5 * (z[:, XI_DOT] ** 2 + kappa * (z[:, XI] - 1) ** 2)
    later = march(propagators(kappa, np.zeros(1), 1.0, 0.3), z, 40)
    np.testing.assert_allclose([energy(s)[0] for s in later], energy(z)[0], rtol=1e-10)
    assert system_matrices(kappa, np.zeros(1), 1.0)[0, XI_DOT, XI] == -5.0


@settings(max_examples=40, deadline=None)
@given(st.floats(0.1, 400.0), st.floats(0.0, 3.0), st.floats(-2.0, 2.0), st.floats(-3.0, 3.0),
       st.floats(0.0, 1.0))
def test_amplitude_bounds_every_later_deviation(kappa, zeta, xi, v, p):
    c = 2 * zeta * np.sqrt(kappa)
    z = np.array([[xi, v, p, p ** 1.5, p ** 2, 1.0]])
    later = march(propagators(np.array([kappa]), np.array([c]), 2.0, 0.05), z, 1500)
    assert np.max(np.abs(later[:, 0, XI] - 1.0)) <= amplitude(z, np.array([kappa]))[0] + 1e-9


@pytest.mark.parametrize("zeta", [(0.005, 0.03), (0.7, 1.0)])
def test_settled_means_it_stays_settled(zeta):
    lam = np.array([0.0, 1.0, 3.5, 20.0, 300.0])
    kappa = lam + 2.0
    c = damping(lam, lam[1:], 2.0, zeta)
    z0 = initial_state(lam.size, 0.0, 0.0)
    reach = np.array([0.3, 1.0, 0.5, 0.2, 0.05])
    limit = 0.02
    s = settle(kappa, c, ramp_time(2.0), z0, reach, 1.0, 5000, limit)
    assert s.converged
    later = march(propagators(kappa, c, ramp_time(2.0), 0.25), z0, int(s.time * 4) + 4000)
    after = later[int(s.time * 4):]
    assert np.max(np.abs(after[..., XI] - 1.0) @ reach) <= limit


def test_conditioned_target_equals_least_squares_on_a_well_conditioned_basis():
    rng = np.random.default_rng(0)
    phi, U = rng.standard_normal((40, 6)), rng.standard_normal(40)
    d = conditioned_target(phi, U, np.ones(20), np.linspace(1, 3, 6), alpha=0.0)
    np.testing.assert_allclose(d, np.linalg.lstsq(phi, U, rcond=None)[0], atol=1e-12)


def test_conditioned_target_tames_nearly_dependent_modes():
    rng = np.random.default_rng(1)
    base = rng.standard_normal((40, 5))
    phi = np.column_stack([base, base[:, 0] + 1e-6 * rng.standard_normal(40)])
    lam = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 500.0])
    U = base @ np.ones(5) + 0.01 * rng.standard_normal(40)
    raw = np.linalg.lstsq(phi, U, rcond=None)[0]
    d = conditioned_target(phi, U, np.ones(20), lam)
    assert np.abs(raw).max() > 100 and np.abs(d).max() < 2
    assert np.linalg.norm(phi @ d - U) < 0.1 * np.linalg.norm(U)


@pytest.mark.parametrize("scale", [0.0, 1e-3, 1.0, 40.0, 3e3])
def test_expm_stack_equals_scipy_expm(scale):
    """Every matrix of a stack, small to large norms (0 to 20 squarings), as scipy's expm: random
    non-normal matrices shifted to decay (every eigenvalue's real part below -0.5 of their unit)."""
    from scipy.linalg import expm
    rng = np.random.default_rng(5)
    M = rng.standard_normal((7, 6, 6))
    shift = np.max(np.linalg.eigvals(M).real, axis=1) + 0.5
    A = (M - shift[:, None, None] * np.eye(6)) * scale * np.geomspace(0.1, 10.0, 7)[:, None, None]
    got = expm_stack(A)
    for a, g in zip(A, got):
        want = expm(a)
        np.testing.assert_allclose(g, want, rtol=0, atol=1e-11 * np.abs(want).max())


def _stacked_target(phi, U, weights, lam, alpha=1e-3):
    """The modal target as the stacked least-squares problem [W^1/2 Phi; P] d = [W^1/2 U; 0]."""
    sw = np.sqrt(np.repeat(weights, phi.shape[0] // weights.size))
    A = phi * sw[:, None]
    penalty = np.sqrt(alpha * np.sum(A * A) / phi.shape[1] * np.maximum(lam, 0.0))
    stacked = np.vstack([A, np.diag(penalty)])
    return np.linalg.lstsq(stacked, np.concatenate([U * sw, np.zeros(phi.shape[1])]), rcond=None)[0]


def test_conditioned_target_is_the_stacked_least_squares_solution():
    """The normal equations (Cholesky, one refinement step) give the stacked problem's minimiser:
    modes of a bar model, uneven weights, three rigid modes without penalty."""
    rng = np.random.default_rng(3)
    phi = np.linalg.qr(rng.standard_normal((90, 60)))[0] * np.linspace(1.0, 3.0, 60)
    lam = np.concatenate([np.zeros(3), np.geomspace(1.0, 3e4, 57)])
    weights, U = rng.uniform(0.2, 1.0, 30), rng.standard_normal(90)
    d = conditioned_target(phi, U, weights, lam)
    np.testing.assert_allclose(d, _stacked_target(phi, U, weights, lam), rtol=1e-12, atol=1e-12 * np.abs(d).max())


def test_conditioned_target_of_indistinguishable_modes_is_the_minimum_norm_solution():
    """Two unpenalised modes equal at every weighted node: the normal equations are singular, and
    the target is the stacked problem's minimum-norm solution (they share the coefficient)."""
    rng = np.random.default_rng(4)
    base = rng.standard_normal((40, 4))
    phi = np.column_stack([base, base[:, 0]])
    lam = np.array([0.0, 1.0, 2.0, 3.0, 0.0])
    U = rng.standard_normal(40)
    d = conditioned_target(phi, U, np.ones(20), lam)
    np.testing.assert_allclose(d, _stacked_target(phi, U, np.ones(20), lam), atol=1e-10)
    assert abs(d[0] - d[4]) < 1e-10


def test_robust_weights_reject_the_outlier():
    e = np.concatenate([np.full(30, 0.01), [0.14]])
    w = robust_weights(e)
    assert w[-1] < 0.1 and np.all(w[:-1] > 0.9)


@pytest.mark.parametrize("dim", [2, 3])
def test_rigid_fit_recovers_the_motion_and_interpolates_by_angle(dim):
    rng = np.random.default_rng(dim)
    X = rng.standard_normal((30, dim))
    if dim == 2:
        a = 1.1
        R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    else:
        R = Rotation.from_rotvec([0.4, -0.8, 0.5]).as_matrix()
    Y = X @ R.T + rng.standard_normal(dim)
    rigid = fit_rigid(X, Y, np.ones(30))
    np.testing.assert_allclose(rigid.corotate(Y), X, atol=1e-12)
    np.testing.assert_allclose(rigid.place(np.ones(1), X[None])[0], Y, atol=1e-12)
    half = rigid.place(np.array([0.5]), X[None])[0]
    size = lambda P: np.linalg.norm(P - P.mean(axis=0), axis=1)
    np.testing.assert_allclose(size(half), size(X), atol=1e-12)     # no shrink mid-way


def test_rigid_fit_without_any_trusted_goal_is_refused():
    from modalmorph.errors import ModalMorphError
    X = np.random.default_rng(0).standard_normal((10, 2))
    with pytest.raises(ModalMorphError, match="no model node has a trusted goal"):
        fit_rigid(X, X + 1.0, np.zeros(10))
