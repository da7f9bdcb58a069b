"""Per-frame quality of a morph: how far the frames stray from straight paths, how far they
overshoot, whether they fold, and how close they are to the target's surface.

Pure functions of the frames and the two shapes (numpy/scipy only).  Lengths are divided by the
target's bounding-box diagonal, so every distance here is dimensionless.

* **Excursion** of a vertex: its distance from the ray that starts at its source position and
  passes through its final position (the straight path and its continuation); the frame's value
  is the largest over its vertices.  A vertex that does not move has the ray replaced by its
  source position.
* **Overshoot**: how far a vertex has gone past its final position along that ray (0 before it).
* **Self-intersections** (2D): pairs of segments of the contour that cross or touch and share no
  vertex.
* **Flipped triangles** (3D): triangles whose normal points against the source's (a triangle
  turned inside out, or folded flat: a zero normal counts).
* **Distances** to the target, vertex to cell and symmetric: every frame vertex to the target's
  cells and every target vertex to the frame's cells (see :mod:`modalmorph.cells`); the mean is
  the mean of the two directions' means, the Hausdorff distance the largest of all.
"""
from __future__ import annotations

import math
import warnings
from typing import Optional

import numpy as np
from scipy.spatial import cKDTree

from ..cells import SMALL_CELLS, CellLocator, cells_of, small_cell_distances
from ..errors import ModalMorphWarning
from ..geometry import bbox_diagonal, inside_out, proper_rotations, triangle_normals
from ..shape import Shape

#: Vertices queried per direction on the intermediate frames of large shapes (an evenly strided
#: sample; the final frame is always measured on every vertex): the per-frame distances of a
#: 100,000-vertex surface would otherwise take seconds per frame.  On Conte69 100,000 -> 90,000
#: (20 frames) the metrics took 35 CPU s with 20,000 and 15 s with 5,000, out of a 60-s budget
#: for match and morph; a strided 5,000 still covers every region of the surface (one vertex in
#: 20 there).
DISTANCE_SAMPLE = 5_000

#: Vertices, cells or target vertices per frame times frames measured in one vectorised pass
#: (see :func:`_frame_groups`): every frame of a paper-size morph at once.
STACK_LIMIT = 60_000


def path_deviation(frames: np.ndarray, source: np.ndarray, final: Optional[np.ndarray] = None,
                   diagonal: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Largest excursion from the straight path and largest overshoot, per frame.

    Parameters
    ----------
    frames : (F, n, dim) float array
        Vertex positions of every frame, any length unit.
    source : (n, dim) float array
        Where each vertex starts (the source shape).
    final : (n, dim) float array, optional
        Where each vertex ends; the last frame by default.
    diagonal : float
        Length the results are divided by (the target's bounding-box diagonal), same unit.

    Returns
    -------
    excursion, overshoot : (F,) float arrays
        Dimensionless (over ``diagonal``); see the module's description.
    """
    frames = np.asarray(frames, dtype=np.float64)
    source = np.asarray(source, dtype=np.float64)
    final = frames[-1] if final is None else np.asarray(final, dtype=np.float64)
    path = final - source                                               # (n, dim)
    length2 = np.sum(path * path, axis=1)
    rel = frames - source[None]                                         # (F, n, dim)
    s = np.divide(np.einsum("fnd,nd->fn", rel, path), length2[None],
                  out=np.zeros(frames.shape[:2]), where=length2[None] > 0)
    on_ray = np.maximum(s, 0.0)[..., None] * path[None]
    excursion = np.sqrt(np.sum((rel - on_ray) ** 2, axis=2))
    overshoot = np.maximum(s - 1.0, 0.0) * np.sqrt(length2)[None]
    return excursion.max(axis=1) / diagonal, overshoot.max(axis=1) / diagonal


def self_intersections(points: np.ndarray, segments: np.ndarray) -> int:
    """Number of pairs of segments that cross or touch and share no vertex (a 2D contour).

    Parameters
    ----------
    points : (n, 2) float array
        Vertex positions.
    segments : (m, 2) int array
        Vertex indices of every segment.

    Candidate pairs are those whose midpoints are closer than the sum of their half-lengths
    (a k-d tree on the midpoints, grouped by half-length so a few long segments do not widen every
    search), then an exact orientation test: O(m log m) for a contour of even spacing.
    """
    return int(frame_self_intersections(np.asarray(points, dtype=np.float64)[None], segments)[0])


def frame_self_intersections(frames: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """:func:`self_intersections` of every frame (F, n, 2) of one contour's segments (m, 2), as an
    (F,) int array, in one pass: the frames' midpoints are lifted apart on a third axis
    (:func:`_lift`), so one k-d tree search finds every frame's candidate pairs and no pair of two
    frames."""
    frames = np.asarray(frames, dtype=np.float64)
    segments = np.asarray(segments, dtype=np.int64).reshape(-1, 2)
    count, m = len(frames), len(segments)
    if m < 2 or not count:
        return np.zeros(count, dtype=np.int64)
    a = frames[:, segments[:, 0]].reshape(-1, 2)                       # (F m, 2), frame-major
    b = frames[:, segments[:, 1]].reshape(-1, 2)
    mid, half = 0.5 * (a + b), 0.5 * np.linalg.norm(b - a, axis=1)
    if count > 1:
        mid = _lift(mid, np.repeat(np.arange(count), m), _extent(frames))
    pairs = _near_pairs(mid, half)
    if not len(pairs):
        return np.zeros(count, dtype=np.int64)
    i, j = pairs[:, 0], pairs[:, 1]
    si, sj = segments[i % m], segments[j % m]
    shared = ((si[:, 0] == sj[:, 0]) | (si[:, 0] == sj[:, 1])
              | (si[:, 1] == sj[:, 0]) | (si[:, 1] == sj[:, 1]))
    i, j = i[~shared], j[~shared]
    meet = _segments_meet(a[i], b[i], a[j], b[j])
    return np.bincount(i[meet] // m, minlength=count).astype(np.int64)


def _extent(*point_sets: np.ndarray) -> float:
    """Diagonal of the bounding box of every point of the given (..., dim) arrays."""
    flat = [np.asarray(p, dtype=np.float64).reshape(-1, p.shape[-1]) for p in point_sets]
    lo = np.min([f.min(axis=0) for f in flat], axis=0)
    hi = np.max([f.max(axis=0) for f in flat], axis=0)
    return float(np.linalg.norm(hi - lo))


def _lift(points: np.ndarray, level: np.ndarray, extent: float) -> np.ndarray:
    """Points (p, dim) with an extra last coordinate ``level * L`` (p,), L the power of 2 at least
    twice ``extent``: points of one level keep their coordinates and distances exactly (their
    extra coordinates are equal multiples of a power of 2, and so are their cells' centroids), and
    any two of different levels are more than ``extent`` apart, farther than any two points of
    one level (all within ``extent``)."""
    _, exponent = math.frexp(extent)
    lift = math.ldexp(1.0, exponent + 1)
    return np.column_stack([points, level * lift])


def _near_pairs(mid: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Pairs (i < j) of segments whose midpoints are within the sum of their half-lengths."""
    positive = half[half > 0]
    base = float(np.median(positive)) if positive.size else 1.0
    group = np.maximum(np.floor(np.log2(np.maximum(half, 1e-300) / (2.0 * base))), -1).astype(np.int64)
    members = [np.flatnonzero(group == g) for g in np.unique(group)]
    trees = [cKDTree(mid[m]) for m in members]
    reach = [float(half[m].max()) for m in members]
    out = []
    for g, (mg, tg) in enumerate(zip(members, trees)):
        p = tg.query_pairs(2.0 * reach[g], output_type="ndarray")
        out.append(mg[p])
        for h in range(g + 1, len(members)):
            sdm = tg.sparse_distance_matrix(trees[h], reach[g] + reach[h], output_type="ndarray")
            out.append(np.column_stack([mg[sdm["i"]], members[h][sdm["j"]]]))
    pairs = np.concatenate([p.reshape(-1, 2) for p in out]).astype(np.int64)
    i, j = np.minimum(pairs[:, 0], pairs[:, 1]), np.maximum(pairs[:, 0], pairs[:, 1])
    keep = np.linalg.norm(mid[i] - mid[j], axis=1) <= half[i] + half[j]
    return np.column_stack([i[keep], j[keep]])


def _cross(o: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """z of (p - o) x (q - o), row by row."""
    return (p[:, 0] - o[:, 0]) * (q[:, 1] - o[:, 1]) - (p[:, 1] - o[:, 1]) * (q[:, 0] - o[:, 0])


def _segments_meet(a, b, c, d) -> np.ndarray:
    """Whether segments a-b and c-d (rows) cross or touch, collinear overlaps included."""
    o1, o2, o3, o4 = _cross(a, b, c), _cross(a, b, d), _cross(c, d, a), _cross(c, d, b)
    proper = (o1 * o2 <= 0) & (o3 * o4 <= 0)
    collinear = (o1 == 0) & (o2 == 0) & (o3 == 0) & (o4 == 0)
    lo1, hi1, lo2, hi2 = np.minimum(a, b), np.maximum(a, b), np.minimum(c, d), np.maximum(c, d)
    overlap = np.all((lo1 <= hi2) & (lo2 <= hi1), axis=1)
    return np.where(collinear, overlap, proper)


def flipped_triangles(points: np.ndarray, source: np.ndarray, triangles: np.ndarray) -> int:
    """Triangles turned inside out at ``points`` against ``source`` (3D; both (n, 3), the triangles
    (t, 3) vertex indices): whose normal points against (or is zero beside) the source normal
    turned by the rotation that best fits ``source`` onto ``points`` (Kabsch, about the
    centroids), so a rigid turn of any angle flips none."""
    return int(frame_flipped_triangles(np.asarray(points, dtype=np.float64)[None], source, triangles)[0])


def frame_flipped_triangles(frames: np.ndarray, source: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """:func:`flipped_triangles` of every frame (F, n, 3), an (F,) int array."""
    return np.count_nonzero(frame_flipped_mask(frames, source, triangles), axis=1).astype(np.int64)


def frame_flipped_mask(frames: np.ndarray, source: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Which triangles (t, 3) each frame (F, n, 3) turns inside out (the test of
    :func:`flipped_triangles`), an (F, t) bool array; a triangle degenerate in the source has no
    orientation and is never flipped."""
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    frames = np.asarray(frames, dtype=np.float64)
    flipped = np.zeros((len(frames), len(triangles)), dtype=bool)
    if not len(triangles):
        return flipped
    source = np.asarray(source, dtype=np.float64)
    n0 = triangle_normals(source, triangles)
    ok = np.sum(n0 * n0, axis=1) > 0                     # degenerate in the source: no orientation
    centred = source - source.mean(axis=0)
    turns = proper_rotations(np.einsum("fnb,na->fba", frames - frames.mean(axis=1, keepdims=True),
                                       centred))
    turned = np.einsum("fab,tb->fta", turns, n0[ok])
    flipped[:, ok] = inside_out(triangle_normals(frames, triangles)[:, ok], turned)
    return flipped


def cell_distances(points: np.ndarray, target: CellLocator, frame: CellLocator,
                   target_points: np.ndarray) -> tuple[float, float]:
    """Symmetric vertex-to-cell distances between a frame and the target, in their unit.

    Parameters
    ----------
    points : (p, dim) float array
        Frame vertices to measure (all, or a sample).
    target : CellLocator
        The target's cells.
    frame : CellLocator
        The frame's cells.
    target_points : (q, dim) float array
        Target vertices to measure (all, or a sample).

    Returns
    -------
    mean, hausdorff : float
        Mean of the two directions' mean distances; largest distance in either direction.
    """
    d1 = target.query(points).distance
    d2 = frame.query(target_points).distance
    return 0.5 * (float(d1.mean()) + float(d2.mean())), max(float(d1.max()), float(d2.max()))


def _sample(n: int, limit: int) -> np.ndarray:
    """Indices of at most ``limit`` of n items, evenly strided (all when n <= limit)."""
    return np.arange(n) if n <= limit else np.linspace(0, n - 1, limit).round().astype(np.int64)


def frame_metrics(frames: np.ndarray, source: Shape, target: Shape,
                  strain_energy: np.ndarray, final: Optional[np.ndarray] = None,
                  target_cells: Optional[CellLocator] = None) -> dict:
    """Every per-frame quality measure of a morph.

    Parameters
    ----------
    frames : (F, n, dim) float array
        The morph's frames, in the source's unit; they carry the source's cells.
    source, target : Shape
        The morph's shapes (the frames' cells are the source's).
    strain_energy : (F,) float array
        Strain energy of every frame (computed by the dynamics, dimensionless).
    final : (n, dim) float array, optional
        The settled shape the paths run to (the last frame by default).
    target_cells : CellLocator, optional
        A locator of ``target``'s cells already built (one is built otherwise).

    Returns
    -------
    dict
        Per frame, arrays of length F: ``mean_distance``, ``hausdorff`` (vertex to cell,
        symmetric), ``excursion``, ``overshoot`` (all over the target's bounding-box diagonal),
        ``self_intersections`` (2D contours; 0 without segments), ``flipped_triangles`` (3D; 0
        without triangles), ``strain_energy``; and ``folds``: the number of frames with more
        self-intersections than the source, or with a flipped triangle.
    """
    frames = np.asarray(frames, dtype=np.float64)
    diag = bbox_diagonal(target.points)
    excursion, overshoot = path_deviation(frames, source.points, final, diag)
    cells, kind = cells_of(source)
    target_cells = CellLocator(target) if target_cells is None else target_cells
    crossings = np.zeros(len(frames), dtype=np.int64)
    flipped = np.zeros(len(frames), dtype=np.int64)
    dist = np.zeros((len(frames), 2))
    for group in _frame_groups(len(frames), max(len(cells), source.n, target.n)):
        dist[group] = _group_distances(frames[group], group.stop == len(frames), cells, kind,
                                       target_cells, target.points)
        if kind == "segments" and source.dim == 2:
            crossings[group] = frame_self_intersections(frames[group], cells)
        elif kind == "triangles":
            flipped[group] = frame_flipped_triangles(frames[group], source.points, cells)
    base = self_intersections(source.points, cells) if (kind == "segments" and source.dim == 2) else 0
    folds = int(np.count_nonzero((crossings > base) | (flipped > 0)))
    return dict(mean_distance=dist[:, 0] / diag, hausdorff=dist[:, 1] / diag, excursion=excursion,
                overshoot=overshoot, self_intersections=crossings, flipped_triangles=flipped,
                strain_energy=np.asarray(strain_energy, dtype=np.float64), folds=folds)


def _frame_groups(count: int, size: int) -> list[slice]:
    """Consecutive frames measured together: up to :data:`STACK_LIMIT` vertices, cells or target
    vertices (``size`` per frame) in a group, so its temporary arrays stay small."""
    per = max(1, STACK_LIMIT // max(size, 1))
    return [slice(start, min(start + per, count)) for start in range(0, count, per)]


def _group_distances(frames: np.ndarray, ends: bool, cells: np.ndarray, kind: str,
                     target: CellLocator, target_points: np.ndarray) -> np.ndarray:
    """:func:`cell_distances` (G, 2) of consecutive frames (G, n, dim) of one topology (``cells``
    of ``kind``, see :func:`modalmorph.cells.cells_of`); ``ends``: the last one is the morph's
    final frame, measured on every vertex (the others on :data:`DISTANCE_SAMPLE` per direction).

    One query of every frame's vertices on the target's cells, and one of the target's vertices on
    every frame's cells at once: by bounded pairs (:func:`modalmorph.cells.small_cell_distances`)
    on shapes of few cells; otherwise the frames are lifted apart on an extra axis
    (:func:`_lift`), one locator holds them all, and each frame's target vertices are lifted
    with it.
    """
    count, n = frames.shape[:2]
    last = count - 1 if ends else -1
    own = [_sample(n, n if f == last else DISTANCE_SAMPLE) for f in range(count)]
    theirs = [_sample(len(target_points), len(target_points) if f == last else DISTANCE_SAMPLE)
              for f in range(count)]
    mine = np.concatenate([frames[f, i] for f, i in enumerate(own)])
    if _small(target.cells, target.kind):
        d1 = target.pairs.distances(mine)[0]
    else:
        d1 = target.query(mine).distance
    if _small(cells, kind) and all(len(i) == len(theirs[0]) for i in theirs):
        # Every frame measured at the same target vertices (not sampled, or all sampled).
        d2 = small_cell_distances(frames, cells, kind, target_points[theirs[0]]).ravel()
    elif count == 1:
        d2 = CellLocator.on_cells(frames[0], cells, kind).query(target_points[theirs[0]]).distance
    else:
        queries = np.concatenate([target_points[i] for i in theirs])
        level = np.repeat(np.arange(count), [len(i) for i in theirs])
        extent = _extent(frames, target_points)
        stacked = _lift(frames.reshape(-1, frames.shape[2]), np.repeat(np.arange(count), n), extent)
        offsets = (np.arange(count) * n)[:, None, None]
        frame_cells = CellLocator.on_cells(stacked, (cells[None] + offsets).reshape(-1, cells.shape[1]),
                                           kind)
        d2 = frame_cells.query(_lift(queries, level, extent)).distance
    if all(len(i) == len(own[0]) for i in own) and all(len(i) == len(theirs[0]) for i in theirs):
        # As many vertices every frame, each way: one reduction per direction for all frames (a
        # row's mean is the 1-d mean of its values, bit for bit).
        a, b = d1.reshape(count, -1), d2.reshape(count, -1)
        return np.column_stack([0.5 * (a.mean(axis=1) + b.mean(axis=1)),
                                np.maximum(a.max(axis=1), b.max(axis=1))])
    out = np.empty((count, 2))
    s1 = np.cumsum([0] + [len(i) for i in own])
    s2 = np.cumsum([0] + [len(i) for i in theirs])
    for f in range(count):
        a, b = d1[s1[f]:s1[f + 1]], d2[s2[f]:s2[f + 1]]
        out[f] = 0.5 * (float(a.mean()) + float(b.mean())), max(float(a.max()), float(b.max()))
    return out


def _small(cells: np.ndarray, kind: str) -> bool:
    """Whether a shape's cells are measured by bounded pairs rather than a locator."""
    return kind != "vertices" and len(cells) <= SMALL_CELLS


def warn_folds(metrics: dict, what: str = "the morph") -> None:
    """Warn (:class:`ModalMorphWarning`) when ``metrics['folds']`` counts folding frames."""
    folds = int(metrics.get("folds", 0))
    if not folds:
        return
    crossings, flipped = int(np.max(metrics["self_intersections"])), int(np.max(metrics["flipped_triangles"]))
    worst = f"{crossings} self-intersections" if crossings else f"{flipped} flipped triangles"
    warnings.warn(f"{folds} frame{'s fold' if folds != 1 else ' folds'} in {what} (up to {worst}); "
                  "see metrics['self_intersections'] and metrics['flipped_triangles']",
                  ModalMorphWarning, stacklevel=3)
