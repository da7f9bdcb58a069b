"""Modal matching: node correspondences from the nodes' displacements in the low-order modes.

The paper's affinity Z_ij = ||u1_i - u2_j||^2 + ||v1_i - v2_j||^2 (+ w) compares the two shapes'
mode shapes node by node.  Taken literally it fails on differently sampled shapes: each
eigenvector's sign is arbitrary, near-degenerate modes come out as arbitrary rotations of each
other, and the displacement vectors turn with the shape.  ModalMorph therefore compares
*aligned* features (see ``docs/method.md``):

1. each mode is scaled to unit RMS nodal displacement, so node counts and densities cancel;
2. modes are grouped into blocks of near-degenerate eigenvalues (a gap in both spectra ends one);
3. an orthogonal transform per block (sign flips for single modes) and the rotation between the
   shapes are fitted alternately with the correspondences (orthogonal Procrustes and Horn),
   starting from nearest points of the two normalised shapes;
4. the correspondences are a one-to-one assignment on Z (Hungarian, the Tavares-Bastos
   improvement) or the paper's mutual-best rule; matches with an affinity far above the median
   are rejected as unreliable.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Optional

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from ..geometry import rotation_of
from ..fem.modes import Modes

#: Relative eigenvalue gap that separates two blocks of modes (in both spectra).
BLOCK_GAP = 0.05
#: Smallest median affinity the rejection threshold is scaled from (dimensionless).
AFFINITY_FLOOR = 1e-6
#: A run from a turned start replaces the run from the shapes' own orientation only when it lowers
#: the objective (mean row minimum of Z) by more than this fraction.  Medical pairs (ED and ES)
#: come from one scanner frame, so the given orientation is strong evidence; on a shape symmetric
#: about an axis a start spun about it can score a twisted match a few per cent better than the
#: right one (3.5 % on a near-axisymmetric ventricle, whose right run is precise to 1.00 and the
#: twisted one 0.64), while real failures of the given orientation score 5-7 times worse (a contour
#: turned 45 degrees: 1.01 against 0.145), and a 30-degree turn of the synthetic contours with bars
#: 13-17 % worse.  10 % lies between the 3.5 % ambiguity and the smallest real improvement (20 %
#: kept the wrong run on all three 30-degree bar contours; see ``docs/correspondence.md``).
ORIENTATION_MARGIN = 0.1
#: Turn between the start rotations, degrees.
START_ANGLE = 25.0
#: Two principal variances of the source within this ratio make it near-symmetric about the third
#: principal axis (in 2D: the two variances, about the normal); such an axis gets starts at twice
#: START_ANGLE too, since the modal affinity barely changes with a spin about it.
SYMMETRY_RATIO = 1.25
#: Most alternations of correspondence and alignment.
MAX_ITERATIONS = 12
#: Alternations each turned start runs before the turned starts are compared; only the one with
#: the lowest objective then resumes to convergence.  The ranking after two alternations is the
#: final one where it matters: on the nine small bench cases, both elements, the same start won
#: with the same matches as when every start ran to convergence, at 14 instead of 54 assignments
#: on the 120-node CAP pair and 28 instead of 80 with bars (see ``docs/correspondence.md``).
SCREEN_ITERATIONS = 2


@dataclass(frozen=True)
class ModalMatch:
    """Correspondences in normalised coordinates, before they are turned into a public Match."""

    target_index: np.ndarray
    affinity: np.ndarray
    info: dict
    #: When a turned start won (``info['orientation']['start']`` > 0): the matches of the run from
    #: the shapes' own orientation, source node -> target node (-1 unmatched); else None.
    given_index: Optional[np.ndarray] = None


def features(modes: Modes, count: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``count`` lowest non-rigid modes as node features (n, dim, p), unit RMS per mode."""
    idx = modes.elastic[:count]
    F = modes.vectors[:, :, idx].copy()
    rms = np.sqrt(np.mean(np.sum(F ** 2, axis=1), axis=0))
    F /= np.where(rms > 0, rms, 1.0)
    return F, modes.values[idx]


def blocks(values1: np.ndarray, values2: np.ndarray, gap: float = BLOCK_GAP) -> list[slice]:
    """Split mode indices 0..p-1 into runs separated by a relative gap in both spectra."""
    p = min(values1.size, values2.size)
    tiny = np.finfo(float).tiny
    r1 = values1[1:p] / np.maximum(values1[:p - 1], tiny)
    r2 = values2[1:p] / np.maximum(values2[:p - 1], tiny)
    edges = [0] + (np.flatnonzero(np.minimum(r1, r2) > 1.0 + gap) + 1).tolist() + [p]
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:])]


def affinity(F1: np.ndarray, F2: np.ndarray) -> np.ndarray:
    """Z_ij = sum over modes and components of (F1_i - F2_j)^2, divided by the mode count.

    |a_i|^2 + |b_j|^2 - 2 a_i . b_j of the flattened features, in place on one (n1, n2) array
    (the product a (-2 b)^T is -2 a b^T exactly: a power-of-2 scale commutes with rounding)."""
    a = F1.reshape(F1.shape[0], -1)
    b = F2.reshape(F2.shape[0], -1)
    Z = np.sum(a * a, axis=1)[:, None] + np.sum(b * b, axis=1)[None, :]
    Z += a @ (-2.0 * b).T
    np.maximum(Z, 0.0, out=Z)
    Z /= F1.shape[2]
    return Z


def block_diagonal(block_maps: list[np.ndarray], runs: list[slice]) -> np.ndarray:
    """The block transforms as one (p, p) matrix, each on its run's rows and columns."""
    Q = np.zeros((runs[-1].stop, runs[-1].stop))
    for run, q in zip(runs, block_maps):
        Q[run, run] = q
    return Q


def aligned(F2: np.ndarray, rotation: np.ndarray, block_maps: list[np.ndarray],
            runs: list[slice]) -> np.ndarray:
    """Target features turned into the source's frame and mixed by each block's transform:
    out_n = rotation^T F2_n Q, Q the :func:`block_diagonal` of the maps, as one product of the
    flattened features with kron(rotation, Q) (its entries R_ab Q_cd formed by broadcasting, as
    numpy's kron forms them, without its generic reshaping)."""
    n, dim, p = F2.shape
    Q = block_diagonal(block_maps, runs)
    K = (rotation[:, None, :, None] * Q[None, :, None, :]).reshape(dim * p, dim * p)
    return (F2.reshape(n, dim * p) @ K).reshape(n, dim, p)


def mixed(F2r: np.ndarray, block_maps: list[np.ndarray], runs: list[slice]) -> np.ndarray:
    """Target features already turned into the source's frame, F2r_n = rotation^T F2_n (n, dim, p),
    mixed by each block's transform: out_n = F2r_n Q, Q the :func:`block_diagonal` of the maps,
    as one (n dim, p) x (p, p) product.  :func:`aligned` to rounding, with the rotation applied
    once per alignment (the maps are fitted to those turned features) instead of through
    kron(rotation, Q) at every affinity: on the CAP endocardium with bars, 108 x 3 x 32, 45-52
    against 107 us (timeit of both on the inputs of one alternation of that match, least of 5
    repeats, load 2-4)."""
    n, dim, p = F2r.shape
    return (F2r.reshape(n * dim, p) @ block_diagonal(block_maps, runs)).reshape(n, dim, p)


def fit_block_maps(F1: np.ndarray, F2r: np.ndarray, i: np.ndarray, j: np.ndarray,
                   runs: list[slice]) -> list[np.ndarray]:
    """Orthogonal Q per block minimising sum over pairs of ||F1_i - F2r_j Q||^2 (Procrustes).

    Each block's cross-product F2r_j^T F1_i is its diagonal block of the one (p, p) product over
    every mode; blocks of one width share a batched SVD, Q = U V^T (scipy's orthogonal_procrustes,
    to rounding); a single mode's Q is the sign of its cross-product (LAPACK's +-1 for +-0 too).
    """
    p = F1.shape[2]
    C = F2r[j].reshape(-1, p).T @ F1[i].reshape(-1, p)
    maps: list[np.ndarray] = [np.empty((0, 0))] * len(runs)
    for picked, modes in _width_groups(tuple((run.start, run.stop) for run in runs)):
        M = C[modes[:, :, None], modes[:, None, :]]
        if modes.shape[1] == 1:
            Q = np.copysign(np.ones_like(M), M)
        else:
            u, _, vt = np.linalg.svd(M)
            Q = u @ vt
        for k, q in zip(picked, Q):
            maps[k] = q
    return maps


@lru_cache(maxsize=64)
def _width_groups(bounds: tuple[tuple[int, int], ...]) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """The blocks (start, stop) grouped by width, ascending: per width, the blocks' numbers (k,)
    and their mode indices (k, width), so that one fancy index gathers a width's cross-products
    (a pure function of the block bounds, cached: every alternation of a matching asks it)."""
    widths = np.array([stop - start for start, stop in bounds])
    starts = np.array([start for start, _ in bounds])
    groups = []
    for width in np.unique(widths):
        picked = np.flatnonzero(widths == width)
        modes = starts[picked][:, None] + np.arange(width)
        for array in (picked, modes):
            array.flags.writeable = False
        groups.append((picked, modes))
    return tuple(groups)


def assign(Z: np.ndarray, rule: str) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (rows, cols): one-to-one assignment ('global') or mutual best ('mutual')."""
    if rule == "global":
        return linear_sum_assignment(Z)
    best_col = np.argmin(Z, axis=1)
    best_row = np.argmin(Z, axis=0)
    rows = np.flatnonzero(best_row[best_col] == np.arange(Z.shape[0]))
    return rows, best_col[rows]


def reliable(z: np.ndarray, max_affinity: float) -> np.ndarray:
    """Mask of pairs whose affinity is at most ``max_affinity`` times the median pair affinity.

    The median is floored at :data:`AFFINITY_FLOOR` (features have unit RMS per mode, so two random
    nodes are about 2 apart): a perfect self-match, all zeros up to rounding, keeps every pair.
    """
    if z.size == 0:
        return np.zeros(0, dtype=bool)
    return z <= max_affinity * max(_median(z), AFFINITY_FLOOR)


def _median(z: np.ndarray) -> float:
    """numpy's median of a non-empty finite 1D array (the middle value, or the mean of the two
    middle ones), from one partition without np.median's generic axis and NaN handling."""
    h = z.size // 2
    if z.size % 2:
        return float(np.partition(z, h)[h])
    low, high = np.partition(z, (h - 1, h))[h - 1:h + 1]
    return float((low + high) / 2.0)


def rotation_angle(rotation: np.ndarray) -> float:
    """Angle of a 2D or 3D rotation matrix, degrees."""
    if rotation.shape[0] == 2:
        return float(abs(np.degrees(np.arctan2(rotation[1, 0], rotation[0, 0]))))
    return float(np.degrees(Rotation.from_matrix(rotation).magnitude()))


def _turns(axes: list[np.ndarray], degrees: list[float]) -> list[np.ndarray]:
    """Rotation matrices of the turns by ``degrees`` about the unit ``axes`` (3D), in one call."""
    vectors = np.array([np.deg2rad(t) * axis for axis, t in zip(axes, degrees)])
    return list(Rotation.from_rotvec(vectors).as_matrix())


def _principal(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal variances (ascending) and axes (columns) of the shape X (n, dim)."""
    return np.linalg.eigh(np.cov(X.T))


def near_symmetric_axes(X: np.ndarray) -> list[np.ndarray]:
    """Principal axes (unit, 3D) about which the shape X (n, dim) is near-symmetric: the two other
    principal variances within :data:`SYMMETRY_RATIO`.  In 2D, [the normal] when the two
    variances are that close, else []."""
    return _near_symmetric(*_principal(X))


def _near_symmetric(values: np.ndarray, vectors: np.ndarray) -> list[np.ndarray]:
    """:func:`near_symmetric_axes` from the principal variances and axes."""
    if values.size == 2:
        return [np.array([0.0, 0.0, 1.0])] if _symmetric(values) else []
    return [vectors[:, k] for k in range(3) if _symmetric(np.delete(values, k))]


def _symmetric(pair: np.ndarray) -> bool:
    """Whether two principal variances are within :data:`SYMMETRY_RATIO` of each other."""
    a, b = np.maximum(pair, np.finfo(float).tiny)
    return bool(max(a, b) / min(a, b) <= SYMMETRY_RATIO)


def start_rotations(X: np.ndarray) -> list[np.ndarray]:
    """Start rotations for the alternation, the identity (the given orientation) first: turns of
    +-START_ANGLE about the normal (2D) or about each principal axis of the source X (3D), so
    the basins of the starts overlap, and of +-2 START_ANGLE about every axis of near-symmetry
    (:func:`near_symmetric_axes`)."""
    return _starts(X)[0]


def spin_starts(X: np.ndarray) -> np.ndarray:
    """Boolean (len(start_rotations(X)),): whether each start of :func:`start_rotations` turns
    about an axis of near-symmetry of the source X (:func:`near_symmetric_axes`), i.e. spins it
    where the modal affinity barely sees a spin; False for the identity.  In 2D every turn is
    about the normal, so the turned starts are spins exactly when the contour is near-circular."""
    return _starts(X)[1]


def _starts(X: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    """:func:`start_rotations` and :func:`spin_starts` of X, from one principal analysis."""
    a = START_ANGLE
    values, vectors = _principal(X)
    if X.shape[1] == 2:
        spin = _symmetric(values)
        angles = [a, -a] + ([2 * a, -2 * a] if spin else [])
        normal = np.array([0.0, 0.0, 1.0])
        turns = [R[:2, :2] for R in _turns([normal] * len(angles), angles)]
        return [np.eye(2)] + turns, np.array([False] + [spin] * len(angles))
    about = [_symmetric(np.delete(values, k)) for k in range(3)]
    symmetric = [vectors[:, k] for k in range(3) if about[k]]
    axes = [axis for axis in vectors.T for _ in (a, -a)] + [axis for axis in symmetric for _ in (a, -a)]
    angles = [a, -a] * 3 + [2 * a, -2 * a] * len(symmetric)
    spins = [False] + [b for b in about for _ in (a, -a)] + [True] * (2 * len(symmetric))
    return [np.eye(3)] + _turns(axes, angles), np.array(spins)


def alternate(X1, X2, F1, F2, runs, rotation, rule, max_affinity, iterations, resume=None,
              assign_last=True, tree=None):
    """Alternate correspondences and alignment from a start rotation;
    (Z, rows, cols, rotation, iterations, block maps).  ``assign_last`` False: a run that reaches
    its ``iterations``-th alternation returns as soon as that alternation's Z is formed, before
    its assignment (a screened start, ranked by Z, that may never resume): rows and cols are then
    the previous alternation's pairs (None after none) and the rotation and maps those Z was
    formed with.  ``resume``: what such a run returned; the run continues exactly where it
    stopped (that Z's assignment first), up to ``iterations`` in all.  ``tree``: a cKDTree of X1
    for the start's nearest points (built when None; the starts of one matching share one)."""
    dim = X1.shape[1]
    if resume is None:
        turned = np.matmul(rotation.T, F2)              # the target's features in the source's frame
        # Start: each target node paired with the nearest source node once turned by ``rotation``.
        _, i0 = (cKDTree(X1) if tree is None else tree).query(X2 @ rotation)
        j0 = np.arange(X2.shape[0])
        maps = fit_block_maps(F1, turned, i0, j0, runs)
        Z = rows = cols = previous = None
        first = 1
    else:
        Z, rows, cols, rotation, first, maps = resume
        turned = np.matmul(rotation.T, F2)
        previous = None if rows is None else (rows.tobytes(), cols.tobytes())
    for iteration in range(first, iterations + 1):
        if Z is None:
            Z = affinity(F1, mixed(turned, maps, runs))
        if iteration == iterations and not assign_last:
            break
        rows, cols = assign(Z, rule)
        keep = reliable(Z[rows, cols], max_affinity)
        rows, cols = rows[keep], cols[keep]
        key = (rows.tobytes(), cols.tobytes())
        if key == previous or rows.size < dim + 1:
            break
        previous = key
        rotation, turned, maps = _alignment(X1, X2, F1, F2, runs, rows, cols)
        if iteration < iterations:
            Z = None
    return Z, rows, cols, rotation, iteration, maps


def _alignment(X1, X2, F1, F2, runs, rows, cols):
    """The rotation (Horn) fitted to the pairs, the target features it turns (rotation^T F2_n)
    and the block maps (:func:`fit_block_maps`) fitted to those."""
    rotation = horn_rotation(X1[rows], X2[cols])
    turned = np.matmul(rotation.T, F2)
    return rotation, turned, fit_block_maps(F1, turned, rows, cols, runs)


def horn_rotation(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The rotation of :func:`modalmorph.geometry.fit_similarity` (x, y) (m >= 2 pairs, unweighted),
    bit for bit, without its scale and translation, which the alternation does not use (the same
    centring and cross-covariance; CAP endocardium with bars, about 100 pairs: 56 against 99 us,
    timeit of both on the pairs of one alternation, least of 5 repeats, load about 4)."""
    a, b = x - x.mean(axis=0), y - y.mean(axis=0)
    return rotation_of(b.T @ a)


def best_alternation(X1, X2, F1, F2, runs, rule, max_affinity):
    """The alternation from the shapes' own orientation, unless the best run from a turned start
    (:func:`start_rotations`) has an objective (mean row minimum of Z) lower by more than
    :data:`ORIENTATION_MARGIN`.  The turned starts run :data:`SCREEN_ITERATIONS` alternations
    each, the last one's Z (their objective) without its assignment, which only a resumed run
    uses (one Hungarian per turned start saved); the one with the lowest objective then resumes,
    exactly as if it had not been stopped, up to :data:`MAX_ITERATIONS`, when that objective is
    below the given run's (else it is not resumed, and its screened objective is the turned one
    reported).  Returns what :func:`alternate` does, and its info in a dict ``orientation`` (which
    start won, both objectives, ``spin``: whether the winning start turns about an axis of
    near-symmetry (:func:`spin_starts`), and ``given_pairs``: the rows and columns of the run from
    the given orientation)."""
    starts, spins = _starts(X1)
    tree = cKDTree(X1)
    given = alternate(X1, X2, F1, F2, runs, starts[0], rule, max_affinity, MAX_ITERATIONS, tree=tree)
    given_score = _objective(given[0])
    best, best_score, best_start = given, np.inf, 0
    for number, start in enumerate(starts[1:], 1):
        run = alternate(X1, X2, F1, F2, runs, start, rule, max_affinity, SCREEN_ITERATIONS,
                        assign_last=False, tree=tree)
        score = _objective(run[0])
        if score < best_score:
            best, best_score, best_start = run, score, number
    # A screened start not already below the given orientation resumes in vain: it would need a
    # further 10 % (ORIENTATION_MARGIN) from its remaining alternations, and on the pairs of
    # bench/bench_matching.py such runs end at 0.993-1.028 of the given objective.
    if best_start and best[4] == SCREEN_ITERATIONS and best_score < given_score:
        best = alternate(X1, X2, F1, F2, runs, best[3], rule, max_affinity, MAX_ITERATIONS, resume=best)
        best_score = _objective(best[0])
    if not best_score < (1.0 - ORIENTATION_MARGIN) * given_score:
        best, best_start = given, 0
    orientation = dict(start=best_start, starts=len(starts), spin=bool(spins[best_start]),
                       given_objective=given_score,
                       best_turned_objective=best_score if len(starts) > 1 else None,
                       turned_deg=rotation_angle(best[3]), given_pairs=given[1:3])
    return best + (orientation,)


def _objective(Z: np.ndarray) -> float:
    """Mean over source nodes of the affinity to their modal nearest partner."""
    return float(np.mean(np.min(Z, axis=1)))


def modal_match(X1: np.ndarray, X2: np.ndarray, modes1: Modes, modes2: Modes, count: int,
                rule: str = "global", max_affinity: float = 4.0) -> ModalMatch:
    """Match normalised shapes X1 (n1, dim) and X2 (n2, dim) through their modes.

    The alternation runs from the normalised shapes as they are (centred, unit size) and from a
    few turns of them (:func:`start_rotations`); the given orientation's run is kept unless a
    turned run's nodes find modal partners closer by more than :data:`ORIENTATION_MARGIN` (see
    :func:`best_alternation`).  Rotations up to about 45 degrees are recovered; a near-symmetric
    shape turned further is ambiguous to any matcher and must be pre-aligned.

    Parameters
    ----------
    count : int
        Number of low-order non-rigid modes compared.
    rule : {'global', 'mutual'}
        Assignment rule.
    max_affinity : float
        Rejection threshold, a multiple of the median affinity of the assigned pairs.
    """
    count = int(min(count, modes1.elastic.size, modes2.elastic.size))
    F1, l1 = features(modes1, count)
    F2, l2 = features(modes2, count)
    runs = blocks(l1, l2)
    Z, rows, cols, _, iteration, _, orientation = best_alternation(X1, X2, F1, F2, runs, rule,
                                                                   max_affinity)
    given_rows, given_cols = orientation.pop("given_pairs")
    aff = np.min(Z, axis=1)
    aff[rows] = Z[rows, cols]
    info = dict(match_modes=count, blocks=[r.stop - r.start for r in runs], iterations=iteration,
                assignment=rule, orientation=orientation)
    given = _index(X1.shape[0], given_rows, given_cols) if orientation["start"] else None
    return ModalMatch(target_index=_index(X1.shape[0], rows, cols), affinity=aff, info=info,
                      given_index=given)


def _index(n1: int, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Pairs (rows, cols) as a source -> target index of n1 entries, -1 where unmatched."""
    target_index = np.full(n1, -1, dtype=np.int64)
    target_index[rows] = cols
    return target_index
