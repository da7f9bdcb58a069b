"""Lagrange's equation M U'' + C U' + K U = R by mode superposition, integrated exactly per mode.

In the retained, M-orthonormal modes Phi_r the displacement is U = Phi_r x.  The loads are
R = K D + k M (D - U): the static load that holds the model at the target displacement D, plus a
mass-proportional spring of stiffness k pulling every node towards its target (the paper's
R = k (X2 - Xj), re-evaluated from the current shape; weighting it by the mass makes it independent
of the node count and decouples the modes).  Each mode then obeys

    x'' + c x' + (lambda + k) x = (lambda + k) d,      c = a + b lambda  (Rayleigh damping),

with d the modal target, so every mode settles on the target, the rigid ones included.  With time
in units of 1/omega_1 (omega_1^2 the fundamental elastic eigenvalue) and k in units of omega_1^2,
the result is independent of the coordinate unit and of E and rho (which only set that unit).
Every mode is advanced by the exact propagator exp(A dt) of its 2x2 first-order system (scipy's
expm), which is unconditionally stable: its spectral radius is exp(-c dt / 2) < 1 when damped.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm


@dataclass(frozen=True)
class Trajectory:
    """Modal coordinates x at every step, (n_steps + 1, r), and the times (n_steps + 1,)."""

    x: np.ndarray
    times: np.ndarray
    converged: bool


def rayleigh_coefficients(lam: np.ndarray, k: float, zeta: tuple[float, float]) -> tuple[float, float]:
    """(a, b) of C = a M + b K giving critical-damping ratio zeta[0] at the lowest retained mode and
    zeta[1] at the highest, measured against their loaded frequencies sqrt(lambda + k).

    Between the two ends c = a + b lambda is linear and positive, so no retained mode is undamped.
    """
    lo, hi = float(lam.min()), float(lam.max())
    c_lo = 2.0 * zeta[0] * np.sqrt(lo + k)
    c_hi = 2.0 * zeta[1] * np.sqrt(hi + k)
    if hi - lo <= 1e-12 * max(hi, 1.0):
        return float(c_lo), 0.0
    b = (c_hi - c_lo) / (hi - lo)
    return float(c_lo - b * lo), float(b)


def propagators(lam: np.ndarray, c: np.ndarray, k: float, dt: float) -> np.ndarray:
    """Exact one-step maps (r, 2, 2) of y'' + c y' + (lambda + k) y = 0 for the state (y, y')."""
    A = np.zeros((lam.size, 2, 2))
    A[:, 0, 1] = 1.0
    A[:, 1, 0] = -(lam + k)
    A[:, 1, 1] = -c
    return expm(A * dt)


def integrate(lam: np.ndarray, d: np.ndarray, k: float, zeta: tuple[float, float], dt: float,
              steps: int, cx: float, cv: float, settled=None) -> Trajectory:
    """Modal coordinates from x(0) = cx d, x'(0) = cv x(0) over up to ``steps`` steps of ``dt``.

    Parameters
    ----------
    lam : (r,) array
        Eigenvalues in units of omega_1^2 (rigid ones near 0).
    d : (r,) array
        Modal target displacement.
    settled : callable or None
        ``settled(x) -> bool`` is asked after every step; True stops the integration.
    """
    a, b = rayleigh_coefficients(lam, k, zeta)
    P = propagators(lam, a + b * lam, k, dt)
    x0 = cx * d
    y, v = x0 - d, cv * x0
    xs = [x0]
    converged = False
    for _ in range(steps):
        y, v = P[:, 0, 0] * y + P[:, 0, 1] * v, P[:, 1, 0] * y + P[:, 1, 1] * v
        xs.append(d + y)
        if settled is not None and settled(xs[-1]):
            converged = True
            break
    x = np.asarray(xs)
    return Trajectory(x=x, times=dt * np.arange(x.shape[0]), converged=converged)
