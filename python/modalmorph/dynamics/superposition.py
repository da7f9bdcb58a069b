"""Lagrange's equation M U'' + C U' + K U = R(t) by superposition of generalised coordinates, each
advanced by its exact propagator.

Every generalised coordinate j (the rigid motion's profile, each retained mode, the residual Ritz
vector; see :mod:`modalmorph.dynamics.transition`) is written in units of its own target value,
xi_j = x_j / d_j, and obeys

    xi'' + c_j xi' + kappa_j xi = kappa_j p(t),      kappa_j = lambda_j + k,

with lambda_j its eigenvalue and k the load stiffness (both in units of omega_1^2), c_j its
damping and p(t) the load's onset: the load R = K D^ + k M (D^ - U) is switched on through a
third-order critically damped lag of time constant tau,

    p1' = (1 - p1) / tau,   p2' = (p1 - p2) / tau,   p = p3,   p3' = (p2 - p3) / tau,

p(t) = 1 - e^(-t/tau) (1 + t/tau + t^2 / (2 tau^2)).  A step load makes a lightly damped mode
swing past its target by up to 100 % (the paper's damping, 0.5-3 % of critical, rings for
hundreds of time units); through the lag the ringing of a mode of loaded frequency omega is
attenuated by |H(i omega)| = (1 + omega^2 tau^2)^(-3/2).  tau is :data:`RAMP_PERIODS` over the
slowest loaded frequency sqrt(k) (the rigid motion's), which makes that attenuation at most
:data:`RAMP_ATTENUATION` (0.13 %) for every coordinate (:func:`ramp_time`).  A faster onset
(4.5 / sqrt(k), 0.9 %) left ringing of a few hundredths of a pixel on the Sunnybrook contours
with the paper's damping, enough to cross their pixel-traced zigzags (29 crossings against 13 on
slice 2 of SC-HF-I-07) and to keep them from settling within 100 time units.

The six-state system z = (xi, xi', p1, p2, p3, 1) is linear and time-invariant, so
z(t) = exp(A_j t) z(0) exactly (:func:`expm_stack`: the matrix exponential of every coordinate's
A_j t at once): the state at any time is computed, not interpolated, and composing exp(A dt) n
times is exp(A n dt).

Spectral bound.  The eigenvalues of the (xi, xi') block are mu = -c/2 +- sqrt(c^2/4 - kappa).
Underdamped (c^2 < 4 kappa) the one-step map's spectral radius is e^(-c dt/2); overdamped it is
e^(mu_slow dt) with mu_slow = -c/2 + sqrt(c^2/4 - kappa), closer to 1 than e^(-c dt/2) (at
zeta = 3 and dt = 1 on kappa = 1: 0.84 against 0.05).  The lag adds the triple eigenvalue
e^(-dt/tau).  :func:`spectral_radius` gives the bound; both are < 1 for any dt > 0 when c > 0.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Load onset time constant times the slowest loaded angular frequency sqrt(k).
RAMP_PERIODS = 9.0
#: Largest attenuation of a mode's ringing by the onset lag, (1 + RAMP_PERIODS^2)^(-3/2).
RAMP_ATTENUATION = (1.0 + RAMP_PERIODS ** 2) ** -1.5
#: Initial state (xi, xi', p1, p2, p3, 1) index of each component.
XI, XI_DOT, P1, P2, P3, ONE = range(6)
#: Coefficients b_0 .. b_13 of the degree-13 Pade approximant of exp and the largest 1-norm
#: (5.37) it is used at (Higham 2005, "The scaling and squaring method for the matrix exponential
#: revisited": backward error below the double-precision unit roundoff there).
PADE13 = (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
          129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
          40840800.0, 960960.0, 16380.0, 182.0, 1.0)
THETA13 = 5.371920351148152
#: Time steps of the stop test advanced and bounded together (:func:`settle`).
SETTLE_BLOCK = 32


def rayleigh_coefficients(lam: np.ndarray, k: float, zeta: tuple[float, float]) -> tuple[float, float]:
    """(a, b) of C = a M + b K giving critical-damping ratio zeta[0] at the lowest of ``lam`` and
    zeta[1] at the highest, measured against their loaded frequencies sqrt(lambda + k).

    Between the two ends c = a + b lambda is linear and positive, so no mode of the band is
    undamped.
    """
    lo, hi = float(lam.min()), float(lam.max())
    c_lo = 2.0 * zeta[0] * np.sqrt(lo + k)
    c_hi = 2.0 * zeta[1] * np.sqrt(hi + k)
    if hi - lo <= 1e-12 * max(hi, 1.0):
        return float(c_lo), 0.0
    b = (c_hi - c_lo) / (hi - lo)
    return float(c_lo - b * lo), float(b)


def damping(lam: np.ndarray, band: np.ndarray, k: float, zeta: tuple[float, float]) -> np.ndarray:
    """Damping c_j (units of omega_1) of every coordinate of eigenvalue ``lam`` (units of omega_1^2).

    Rayleigh damping c = a + b lambda fitted to ``zeta`` at the ends of ``band`` (the retained
    elastic eigenvalues, :func:`rayleigh_coefficients`); a coordinate below the band (the rigid
    motion, near-rigid modes) gets the low ratio, c = 2 zeta[0] sqrt(lambda + k), so no
    extrapolation of the line below the band can make it negative.
    """
    lam = np.asarray(lam, dtype=np.float64)
    a, b = rayleigh_coefficients(band, k, zeta)
    low = 2.0 * zeta[0] * np.sqrt(np.maximum(lam, 0.0) + k)
    return np.where(lam < float(band.min()), low, a + b * lam)


def ramp_time(k: float) -> float:
    """Time constant tau of the load's onset (units of 1/omega_1): RAMP_PERIODS / sqrt(k)."""
    return RAMP_PERIODS / float(np.sqrt(k))


def system_matrices(kappa: np.ndarray, c: np.ndarray, tau: float) -> np.ndarray:
    """(r, 6, 6) matrices A_j of z' = A_j z for z = (xi, xi', p1, p2, p3, 1)."""
    r = kappa.size
    A = np.zeros((r, 6, 6))
    A[:, XI, XI_DOT] = 1.0
    A[:, XI_DOT, XI] = -kappa
    A[:, XI_DOT, XI_DOT] = -c
    A[:, XI_DOT, P3] = kappa
    A[:, P1, P1] = A[:, P2, P2] = A[:, P3, P3] = -1.0 / tau
    A[:, P1, ONE] = A[:, P2, P1] = A[:, P3, P2] = 1.0 / tau
    return A


def propagators(kappa: np.ndarray, c: np.ndarray, tau: float, t: float) -> np.ndarray:
    """Exact maps exp(A_j t), (r, 6, 6), of every coordinate over a time t (units of 1/omega_1).

    The xi' row and column are balanced by omega_j = sqrt(kappa_j) before the exponential and
    restored after (exp(D^-1 A D) = D^-1 exp(A) D for D = diag(1, omega_j, 1, 1, 1, 1)): the
    1-norm of A_j t is then that of its loaded frequency, not of its stiffness, which spares the
    Pade approximant of :func:`expm_stack` some 7 squarings on the stiffest modes and keeps it as
    accurate as scipy's ``expm`` (1e-13 of the map's largest entry at kappa = 3e4, t = 50, against
    6e-11 unbalanced).
    """
    omega = np.sqrt(kappa)[:, None]
    A = system_matrices(kappa, c, tau) * float(t)
    A[:, XI_DOT, :] /= omega
    A[:, :, XI_DOT] *= omega
    P = expm_stack(A)
    P[:, XI_DOT, :] *= omega
    P[:, :, XI_DOT] /= omega
    return P


def expm_stack(A: np.ndarray) -> np.ndarray:
    """Matrix exponentials of a stack of square matrices A (r, m, m), dimensionless.

    Scaling and squaring with the degree-13 Pade approximant, every matrix at once: A_j is divided
    by 2^s_j, the smallest power of 2 bringing its 1-norm to :data:`THETA13`, and the approximant
    squared s_j times.  scipy's ``expm`` treats a stack one matrix at a time (a Python loop): 17 to
    26 ms per call on the 268 coordinates of the CAP 120-node endocardium, against 2 to 4 ms here
    (loaded machine, one thread).

    Parameters
    ----------
    A : (r, m, m) float array
        The matrices.

    Returns
    -------
    (r, m, m) float array
        exp(A_j) of every matrix.
    """
    A = np.asarray(A, dtype=np.float64)
    norm = np.max(np.sum(np.abs(A), axis=-2), axis=-1)
    with np.errstate(divide="ignore"):
        s = np.maximum(0, np.ceil(np.log2(norm / THETA13))).astype(np.int64)
    X = A * (2.0 ** -s)[:, None, None]
    b = PADE13
    eye = np.eye(A.shape[-1])
    X2 = X @ X
    X4 = X2 @ X2
    X6 = X4 @ X2
    U = X @ (X6 @ (b[13] * X6 + b[11] * X4 + b[9] * X2) + b[7] * X6 + b[5] * X4 + b[3] * X2 + b[1] * eye)
    V = X6 @ (b[12] * X6 + b[10] * X4 + b[8] * X2) + b[6] * X6 + b[4] * X4 + b[2] * X2 + b[0] * eye
    E = np.linalg.solve(V - U, V + U)
    for k in range(int(s.max(initial=0))):
        more = s > k
        E[more] = E[more] @ E[more]
    return E


def spectral_radius(kappa: np.ndarray, c: np.ndarray, tau: float, dt: float) -> np.ndarray:
    """Spectral radius of each one-step map exp(A_j dt): max(e^(Re mu_slow dt), e^(-dt/tau)),
    Re mu_slow = -c/2 + sqrt(max(c^2/4 - kappa, 0))  (the overdamped modes' slow root)."""
    slow = -0.5 * c + np.sqrt(np.maximum(0.25 * c * c - kappa, 0.0))
    return np.maximum(np.exp(slow * dt), np.exp(-dt / tau))


def initial_state(r: int, cx: float, cv: float) -> np.ndarray:
    """(r, 6) state at t = 0: xi = cx (paper eq. 3), xi' = cv cx (eq. 4), load not yet on."""
    z = np.zeros((r, 6))
    z[:, XI] = cx
    z[:, XI_DOT] = cv * cx
    z[:, ONE] = 1.0
    return z


def march(P: np.ndarray, z0: np.ndarray, count: int) -> np.ndarray:
    """States (count + 1, r, 6) after 0..count applications of the per-coordinate maps P."""
    out = np.empty((count + 1,) + z0.shape)
    out[0] = z0
    for i in range(count):
        out[i + 1] = np.einsum("rij,rj->ri", P, out[i])
    return out


def amplitude(z: np.ndarray, kappa: np.ndarray) -> np.ndarray:
    """Bound on every later |xi - 1| of each coordinate from its state z (..., r, 6).

    sqrt((xi - 1)^2 + xi'^2 / kappa) bounds the free motion (its energy
    (xi'^2 + kappa (xi - 1)^2) / 2 cannot grow under positive damping), and the load still to
    come, 1 - p3 (p3 rises monotonically to 1), moves a damped oscillator by at most twice its
    size (a sum of steps, each overshooting by less than 100 %).
    """
    free = np.sqrt((z[..., XI] - 1.0) ** 2 + z[..., XI_DOT] ** 2 / kappa)
    return free + 2.0 * (1.0 - z[..., P3])


@dataclass(frozen=True)
class Settling:
    """When the motion has settled on the dt grid.

    Attributes
    ----------
    time : float
        First grid time at which the bound holds (units of 1/omega_1), or steps x dt.
    converged : bool
        Whether it held within ``steps`` steps.
    bound : float
        The bound at ``time`` (normalised length: source RMS radii).
    """

    time: float
    converged: bool
    bound: float


def settle(kappa: np.ndarray, c: np.ndarray, tau: float, z0: np.ndarray, reach: np.ndarray,
           dt: float, steps: int, limit: float, check=None) -> Settling:
    """First time t = i dt (i <= steps) at which every vertex is, and stays, within ``limit``.

    Parameters
    ----------
    kappa, c : (r,) arrays
        Loaded stiffness and damping of every coordinate.
    tau : float
        Load onset time constant.
    z0 : (r, 6) array
        Initial states.
    reach : (r,) array
        Largest displacement any vertex gets from a unit change of each coordinate's xi (for a
        mode: |d_j| max over vertices of |phi_j(v)|), normalised length.
    limit : float
        Allowed distance from the settled shape, normalised length; 0 runs all the steps.
    check : callable or None
        ``check(z) -> bool``: a further test of the state at a candidate time (the reduced path
        checks position and velocity at every vertex there); it is asked only where the bound
        already holds.

    Returns
    -------
    Settling
        The bound is sum_j reach_j amplitude_j (:func:`amplitude`): position and velocity of every
        coordinate, so a shape declared settled stays within ``limit`` of the settled shape.
    """
    if limit <= 0:
        return Settling(time=dt * steps, converged=False, bound=float("nan"))
    P = propagators(kappa, c, tau, dt)
    start, z = 0, z0
    while True:
        # The states of the next SETTLE_BLOCK steps at once (their bounds in one product); the
        # block's first state is the previous block's last, already tested.
        count = min(SETTLE_BLOCK, steps - start)
        Z = march(P, z, count)
        bounds = amplitude(Z, kappa) @ reach
        for i in np.flatnonzero(bounds <= limit):
            if (i > 0 or start == 0) and (check is None or check(Z[i])):
                return Settling(time=dt * (start + i), converged=True, bound=float(bounds[i]))
        start, z = start + count, Z[-1]
        if start >= steps:
            return Settling(time=dt * steps, converged=False, bound=float(bounds[-1]))
