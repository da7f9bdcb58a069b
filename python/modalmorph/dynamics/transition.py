"""From per-vertex goals to transitional shapes: the dynamics stage of :func:`modalmorph.morph`.

1. Rigid part (:mod:`.rigid`): rotation and translation fitted to the goals and taken out.
2. Modal target (:mod:`.target`): the co-rotated deformation goal U fitted by the retained modes
   with an elastic-energy penalty, d; goals the fitted deformation cannot follow (residual far
   above the median) are down-weighted and moved to the closest point of the target; the goals
   are made fold-free on the target (``untangle``: contour order in 2D, triangle orientation in
   3D) and the fit repeated (where that changed a goal or a weight; one factored normal matrix
   serves both fits while the weights at the nodes stay the same).
3. Residual Ritz vector: e = U - (Phi d) at every vertex (the part the retained modes miss,
   whether model node or not), carried exactly as one more generalised coordinate, so the last
   frame reaches every goal.  Its eigenvalue is its Rayleigh quotient where the model's K and M
   are at hand (bars), else the highest retained eigenvalue (the Gaussian element: what the
   retained modes miss is finer than they are); its couplings with the modes are neglected.
4. Each coordinate (the rigid profile s with lambda = 0, every mode, the residual) is advanced
   exactly (:mod:`.superposition`) under the load R = K D^ + k M (D^ - U) switched on through a
   smooth onset, D^ = Phi d + e the target field: per coordinate
   xi'' + c xi' + (lambda + k) xi = (lambda + k) p(t).
5. Stop test on the dt grid: position and velocity of every coordinate, weighted by how far it
   moves any vertex (and on the reduced path checked at every vertex); the frames are ``frames``
   evenly spaced times from 0 to the settling time, each the exact state at that time.

The shape at time t: x(t) = c + s(t) t_c + R(s(t) theta) (X + u(t) - c),
u(t) = sum_j phi_j d_j xi_j(t) + e xi_e(t).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from .rigid import RigidPart, fit_rigid
from .superposition import (XI, XI_DOT, Settling, damping, initial_state, march, propagators,
                            ramp_time, settle)
from .target import robust_weights, target_solver

#: Robust weight below which a goal is replaced by the closest target point to where the fitted
#: deformation takes its vertex.
REGOAL_WEIGHT = 0.5


@dataclass(frozen=True)
class Body:
    """The source model as the dynamics sees it (normalised coordinates).

    Attributes
    ----------
    vertices : (n_v, dim) array
        Every source vertex.
    nodes : (n,) int array
        Vertex index of every model node (all vertices on the dense paths).
    phi : (n dim, r) array
        Retained modes at the nodes, M-orthonormal, node-major rows.
    lam : (r,) array
        Their eigenvalues over omega_1^2.
    band : (q,) array
        The retained elastic eigenvalues over omega_1^2 (the Rayleigh fit's band).
    field : callable
        ``field(C)`` for modal coordinates C (r,) or (r, F): the displacement of every vertex,
        (n_v, dim) or (n_v, dim, F).
    residual_lambda : callable
        ``residual_lambda(e)``: eigenvalue over omega_1^2 of a vertex displacement e (n_v, dim)
        used as a Ritz vector.
    """

    vertices: np.ndarray
    nodes: np.ndarray
    phi: np.ndarray
    lam: np.ndarray
    band: np.ndarray
    field: Callable[[np.ndarray], np.ndarray]
    residual_lambda: Callable[[np.ndarray], float]


@dataclass(frozen=True)
class Transition:
    """The solved transition.

    Attributes
    ----------
    frames : (F, n_v, dim) array
        Every frame, normalised coordinates.
    times : (F,) array
        Frame times, units of 1/omega_1.
    goals : (n_v, dim) array
        Where every vertex ends (after down-weighted goals were moved), normalised coordinates.
    modal : (F, r) array
        Modal coordinates x_j = d_j xi_j of every frame.
    residual : (F,) array
        xi_e of the residual vector in every frame.
    residual_vector : (n_v, dim) array
        The residual vector e, normalised length.
    deformation : (F, n_v, dim) array
        The co-rotated deformation u of every vertex in every frame, normalised length.
    rigid : RigidPart
        The fitted rotation and translation.
    settling : Settling
        Settling time and whether the stop test held.
    info : dict
        Diagnostics: onset time constant, goals moved, residual share, coefficient size.
    """

    frames: np.ndarray
    times: np.ndarray
    goals: np.ndarray
    modal: np.ndarray
    residual: np.ndarray
    residual_vector: np.ndarray
    deformation: np.ndarray
    rigid: RigidPart
    settling: Settling
    info: dict


def _fit(body: Body, goals: np.ndarray, weights: np.ndarray,
         target: Callable[[np.ndarray], np.ndarray]):
    """Rigid part, co-rotated deformation goal U, modal target d (by ``target``, the
    :func:`.target.target_solver` of these weights at the nodes) and the field it gives."""
    n = body.nodes
    rigid = fit_rigid(body.vertices[n], goals[n], weights[n])
    U = rigid.corotate(goals) - body.vertices
    d = target(U[n].ravel())
    return rigid, U, d, body.field(d)


@dataclass(frozen=True)
class GoalFit:
    """The goals as the model follows them (steps 1 to 3 of the module docstring): all of a
    transition that the motion's options (k, damping, dt, steps, frames, cx, cv, tol) do not
    change, so a re-solve after one of those changed starts from it (:func:`motion`).

    Attributes
    ----------
    rigid : RigidPart
        The fitted rotation and translation.
    deformation : (n_v, dim) array
        The co-rotated deformation goal U of every vertex, normalised length.
    modal : (r,) array
        The modal target d.
    residual : (n_v, dim) array
        The residual vector e = U - (Phi d), normalised length.
    residual_lambda : float
        Its eigenvalue over omega_1^2 (:attr:`Body.residual_lambda`; the highest retained one
        when e = 0).
    goals : (n_v, dim) array
        Where every vertex ends (after down-weighted goals were moved), normalised coordinates.
    moved : int
        Goals moved.
    """

    rigid: RigidPart
    deformation: np.ndarray
    modal: np.ndarray
    residual: np.ndarray
    residual_lambda: float
    goals: np.ndarray
    moved: int


def solve(body: Body, goals: np.ndarray, confidence: np.ndarray,
          closest: Callable[[np.ndarray], np.ndarray], k: float, zeta: tuple[float, float],
          dt: float, steps: int, frames: int, cx: float, cv: float, limit: float,
          reduced: bool = False,
          untangle: Optional[Callable[[np.ndarray, np.ndarray], np.ndarray]] = None) -> Transition:
    """Solve the transition (module docstring).

    Parameters
    ----------
    body : Body
        The source model.
    goals : (n_v, dim) array
        Goal of every vertex, normalised coordinates; rows of NaN where none is known.
    confidence : (n_v,) array
        Weight of every goal in [0, 1] (1: trusted).  A goal whose confidence times its robust
        weight (:func:`modalmorph.dynamics.target.robust_weights`) is below
        :data:`REGOAL_WEIGHT`, or that is unknown, is replaced by the closest target point to
        where the fitted deformation (blended with the goal by that product) takes the vertex.
        The model nodes need known goals of positive confidence (the fit uses them).
    closest : callable
        ``closest(points)``: the closest points of the target to points (p, dim), normalised.
    k, zeta, dt, steps, cx, cv
        As in :class:`modalmorph.options.Options`.
    frames : int
        Number of frames, evenly spaced from 0 to the settling time.
    limit : float
        Stop-test distance, normalised length (0: run all the steps).
    reduced : bool
        Also check position and velocity at every vertex before declaring it settled (the nodes'
        bound does not cover the vertices between them).
    untangle : callable, optional
        ``untangle(goals, weights)``: the goals (n_v, dim), normalised, made fold-free on the
        target (:func:`modalmorph.correspond.foldfree.fold_free_goals`), weights in [0, 1]
        saying how readily each yields (its confidence; the robust weight of a moved goal).
        Applied after the moved goals are placed, before the final fit.
    """
    return motion(body, fit_goals(body, goals, confidence, closest, untangle), k, zeta, dt, steps,
                  frames, cx, cv, limit, reduced)


def fit_goals(body: Body, goals: np.ndarray, confidence: np.ndarray,
              closest: Callable[[np.ndarray], np.ndarray],
              untangle: Optional[Callable[[np.ndarray, np.ndarray], np.ndarray]] = None) -> GoalFit:
    """Steps 1 to 3 of :func:`solve` (its parameters of the same names)."""
    V = body.vertices
    known = np.all(np.isfinite(goals), axis=1)
    w0 = np.where(known, confidence, 0.0)
    filled = start = np.where(known[:, None], goals, V)
    target = target_solver(body.phi, w0[body.nodes], body.lam)
    rigid, U, d, fit = _fit(body, filled, w0, target)
    miss = np.linalg.norm(U - fit, axis=1)
    trust = np.zeros(V.shape[0])
    trust[known] = w0[known] * robust_weights(miss[known])
    moved = trust < REGOAL_WEIGHT
    if np.any(moved):
        blend = trust[moved, None] * U[moved] + (1.0 - trust[moved, None]) * fit[moved]
        ends = rigid.place(np.ones(1), (V[moved] + blend)[None])[0]
        filled = filled.copy()
        filled[moved] = closest(ends)
    if untangle is not None:
        filled = untangle(filled, np.where(moved, trust, w0))
    weights = np.where(moved, 1.0, w0)
    # The final fit; the same goals and weights would give the same fit, the same weights at the
    # nodes the same solver.
    if not (np.array_equal(filled, start) and np.array_equal(weights, w0)):
        if not np.array_equal(weights[body.nodes], w0[body.nodes]):
            target = target_solver(body.phi, weights[body.nodes], body.lam)
        rigid, U, d, fit = _fit(body, filled, weights, target)
    e = U - fit
    lam_e = float(body.residual_lambda(e)) if np.any(e) else float(body.lam.max())
    return GoalFit(rigid=rigid, deformation=U, modal=d, residual=e, residual_lambda=lam_e,
                   goals=filled, moved=int(np.count_nonzero(moved)))


def motion(body: Body, fit: GoalFit, k: float, zeta: tuple[float, float], dt: float, steps: int,
           frames: int, cx: float, cv: float, limit: float, reduced: bool = False) -> Transition:
    """Steps 4 and 5 of :func:`solve` (its parameters of the same names): the transition to the
    goals of ``fit``."""
    V = body.vertices
    rigid, U, d, e, lam_e = fit.rigid, fit.deformation, fit.modal, fit.residual, fit.residual_lambda
    lam = np.concatenate([[0.0], body.lam, [lam_e]])
    kappa = lam + k
    c = damping(lam, body.band, k, zeta)
    tau = ramp_time(k)
    phi_max = np.sqrt(np.max(np.sum(body.phi.reshape(-1, V.shape[1], body.phi.shape[1]) ** 2, axis=1),
                             axis=0))
    ends = V + U - rigid.centre
    reach = np.concatenate([[np.linalg.norm(rigid.shift) + rigid.angle * np.max(np.linalg.norm(ends, axis=1))],
                            np.abs(d) * phi_max, [np.max(np.linalg.norm(e, axis=1))]])
    z0 = initial_state(lam.size, cx, cv)
    check = _vertex_check(body, d, e, reach[0], k, limit) if reduced else None
    settling = settle(kappa, c, tau, z0, reach, dt, steps, limit, check)
    times = np.linspace(0.0, settling.time, frames)
    Z = march(propagators(kappa, c, tau, times[1] - times[0]), z0, frames - 1)
    xi = Z[..., XI]
    x = xi[:, 1:-1] * d
    u = np.transpose(body.field(x.T), (2, 0, 1)) + xi[:, -1, None, None] * e
    shapes = rigid.place(xi[:, 0], V + u)
    info = dict(onset_time=tau, goals_moved=fit.moved,
                residual_share=float(np.sum(e * e) / max(float(np.sum(U * U)), 1e-300)),
                residual_lambda=lam_e, settling_bound=settling.bound,
                rotation_deg=float(np.degrees(rigid.angle)))
    return Transition(frames=shapes, times=times, goals=fit.goals, modal=x, residual=xi[:, -1],
                      residual_vector=e, deformation=u, rigid=rigid, settling=settling, info=info)


def _vertex_check(body: Body, d: np.ndarray, e: np.ndarray, rigid_reach: float, k: float,
                  limit: float) -> Callable[[np.ndarray], bool]:
    """Position plus velocity x 1/sqrt(k) (the slowest loaded period) of every vertex, from the
    state z (R, 6), within ``limit`` of rest at the settled shape."""
    def check(z: np.ndarray) -> bool:
        gap = body.field(np.column_stack([d * (z[1:-1, XI] - 1.0), d * z[1:-1, XI_DOT]]))
        pos = np.linalg.norm(gap[:, :, 0] + (z[-1, XI] - 1.0) * e, axis=1)
        vel = np.linalg.norm(gap[:, :, 1] + z[-1, XI_DOT] * e, axis=1)
        rigid = rigid_reach * (abs(z[0, XI] - 1.0) + abs(z[0, XI_DOT]) / np.sqrt(k))
        return bool(np.max(pos + vel / np.sqrt(k)) + rigid <= limit)
    return check
