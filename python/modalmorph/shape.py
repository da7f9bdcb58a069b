"""Shapes: an (n, dim) point array with optional polyline / polygon connectivity, and its checks."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .errors import ModalMorphError

#: Smallest node count a model is built on, per dimension.  With fewer, the retained modes cannot
#: represent a change of shape: a 4-point contour ended 27 % of the target's diagonal from its goals
#: (further from the target than it started), 5-12 points barely approached a dense target, while
#: 16-20 points reached 3 % and 2 % (synthetic contour pairs, 200 target points).
MIN_POINTS = {2: 8, 3: 10}

#: Largest ratio of the two models' node counts: modal matching compares like with like, and a
#: 10-point source matched to a 5,000-point target was scrambled.
MAX_NODE_RATIO = 20.0


@dataclass(frozen=True)
class Shape:
    """A 2D contour or a 3D surface sampled at nodes.

    Parameters
    ----------
    points : (n, dim) float array
        Node coordinates, any length unit (results scale with it).
    lines : sequence of int arrays
        Polylines (each an ordered list of node indices); a closed contour repeats its first index.
    polys : sequence of int arrays
        Polygons (triangles or larger, counter-clockwise or not) of a surface.
    """

    points: np.ndarray
    lines: tuple = field(default=())
    polys: tuple = field(default=())

    @property
    def n(self) -> int:
        """Number of nodes."""
        return int(self.points.shape[0])

    @property
    def dim(self) -> int:
        """Spatial dimension, 2 or 3."""
        return int(self.points.shape[1])

    def edges(self) -> np.ndarray:
        """Unique undirected edges (m, 2) of the polylines and polygon boundaries, sorted."""
        pairs = []
        for line in self.lines:
            line = np.asarray(line, dtype=np.int64)
            if line.size >= 2:
                pairs.append(np.column_stack([line[:-1], line[1:]]))
        for size, polys in _by_size(self.polys).items():
            if size >= 2:
                pairs.append(np.column_stack([polys.ravel(), np.roll(polys, -1, axis=1).ravel()]))
        if not pairs:
            return np.zeros((0, 2), dtype=np.int64)
        e = np.concatenate(pairs)
        return unique_edges(e[e[:, 0] != e[:, 1]])

    def triangles(self) -> np.ndarray:
        """The polygons fanned into triangles, (t, 3) int."""
        tris = [np.column_stack([polys[:, 0], polys[:, i], polys[:, i + 1]])
                for size, polys in _by_size(self.polys).items() for i in range(1, size - 1)]
        return np.concatenate(tris).astype(np.int64) if tris else np.zeros((0, 3), dtype=np.int64)


def _by_size(cells: tuple) -> dict:
    """Cells grouped by their point count: size -> (count, size) int array (vectorised access)."""
    groups: dict = {}
    for c in cells:
        groups.setdefault(len(c), []).append(c)
    return {size: np.asarray(group, dtype=np.int64).reshape(-1, size) for size, group in groups.items()}


def unique_edges(pairs: np.ndarray) -> np.ndarray:
    """Unique undirected edges of an (m, 2) integer array of point-index pairs.

    Returns the rows (i, j), i <= j, in lexicographic order and the input's dtype: the result of
    ``np.unique(np.sort(pairs, axis=1), axis=0)``, which compares rows as opaque records and is
    many times slower than sorting one int64 key per row, as here (the index span must stay below
    3e9 for the key to fit).  The keys are deduplicated by hand, not with ``np.unique``: numpy
    2.x's is tens of times slower than a sort on a million keys.
    """
    pairs = np.asarray(pairs)
    if len(pairs) == 0:
        return np.zeros((0, 2), dtype=pairs.dtype)
    i = np.minimum(pairs[:, 0], pairs[:, 1]).astype(np.int64)
    j = np.maximum(pairs[:, 0], pairs[:, 1]).astype(np.int64)
    lo = int(i.min())
    span = int(j.max()) - lo + 1
    key = np.sort((i - lo) * span + (j - lo))
    key = key[np.concatenate([[True], key[1:] != key[:-1]])]
    out = np.empty((len(key), 2), dtype=pairs.dtype)
    out[:, 0] = key // span + lo
    out[:, 1] = key % span + lo
    return out


def _as_index_arrays(cells: Sequence | None, n: int, what: str, name: str) -> tuple:
    """Validated cells: a tuple of int64 index arrays, empty cells dropped.

    The cells are checked all at once (per-cell checks in a Python loop took over a second for
    200,000 triangles); an error names the first offending cell, as a check cell by cell would.
    """
    if cells is None:
        return ()
    if isinstance(cells, np.ndarray) and cells.ndim == 2:
        if cells.size == 0:
            return ()
        if not np.issubdtype(cells.dtype, np.integer):
            raise ModalMorphError(f"{name}: {what} must hold integer point indices")
        _check_range(cells, cells.min(axis=1), cells.max(axis=1), n, what, name)
        return tuple(cells.astype(np.int64))
    arrays = [a for a in (np.asarray(c) for c in cells) if a.size]
    # The cells before the first non-integer one are range-checked first: a check cell by cell
    # reports an index out of range before a later cell's type.
    integer = {dt: np.issubdtype(dt, np.integer) for dt in {a.dtype for a in arrays}}
    stop = next((k for k, a in enumerate(arrays) if not integer[a.dtype]), len(arrays))
    good = arrays[:stop]
    flat_cells = all(a.ndim == 1 for a in good)
    if good:
        flat = np.concatenate(good if flat_cells else [a.ravel() for a in good],
                              dtype=np.int64, casting="unsafe")
        sizes = np.array([a.size for a in good])
        starts = np.cumsum(sizes) - sizes
        _check_range(good, np.minimum.reduceat(flat, starts), np.maximum.reduceat(flat, starts),
                     n, what, name)
    if stop < len(arrays):
        raise ModalMorphError(f"{name}: {what} must hold integer point indices")
    if not good:
        return ()
    if flat_cells and np.all(sizes == sizes[0]):
        return tuple(flat.reshape(len(good), -1))
    return tuple(flat[s:s + a.size].reshape(a.shape) for s, a in zip(starts.tolist(), good))


def _check_range(cells, lo: np.ndarray, hi: np.ndarray, n: int, what: str, name: str) -> None:
    """Raise for the first cell whose smallest (``lo``) or largest (``hi``) index is not in [0, n)."""
    bad = np.flatnonzero((lo < 0) | (hi >= n))
    if len(bad):
        k = int(bad[0])
        index = int(lo[k]) if lo[k] < 0 else int(hi[k])
        raise ModalMorphError(f"{name}: a {what[:-1]} refers to point {index}, "
                              f"but the shape has {n} points (indices 0 to {n - 1})")


def as_shape(obj, name: str = "shape", lines=None, polys=None, planar: bool = False) -> Shape:
    """Coerce a Shape or an (n, 2|3) array-like into a validated :class:`Shape`.

    ``planar``: 3D points all in one plane are accepted (a contour on an oblique plane, read
    before it is known whether the other shape shares its plane: :mod:`modalmorph.plane`).

    Raises
    ------
    ModalMorphError
        When the points are empty, too few, not finite, duplicated, or degenerate (all on one line,
        or, in 3D and not ``planar``, all in one plane: then the message names the fixes).
    """
    if isinstance(obj, Shape):
        pts, lines, polys = obj.points, obj.lines, obj.polys
    else:
        pts = obj
    pts = real_array(pts, name)
    if pts.ndim != 2 or pts.shape[0] == 0:
        if pts.size == 0:
            raise ModalMorphError(f"{name} is empty: it has no points")
        raise ModalMorphError(f"{name}: points must be an (n, 2) or (n, 3) array, got shape {pts.shape}")
    if pts.shape[1] not in (2, 3):
        raise ModalMorphError(f"{name}: points must have 2 or 3 coordinates, got {pts.shape[1]}")
    bad = ~np.isfinite(pts).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ModalMorphError(f"{name}: point {i} has a NaN or infinite coordinate "
                              f"({bad.sum()} such points); remove or repair them")
    n, dim = pts.shape
    if n < MIN_POINTS[dim]:
        raise ModalMorphError(f"{name} has {n} point{'s' if n != 1 else ''}; a meaningful {dim}D "
                              f"model needs at least {MIN_POINTS[dim]} (sample the "
                              f"{'contour' if dim == 2 else 'surface'} more densely)")
    _check_range_of_coordinates(pts, name)
    _check_duplicates(pts, name)
    _check_degenerate(pts, name, planar)
    return Shape(points=pts, lines=_as_index_arrays(lines, n, "lines", name),
                 polys=_as_index_arrays(polys, n, "polys", name))


#: Largest coordinate magnitude and smallest extent accepted, in the input's unit: the engine
#: squares raw coordinates (distances, spacings, similarity fits), and sums of squares over a
#: million points must stay within double precision's range (1e+-308).
COORDINATE_RANGE = (1e-100, 1e100)


def real_array(obj, name: str) -> np.ndarray:
    """``obj`` as a float64 array; complex, boolean, text or ragged input is refused, not cast."""
    try:
        raw = np.asarray(obj)
    except (TypeError, ValueError) as exc:
        raise ModalMorphError(f"{name}: points must be a numeric (n, 2) or (n, 3) array "
                              f"({' '.join(str(exc).split())[:80]})") from None
    if np.iscomplexobj(raw):
        raise ModalMorphError(f"{name}: points must be real numbers, got complex ones; pass the real "
                              "part (np.real) if that is what you mean")
    if raw.dtype.kind not in "iuf" and raw.size:
        if raw.dtype.kind == "O":
            try:
                raw = np.array(raw.tolist(), dtype=np.float64)
            except (TypeError, ValueError) as exc:
                raise ModalMorphError(f"{name}: points must be a numeric (n, 2) or (n, 3) array "
                                      f"({' '.join(str(exc).split())[:80]})") from None
        else:
            raise ModalMorphError(f"{name}: points must be a numeric (n, 2) or (n, 3) array, got an "
                                  f"array of {raw.dtype} ({raw.dtype.kind!r} kind)")
    return np.array(raw, dtype=np.float64)


def _check_range_of_coordinates(pts: np.ndarray, name: str) -> None:
    """Refuse coordinates too large or a shape too small for squared distances (see
    :data:`COORDINATE_RANGE`); the extent is computed without squaring."""
    low, high = COORDINATE_RANGE
    biggest = float(np.max(np.abs(pts)))
    extent = float(np.max(pts.max(axis=0) / 2 - pts.min(axis=0) / 2)) * 2
    if biggest > high:
        raise ModalMorphError(f"{name}: coordinates up to {biggest:.3g} are beyond the supported "
                              f"{high:g}; express the shape in a smaller unit (results scale with it)")
    if extent < low:
        raise ModalMorphError(f"{name}: the shape spans only {extent:.3g}, below the supported "
                              f"{low:g}; express it in a larger unit (results scale with it)")


def check_sampling(n_source: int, n_target: int) -> None:
    """Refuse two models whose node counts differ by more than :data:`MAX_NODE_RATIO` times."""
    few, many = sorted((int(n_source), int(n_target)))
    if many > MAX_NODE_RATIO * few:
        denser = "target" if n_target > n_source else "source"
        raise ModalMorphError(
            f"the {denser} model has {many} nodes and the other {few}: more than {MAX_NODE_RATIO:g} "
            f"times as many, too unlike for modal matching; resample the {denser} to a similar "
            "density (vtkQuadricDecimation, ParaView's Decimate or Resample To Point Cloud) or the "
            "other more densely")


def _check_duplicates(pts: np.ndarray, name: str) -> None:
    # Relative to the shape's own size (centred and scaled first), so no squared distance under-
    # or overflows whatever the unit.
    centre = pts.min(axis=0) / 2 + pts.max(axis=0) / 2
    half = float(np.max(pts.max(axis=0) / 2 - pts.min(axis=0) / 2))
    unit = (pts - centre) / half if half > 0 else pts - centre
    diag = float(np.linalg.norm(unit.max(axis=0) - unit.min(axis=0)))
    tol = 1e-9 * diag if diag > 0 else 0.0
    pairs = cKDTree(unit).query_pairs(max(tol, np.finfo(float).tiny), output_type="ndarray")
    if len(pairs):
        i, j = (int(v) for v in pairs[0])
        raise ModalMorphError(
            f"{name}: points {i} and {j} coincide ({len(pairs)} coincident pair"
            f"{'s' if len(pairs) != 1 else ''}); merge duplicate points first "
            "(modalmorph.merge_duplicates, vtkCleanPolyData or ParaView's Clean filter)")


#: Spread of points along a direction (a singular value of the centred points) over their largest
#: spread, at or below which they do not extend along it: all on one line (the second) or, in 3D,
#: in one plane (the third).
FLAT_RTOL = 1e-9


def spread(pts: np.ndarray, directions: bool = False) -> tuple:
    """The centroid (dim,) of points (n, dim) and the singular values (dim,) of the points about
    it, over their largest coordinate offset (so no unit under- or overflows); with
    ``directions`` also the principal directions (dim, dim), one per row (the SVD's V^T)."""
    centre = pts.mean(axis=0)
    centred = pts - centre
    top = float(np.max(np.abs(centred)))
    scaled = centred / top if top > 0 else centred
    if not directions:
        return centre, np.linalg.svd(scaled, compute_uv=False)
    _, s, Vt = np.linalg.svd(scaled, full_matrices=False)
    return centre, s, Vt


def _check_degenerate(pts: np.ndarray, name: str, planar: bool = False) -> None:
    _, s = spread(pts)
    if s[0] == 0 or s[1] <= FLAT_RTOL * s[0]:
        raise ModalMorphError(f"{name}: all points lie on one line; a contour or surface needs "
                              "points spread in at least two directions")
    if pts.shape[1] == 3 and s[2] <= FLAT_RTOL * s[0] and not planar:
        raise ModalMorphError(f"{name}: all points lie in one plane; a contour on an oblique plane is "
                              "matched in that plane when the other shape lies in it too (give both "
                              "in one plane), or dim=2 / --dim 2 projects both onto x, y")


def merge_duplicates(points: np.ndarray, tol: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Merge points closer than ``tol`` (same unit as the points; 0 merges exact copies).

    Returns
    -------
    unique : (u, dim) array
        The kept points (each group's lowest index, in input order).
    index : (n,) int array
        For every input point, its row in ``unique``.
    """
    pts = np.asarray(points, dtype=np.float64)
    n = pts.shape[0]
    pairs = cKDTree(pts).query_pairs(max(tol, np.finfo(float).tiny), output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    count, labels = connected_components(graph, directed=False)
    first = np.full(count, n)
    np.minimum.at(first, labels, np.arange(n))
    order = np.argsort(first)
    rank = np.empty(count, dtype=np.int64)
    rank[order] = np.arange(count)
    return pts[first[order]], rank[labels]


def infer_dim(points: np.ndarray, dim: int | None = None) -> int:
    """2 when the points are 2D or 3D with a constant last coordinate, else 3 (``dim`` overrides)."""
    pts = np.asarray(points, dtype=np.float64)
    if dim is not None:
        if dim not in (2, 3):
            raise ModalMorphError(f"dim must be 2 or 3, got {dim}")
        if dim == 3 and pts.shape[1] == 2:
            raise ModalMorphError("dim=3 was asked for 2D points")
        return dim
    if pts.ndim == 2 and pts.shape[1] == 3 and pts.shape[0] > 0:
        z = pts[:, 2]
        # A range beyond the largest float is inf (not flat) and one of infinite coordinates NaN
        # (not flat either): quietly, since the points' own check names those coordinates.
        with np.errstate(over="ignore", invalid="ignore"):
            span = float(np.ptp(pts[:, :2], axis=0).max()) if pts.shape[0] > 1 else 0.0
            if np.all(np.isfinite(z)) and float(np.ptp(z)) <= 1e-12 * max(span, 1.0):
                return 2
        return 3
    return int(pts.shape[1]) if pts.ndim == 2 else 3
