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

import warnings
from typing import Optional

import numpy as np
from scipy.spatial import cKDTree

from ..cells import CellLocator, cells_of
from ..errors import ModalMorphWarning
from ..geometry import bbox_diagonal
from ..shape import Shape

#: Vertices queried per direction on the intermediate frames of large shapes (an evenly strided
#: sample; the final frame is always measured on every vertex): the per-frame distances of a
#: 100,000-vertex surface would otherwise take seconds per frame.
DISTANCE_SAMPLE = 20_000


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
    points = np.asarray(points, dtype=np.float64)
    segments = np.asarray(segments, dtype=np.int64).reshape(-1, 2)
    if len(segments) < 2:
        return 0
    a, b = points[segments[:, 0]], points[segments[:, 1]]
    mid, half = 0.5 * (a + b), 0.5 * np.linalg.norm(b - a, axis=1)
    pairs = _near_pairs(mid, half)
    if not len(pairs):
        return 0
    i, j = pairs[:, 0], pairs[:, 1]
    shared = ((segments[i, 0] == segments[j, 0]) | (segments[i, 0] == segments[j, 1])
              | (segments[i, 1] == segments[j, 0]) | (segments[i, 1] == segments[j, 1]))
    i, j = i[~shared], j[~shared]
    return int(np.count_nonzero(_segments_meet(a[i], b[i], a[j], b[j])))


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
    """Triangles whose normal at ``points`` points against (or is zero compared with) the
    normal at ``source`` (3D; both (n, 3), the triangles (t, 3) vertex indices)."""
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if not len(triangles):
        return 0

    def normals(x):
        x = np.asarray(x, dtype=np.float64)
        return np.cross(x[triangles[:, 1]] - x[triangles[:, 0]], x[triangles[:, 2]] - x[triangles[:, 0]])

    n0 = normals(source)
    ok = np.sum(n0 * n0, axis=1) > 0                     # degenerate in the source: no orientation
    return int(np.count_nonzero(np.sum(normals(points) * n0, axis=1)[ok] <= 0))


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
    for f, x in enumerate(frames):
        last = f == len(frames) - 1
        own = _sample(len(x), len(x) if last else DISTANCE_SAMPLE)
        theirs = _sample(target.n, target.n if last else DISTANCE_SAMPLE)
        frame_cells = CellLocator(Shape(x, source.lines, source.polys))
        dist[f] = cell_distances(x[own], target_cells, frame_cells, target.points[theirs])
        if kind == "segments" and source.dim == 2:
            crossings[f] = self_intersections(x, cells)
        elif kind == "triangles":
            flipped[f] = flipped_triangles(x, source.points, cells)
    base = self_intersections(source.points, cells) if (kind == "segments" and source.dim == 2) else 0
    folds = int(np.count_nonzero((crossings > base) | (flipped > 0)))
    return dict(mean_distance=dist[:, 0] / diag, hausdorff=dist[:, 1] / diag, excursion=excursion,
                overshoot=overshoot, self_intersections=crossings, flipped_triangles=flipped,
                strain_energy=np.asarray(strain_energy, dtype=np.float64), folds=folds)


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
