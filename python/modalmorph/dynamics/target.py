"""The modal target: the deformation goals fitted by the retained modes, conditioned by their
elastic energy, and down-weighting of goals the fitted deformation cannot follow.

The retained Sclaroff modes are nearly dependent at the nodes (cond(Phi_r) ~ 600 on a 32-node
contour): an unconditioned least-squares fit lstsq(Phi_r, U) gives coefficients cancelling each
other at the nodes (|d| 1,800 times the goal's norm), the modes approach them at different rates,
the cancellation breaks and the transitional shapes fly apart.  The mass-weighted projection
Phi^T M U is no remedy for this element: M = G^-1 sqrt(G) G^-1 interpolates the nodal data by
Gaussians and amplifies its roughness by cond(G) (1e13 at the default sigma).  The modal target
is instead the least-squares fit with a penalty on its elastic energy,

    d = argmin  sum_v w_v |(Phi d)_v - U_v|^2  +  alpha s  sum_j lambda_j d_j^2,

(lambda_j in units of omega_1^2, s = trace(Phi^T W Phi) / r so that alpha is dimensionless and
independent of the node count and of rho).  Its minimiser solves the normal equations of the
stacked least-squares problem [W^1/2 Phi; P] d = [W^1/2 U; 0] (P = diag(sqrt(alpha s lambda_j))),

    (Phi^T W Phi + alpha s Lambda) d = Phi^T W U,

solved by Cholesky and one step of iterative refinement on the stacked residual
(:func:`conditioned_target`).  The penalty keeps the stacked matrix well conditioned (condition
number 2 to 110 on the bench cases, so 1e4 at most for the normal equations: the solution agrees
with the stacked QR's to 1e-14), and the normal equations are 4 to 5 times faster than the stacked
QR with column pivoting.  The penalty removes the directions the nodes cannot tell apart
(they have large lambda: rough fields) and keeps the smooth part; what it leaves, U - Phi d, is
carried exactly by the residual Ritz vector, so alpha changes the path, not the end.
:data:`REGULARISATION` = 1e-3 leaves a mode of lambda = omega_1^2 with its least-squares weight
to 0.1 % and halves the weight of modes 1000 times stiffer.
"""
from __future__ import annotations

from typing import Callable

import numpy as np
from scipy.linalg import cho_factor, cho_solve, lstsq
from scipy.linalg.blas import dsyrk
from scipy.linalg.lapack import dpocon

#: alpha of the elastic-energy penalty (dimensionless, see the module docstring).
REGULARISATION = 1e-3
#: Goals whose residual from the fitted deformation exceeds this many times the median residual
#: get half their weight (Cauchy weights, :func:`robust_weights`).
ROBUST_SCALE = 4.0
#: Smallest reciprocal condition number (LAPACK's 1-norm estimate) of the normal equations solved
#: by Cholesky; below it the stacked problem is solved by QR with column pivoting.
NORMAL_RCOND = 1e-8
#: Floor of the residual scale, normalised length (0.1 % of the source's RMS radius), so a
#: near-perfect fit does not turn rounding into outliers.
RESIDUAL_FLOOR = 1e-3


def conditioned_target(phi: np.ndarray, goal: np.ndarray, weights: np.ndarray, lam: np.ndarray,
                       alpha: float = REGULARISATION) -> np.ndarray:
    """Modal target d (r,) of the deformation goal.

    Parameters
    ----------
    phi : (n dim, r) array
        Retained modes at the nodes, node-major rows.
    goal : (n dim,) array
        Deformation goal U at the nodes, node-major, normalised length.
    weights : (n,) array
        Weight of every node's goal, in [0, 1].
    lam : (r,) array
        Eigenvalues, units of omega_1^2 (negative rounding is treated as 0).

    Returns
    -------
    (r,) array
        d minimising the weighted misfit plus alpha s d^T Lambda d (module docstring).
    """
    return target_solver(phi, weights, lam, alpha)(goal)


def target_solver(phi: np.ndarray, weights: np.ndarray, lam: np.ndarray,
                  alpha: float = REGULARISATION) -> Callable[[np.ndarray], np.ndarray]:
    """The modal target of one set of modes, weights and eigenvalues (as for
    :func:`conditioned_target`) as a function of the goal: the normal matrix is formed and
    factored once, each goal costs two triangular solves and the refinement step.

    Returns
    -------
    callable
        ``solve(goal)``: the modal target d (r,) of a goal (n dim,), normalised length.
    """
    r = phi.shape[1]
    dim = phi.shape[0] // weights.size
    sw = np.sqrt(np.repeat(np.asarray(weights, dtype=np.float64), dim))
    A = phi * sw[:, None]
    # The upper triangle of A^T A (BLAS syrk: half a general product's work; A.T is Fortran-ordered,
    # so nothing is copied), s = its trace / r.
    normal = dsyrk(1.0, A.T)
    s = float(np.trace(normal)) / r
    penalty2 = alpha * s * np.maximum(lam, 0.0)
    normal[np.diag_indices(r)] += penalty2
    size = np.abs(normal)
    norm1 = float(np.max(size.sum(axis=0) + size.sum(axis=1) - np.diag(size)))
    try:
        factor = cho_factor(normal, check_finite=False)
        rcond = dpocon(factor[0], norm1)[0]
    except np.linalg.LinAlgError:
        rcond = 0.0
    if rcond >= NORMAL_RCOND:
        def solve(goal: np.ndarray) -> np.ndarray:
            b = goal * sw
            d = cho_solve(factor, A.T @ b, check_finite=False)
            # One step of iterative refinement: the residual of the stacked problem, projected.
            return d + cho_solve(factor, A.T @ (b - A @ d) - penalty2 * d, check_finite=False)
        return solve
    # Columns the weighted nodes cannot tell apart and no penalty separates (rigid modes on too
    # few weighted nodes): the stacked problem by QR with column pivoting (LAPACK gelsy), which
    # gives the minimum-norm solution of the rank-deficient problem.
    stacked = np.vstack([A, np.diag(np.sqrt(penalty2))])

    def solve_stacked(goal: np.ndarray) -> np.ndarray:
        return lstsq(stacked, np.concatenate([goal * sw, np.zeros(r)]), lapack_driver="gelsy")[0]
    return solve_stacked


def robust_weights(residual: np.ndarray, scale: float = ROBUST_SCALE,
                   floor: float = RESIDUAL_FLOOR) -> np.ndarray:
    """Cauchy weights 1 / (1 + (e / (scale median(e) + floor))^2) of residual lengths e (n,).

    A wrong match, far from where the fitted deformation takes its node (14 times the median on
    the dimpled contour of issue 10), gets a weight near 0 instead of carrying most of the load.
    """
    e = np.asarray(residual, dtype=np.float64)
    h = scale * float(np.median(e)) + floor
    return 1.0 / (1.0 + (e / h) ** 2)
