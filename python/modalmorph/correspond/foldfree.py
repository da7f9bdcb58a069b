"""Fold-free goals: per-vertex positions on the target that keep the source's contour order (2D)
and triangle orientation (3D).

The closest point on the target of a registered vertex is a good goal one vertex at a time, but
not jointly: where the registered contour runs beside a bend of the target, or where it is denser
than the target, neighbouring vertices project onto the target out of order and the goal contour
doubles back on itself (a self-intersection); on a surface the goals of a triangle can land in
the wrong turn order (a flipped triangle).  The dynamics reach every goal exactly (the residual
Ritz vector), so a folded goal is a folded last frame.  Here the goals are made fold-free while
staying on the target's cells:

* **2D** (:func:`ordered_on_contour`): the goals of each source polyline are given their
  arc-length parameters on the target polyline that holds them; the parameters, unwrapped along
  the source's order (closed targets are periodic in their perimeter P), are fitted by the
  weighted isotonic regression (pool-adjacent-violators) that makes them strictly increasing in
  the source's direction around the target, with a minimum gap between neighbours of
  :data:`MIN_GAP` times the target length the source edge between them would get at uniform
  spacing; a closed source polyline is cut after its largest step, which no optimal fit pools.
  Goals whose parameter the fit leaves unchanged are kept as they are; the others are placed on
  the target polyline at their fitted parameter.  The weights are the goals' confidences: an
  uncertain goal yields first.
* **3D** (:func:`unfolded_on_surface`): where goal triangles turned against the source's
  triangles (after the rotation of the similarity fitted to the goals), the vertices of those
  triangles and :data:`RINGS` rings of neighbours around them are relaxed: each is moved to the
  mean of where its neighbours' goals put it by the source's edge vectors (turned and scaled by
  that similarity), then projected back onto the target's cells (a Jacobi step of the
  shape-preserving Laplacian restricted to the target surface), until no triangle is flipped,
  :data:`RELAX_STEPS` steps have been taken, or :data:`RELAX_PATIENCE` steps in a row have not
  lowered the fewest flipped triangles met.  Every other goal is kept.

Every vertex keeps a goal on the target's cells (its confidence is not changed).
"""
from __future__ import annotations

from typing import Optional, Sequence, Union

import numpy as np
from scipy import sparse

from ..cells import CellLocator
from ..geometry import fit_similarity, inside_out, triangle_normals
from ..shape import Shape

#: Smallest gap between the fitted arc-length parameters of two neighbouring goals, as a fraction
#: of the share of the target's length their source edge has at uniform spacing.
MIN_GAP = 0.2
#: Rings of neighbours around the vertices of flipped goal triangles that are relaxed with them.
RINGS = 2
#: Largest number of relaxation steps on the target surface.
RELAX_STEPS = 60
#: Relaxation steps in a row that may fail to lower the fewest flipped triangles met before the
#: relaxation stops (the goals with the fewest are kept either way).  On the bench cases the
#: fewest was last lowered at step 1 (CAP endocardium ED -> ES, none left), step 6 (white ->
#: pial surface, one left, which the other 54 of 60 steps kept) or never (pial -> inflated: all
#: 60 steps had more than the 124 of the start): the steps past such a plateau only cost time.
RELAX_PATIENCE = 10
#: Relative change of a fitted arc-length parameter below which a goal is kept as it was.
KEEP = 1e-9


def fold_free_goals(source: Shape, target: Shape, goals: np.ndarray,
                    weights: Optional[np.ndarray] = None,
                    locator: Optional[CellLocator] = None) -> np.ndarray:
    """Goals on the target's cells that do not fold, one per source vertex.

    Parameters
    ----------
    source, target : Shape
        The shapes, one length unit.
    goals : (n, dim) float array
        A goal of every source vertex on the target's cells (finite), same unit.
    weights : (n,) float array, optional
        Confidence of every goal in [0, 1] (2D: how readily it yields); 1 by default.
    locator : CellLocator, optional
        A locator of ``target``'s cells already built (3D; one is built otherwise).

    Returns
    -------
    (n, dim) float array
        The goals, reordered along the target's contours (2D) or relaxed where goal triangles
        flipped (3D); shapes without contours or triangles are returned unchanged (a copy).
    """
    goals = np.array(goals, dtype=np.float64)
    w = np.ones(source.n) if weights is None else np.asarray(weights, dtype=np.float64)
    if source.dim == 2 and source.lines and target.dim == 2:
        loops = _polylines(target)
        if loops:
            return ordered_on_contour(source.points, source.lines, goals, target.points, loops, w)
    if source.dim == 3:
        triangles = source.triangles()
        if len(triangles) and len(target.triangles()):
            return unfolded_on_surface(source.points, triangles, goals,
                                       target if locator is None else locator)
    return goals


def _vertices_of(line) -> tuple[np.ndarray, bool]:
    """A polyline's vertex indices (a closed one's repeated first index dropped), and whether it
    is closed (more than 3 indices, the last repeating the first)."""
    line = np.asarray(line, dtype=np.int64)
    closed = bool(line.size > 3 and line[0] == line[-1])
    return (line[:-1] if closed else line), closed


def _polylines(shape: Shape) -> list:
    """Every polyline of a 2D shape as (vertex indices, closed); closed ones without the repeat."""
    out = [_vertices_of(line) for line in shape.lines if len(line) >= 2]
    for poly in shape.polys:
        poly = np.asarray(poly, dtype=np.int64)
        if poly.size >= 3:
            out.append((poly, True))
    return out


class _Polyline:
    """Arc-length parametrisation of one target polyline."""

    def __init__(self, points: np.ndarray, closed: bool) -> None:
        self.points, self.closed = points, closed
        ends = np.roll(points, -1, axis=0) if closed else points[1:]
        self.length = np.linalg.norm(ends - points[: len(ends)], axis=1)
        self.start = np.concatenate([[0.0], np.cumsum(self.length)])
        self.total = float(self.start[-1])
        ring = np.append(np.arange(len(points)), 0) if closed else np.arange(len(points))
        self.locator = CellLocator(Shape(points, lines=(ring,)))

    def project(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Arc-length parameters (p,) of the closest points of q (p, 2), and their distances."""
        c = self.locator.query(q)
        a, b = self.locator.cells[c.cell, 0], self.locator.cells[c.cell, 1]
        w = self.locator.weights(c.points, c.cell)
        forward = b == a + 1                       # segment a -> a + 1; else the closing b -> a
        seg = np.where(forward, a, b)
        frac = np.where(forward, w[:, 1], w[:, 0])
        return self.start[seg] + frac * self.length[seg], c.distance

    def place(self, s: np.ndarray) -> np.ndarray:
        """Points (p, 2) at arc-length parameters s (p,) (taken modulo the perimeter if closed)."""
        s = np.mod(s, self.total) if self.closed else np.clip(s, 0.0, self.total)
        seg = np.clip(np.searchsorted(self.start, s, side="right") - 1, 0, len(self.length) - 1)
        frac = np.divide(s - self.start[seg], self.length[seg], out=np.zeros_like(s),
                         where=self.length[seg] > 0)
        nxt = (seg + 1) % len(self.points)
        return self.points[seg] + np.clip(frac, 0.0, 1.0)[:, None] * (self.points[nxt] - self.points[seg])


def isotonic(y: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Weighted least-squares non-decreasing fit of y (k,) (pool-adjacent-violators), weights w > 0."""
    value, weight, count = [], [], []
    for yi, wi in zip(np.asarray(y, dtype=np.float64), np.asarray(w, dtype=np.float64)):
        v, m, c = float(yi), float(wi), 1
        while value and value[-1] > v:
            pv, pm, pc = value.pop(), weight.pop(), count.pop()
            v, m, c = (pv * pm + v * m) / (pm + m), pm + m, pc + c
        value.append(v)
        weight.append(m)
        count.append(c)
    return np.repeat(value, count)


def ordered_on_contour(points: np.ndarray, lines: Sequence, goals: np.ndarray,
                       target_points: np.ndarray, target_lines: list, weights: np.ndarray) -> np.ndarray:
    """2D goals in the order of the source's polylines along the target's (module docstring).

    Parameters
    ----------
    points : (n, 2) float array
        Source vertices.
    lines : sequence of int arrays
        Source polylines (a closed one repeats its first index).
    goals : (n, 2) float array
        Goals on the target's polylines.
    target_points : (m, 2) float array
        Target vertices.
    target_lines : list of (int array, bool)
        Target polylines and whether each is closed (:func:`_polylines`).
    weights : (n,) float array
        Goal confidences, >= 0.

    Returns
    -------
    (n, 2) float array
        The goals, each source polyline's strictly ordered along one target polyline.
    """
    out = goals.copy()
    polylines = [_Polyline(target_points[idx], closed) for idx, closed in target_lines]
    polylines = [p for p in polylines if p.total > 0]
    for line in lines:
        verts, closed = _vertices_of(line)
        if verts.size < 3 or not polylines:
            continue
        w = np.maximum(weights[verts], 1e-6)
        fits = [p.project(goals[verts]) for p in polylines]
        best = int(np.argmin([np.sum(w * d) for _, d in fits]))
        s = _ordered_parameters(points[verts], fits[best][0], w, polylines[best], closed)
        change = np.abs(s - fits[best][0])
        if polylines[best].closed:
            change = np.minimum(change, polylines[best].total - change)
        move = (change > KEEP * polylines[best].total) | (fits[best][1] > KEEP * polylines[best].total)
        out[verts[move]] = polylines[best].place(s[move])
    return out


def _ordered_parameters(points: np.ndarray, s: np.ndarray, w: np.ndarray, target: _Polyline,
                        closed: bool) -> np.ndarray:
    """Arc-length parameters near s (k,), strictly monotone along the source polyline ``points``."""
    k, period = len(s), target.total
    step = np.diff(np.append(s, s[0]) if closed else s)
    edges = np.linalg.norm(np.diff(np.vstack([points, points[:1]]) if closed else points, axis=0), axis=1)
    if target.closed:
        step = np.mod(step + 0.5 * period, period) - 0.5 * period      # shortest way round
    # The direction is the sign of the steps' sum, each step weighted by the lesser confidence
    # of its two goals: goals the target does not explain (across a gap of an open target, where
    # they bunch at its ends) do not vote.  Unweighted, an open Sunnybrook contour matched to
    # another part of its target, its first three goals snapped to the target's far end, ran
    # backwards, and every goal was pooled onto a fifth of the target.
    vote = np.minimum(w, np.roll(w, -1)) if closed else np.minimum(w[:-1], w[1:])
    # Round a closed source on an open target (a contour cut by the field of view) the steps sum
    # to 0, so the jump back from one end of the target to the other (the largest) does not vote
    # either, and the source is cut at that jump.
    jump = int(np.argmax(np.abs(step))) if closed and not target.closed else None
    if jump is not None:
        vote[jump] = 0.0
    sign = 1.0 if np.sum(vote * step) >= 0 else -1.0
    step = sign * step
    if closed:
        cut = int(np.argmax(step)) if jump is None else jump
        order = (np.arange(k) + cut + 1) % k
    else:
        order = np.arange(k)
    y = sign * s[order[0]] + np.concatenate([[0.0], np.cumsum(step[order[:-1]])])
    share = edges / max(float(edges.sum()), 1e-300) * period          # uniform-spacing share
    gaps = MIN_GAP * share[order[:-1]]
    offset = np.concatenate([[0.0], np.cumsum(gaps)])
    t = isotonic(y - offset, w[order])
    if target.closed:
        closing = MIN_GAP * (share[order[-1]] if closed else period / k)
        room = period - closing - offset[-1]
        if t[-1] - t[0] > room:                                         # more than one turn
            t = t[0] + (t - t[0]) * room / (t[-1] - t[0])
    else:
        lo, hi = (0.0, period) if sign > 0 else (-period, 0.0)
        t = np.clip(t, lo, hi - offset[-1])
    out = np.empty(k)
    out[order] = sign * (t + offset)
    return np.mod(out, period) if target.closed else out


def flipped(turned: np.ndarray, oriented: np.ndarray, goals: np.ndarray,
            triangles: np.ndarray, scale: float) -> np.ndarray:
    """Whether each goal triangle is turned inside out (:func:`modalmorph.geometry.inside_out`):
    its normal points against its source normal turned into the goals' frame, ``turned`` (t, 3),
    or it has collapsed (``scale`` the goals' size over the source's); the source triangles not
    ``oriented`` (zero area) are never flipped."""
    return oriented & inside_out(triangle_normals(goals, triangles), turned, scale)


def unfolded_on_surface(points: np.ndarray, triangles: np.ndarray, goals: np.ndarray,
                        target: Union[Shape, CellLocator]) -> np.ndarray:
    """3D goals relaxed on the target surface where their triangles flipped (module docstring).

    Parameters
    ----------
    points : (n, 3) float array
        Source vertices.
    triangles : (t, 3) int array
        Source triangles.
    goals : (n, 3) float array
        Goals on the target's cells.
    target : Shape or CellLocator
        The target (a locator of its cells is built only if a triangle is flipped).

    Returns
    -------
    (n, 3) float array
        The goals with the fewest flipped triangles met on the way (none, unless the relaxation
        could not undo them in :data:`RELAX_STEPS` steps, or stopped lowering their count for
        :data:`RELAX_PATIENCE` steps).
    """
    sim = fit_similarity(points, goals)
    R, scale = sim.rotation, sim.scale
    turned = triangle_normals(points, triangles) @ R.T                # fixed: once, not per step
    oriented = np.sum(turned * turned, axis=1) > 0
    bad = flipped(turned, oriented, goals, triangles, scale)
    if not np.any(bad):
        return goals.copy()
    if isinstance(target, Shape):
        target = CellLocator(target)
    n = len(points)
    e = np.vstack([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    A = sparse.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])),
                          shape=(n, n)).tocsr()
    A.data[:] = 1.0                                                    # duplicates summed: unit
    degree = np.asarray(A.sum(axis=1)).ravel()
    pull = scale * (degree[:, None] * points - A @ points) @ R.T     # sum_u s R (X_v - X_u)
    region = np.zeros(n, dtype=bool)
    x, best, fewest = goals.copy(), goals.copy(), int(np.count_nonzero(bad))
    since = 0                                          # steps since the fewest was lowered
    umbrella = False
    for _ in range(RELAX_STEPS):
        grow = np.zeros(n, dtype=bool)
        grow[triangles[bad].ravel()] = True
        for _ in range(RINGS):
            grow |= (A @ grow.astype(np.float64)) > 0
        region |= grow & (degree > 0)
        rows = np.flatnonzero(region)
        x[rows] = target.query((A[rows] @ x + pull[rows]) / degree[rows, None]).points
        bad = flipped(turned, oriented, x, triangles, scale)
        count = int(np.count_nonzero(bad))
        since += 1
        if count < fewest:
            best, fewest, since = x.copy(), count, 0
        if not count:
            break
        if since == RELAX_PATIENCE:
            if umbrella:
                break
            # Stalled: the source's edge vectors rebuild a sliver that the target's creases turn
            # over (a decimated label surface's thin triangle, its longest side squared 11.6 times
            # its area against the median's 2.6, projected across a fold of the target).  Go on
            # from the fewest met with the umbrella Laplacian (each vertex to its neighbours'
            # mean, projected), which evens out the region's triangles instead.
            umbrella, pull, since = True, np.zeros_like(pull), 0
            x = best.copy()
            bad = flipped(turned, oriented, x, triangles, scale)
    return best
