"""Closest points on a shape's cells: polyline segments, triangles, or (without cells) vertices.

Which cells a shape is measured on:

* 2D: the segments of its polylines and polygon sides (:meth:`Shape.edges`). A 2D point list
  without cells is NOT closed into a polygon in point order (the order of a point list is not
  known to be the contour's): its vertices are used.
* 3D: the triangles of its polygons (polygons of more than 3 vertices fanned, see
  :meth:`Shape.triangles`); a 3D shape with polylines only uses their segments; without cells,
  its vertices.

scipy has no point-to-segment or point-to-triangle distance, so the exact distances are written
here, vectorised over (query, candidate cell) pairs.  Candidates come from a k-d tree on the cell
centroids: a cell whose centroid is at distance ``d`` from the query is at least ``d - r`` from
it, ``r`` the largest distance of its vertices from its centroid.  A query's k nearest
centroids are evaluated exactly unless that bound already rules them out; once the best distance
found is below ``d_k - R`` (``d_k`` the k-th centroid's distance, ``R`` the largest ``r``) no other
cell can be closer; else the centroids within ``best + R`` (counted by a ball query) are all the
cells that can be, and they are taken next.  Cells are grouped
by ``r`` (factors of 2 above twice the median) so a few long cells do not loosen ``R`` for all.
The result is exact (to rounding).
"""
from __future__ import annotations

from functools import cached_property
from typing import Iterable, Iterator, NamedTuple, Optional, Union

import numpy as np
from scipy.spatial import cKDTree

from .errors import ModalMorphError
from .geometry import query_workers
from .shape import Shape

#: Nearest centroids tried first per query and radius group, and of those evaluated before the
#: others are pruned by their bound.
FIRST_CANDIDATES = 16
SEED = 4
#: Queries per vectorised block (bounds the temporary arrays to tens of megabytes).
BLOCK = 16384
#: Most cells of a shape measured by :func:`small_cell_distances` (bounds on every query-cell
#: pair) instead of a :class:`CellLocator`, the pairs bounded at once, and the pairs evaluated
#: at once.  A morph's frame metrics, in-process, interleaved, least of 9, blocks of 262,144 /
#: 16,384 pairs against 32,768 / 2,048 (whose temporaries stay under glibc's initial 128 KB mmap
#: threshold): CAP endocardium 120 -> 108 19.5 -> 14.1 ms, contour 200 -> 170 19.1 -> 15.4,
#: surface 200 -> 170 35.3 -> 24.5 (the same distances).  glibc raises that threshold once a
#: larger block is freed (a morph's mode matrices are), and fewer blocks are fewer calls.
SMALL_CELLS = 1024
PAIR_BLOCK = 262144
EVAL_BLOCK = 16384
#: Slack of the squared centroid distances of :func:`small_cell_distances`, relative to the
#: largest squared distance of a centroid or query from their common origin (the matrix product's
#: rounding is a few 1e-16 of it), and of its plane bound, relative to that distance.
PAIR_MARGIN = 1e-12
PLANE_SLACK = 1e-9


class Closest(NamedTuple):
    """Closest points of query points on a shape's cells.

    Attributes
    ----------
    points : (p, dim) float array
        The closest point on the shape of every query point, in the shape's length unit.
    cell : (p,) int array
        Row of :attr:`CellLocator.cells` holding it (a vertex index when the shape has no cells).
    distance : (p,) float array
        Distance from the query point to it, in the shape's length unit.
    """

    points: np.ndarray
    cell: np.ndarray
    distance: np.ndarray


class CellLocator:
    """Closest-point queries on one shape's cells (built once, queried many times).

    Parameters
    ----------
    shape : Shape or (n, dim) array
        The shape; an array (or a Shape without cells) is measured on its vertices.

    Attributes
    ----------
    kind : str
        ``"segments"``, ``"triangles"`` or ``"vertices"``.
    cells : (c, 2|3|1) int array
        Vertex indices of every cell (segments, triangles, or one vertex per row).
    points : (n, dim) float array
        The shape's vertices.
    """

    def __init__(self, shape: Union[Shape, np.ndarray]) -> None:
        if not isinstance(shape, Shape):
            shape = Shape(np.asarray(shape, dtype=np.float64))
        self._build(shape.points, *cells_of(shape))

    @classmethod
    def on_cells(cls, points: np.ndarray, cells: np.ndarray, kind: str) -> "CellLocator":
        """A locator of given cells (as :func:`cells_of` returns them) on ``points`` (n, dim),
        any dim: the cells of many shapes of one topology are built without a Shape each."""
        locator = cls.__new__(cls)
        locator._build(points, np.asarray(cells, dtype=np.int64), kind)
        return locator

    def _build(self, points: np.ndarray, cells: np.ndarray, kind: str) -> None:
        self.points = np.asarray(points, dtype=np.float64)
        if self.points.ndim != 2 or self.points.shape[0] == 0:
            raise ModalMorphError("closest points need a shape with at least one point")
        self.cells, self.kind = cells, kind
        if self.kind == "vertices":
            self._tree = cKDTree(self.points)
            return
        corners = self.points[self.cells]                              # (c, k, dim)
        centroids = corners.mean(axis=1)
        radius = np.sqrt(np.max(np.sum((corners - centroids[:, None]) ** 2, axis=2), axis=1))
        # Radius groups: the cells up to twice the median radius, then factors of 2 above it,
        # largest group first (a query skips a group whose nearest centroid is too far to beat
        # its best).
        limit = 2.0 * float(np.median(radius))
        group = np.zeros(len(radius), dtype=np.int64)
        big = radius > limit
        group[big] = 1 + np.floor(np.log2(radius[big] / limit)).astype(np.int64)
        groups = [np.flatnonzero(group == g) for g in np.unique(group)]
        groups.sort(key=len, reverse=True)
        self._groups = [(m, cKDTree(centroids[m]), float(radius[m].max())) for m in groups]
        self._radius = radius
        self._sides = _cell_sides(list(np.transpose(corners, (1, 2, 0))), self.kind)
        self._a, self._ab, self._ac, self._gram = self._sides

    @cached_property
    def pairs(self) -> "PairCells":
        """Its cells (segments or triangles) as :func:`small_cell_distances` measures them, built
        on first use and kept (a morph's target is measured by every frame of every re-solve)."""
        return PairCells(self.points[None], self.cells, self.kind)

    def query(self, query: np.ndarray) -> Closest:
        """Closest points on the cells of every query point.

        Parameters
        ----------
        query : (p, dim) float array
            Query points, in the shape's length unit and dimension.

        Returns
        -------
        Closest
        """
        q = np.asarray(query, dtype=np.float64)
        if q.ndim != 2 or q.shape[1] != self.points.shape[1]:
            raise ModalMorphError(f"query points must be a (p, {self.points.shape[1]}) array, got "
                                  f"shape {q.shape}")
        if self.kind == "vertices":
            dist, idx = self._tree.query(q)
            return Closest(self.points[idx].copy(), idx.astype(np.int64), dist)
        out_p = np.empty_like(q)
        out_c = np.empty(len(q), dtype=np.int64)
        out_d = np.empty(len(q))
        for start in range(0, len(q), BLOCK):
            block = slice(start, start + BLOCK)
            out_p[block], out_c[block], out_d[block] = self._query_block(q[block])
        return Closest(out_p, out_c, out_d)

    def _query_block(self, q: np.ndarray) -> tuple:
        p = len(q)
        best_d = np.full(p, np.inf)
        best_c = np.zeros(p, dtype=np.int64)
        for g, (members, tree, r) in enumerate(self._groups):
            todo = np.arange(p)
            if g > 0:
                todo = todo[tree.query(q, workers=query_workers(p))[0] - r < best_d]
            if not todo.size:
                continue
            k = min(FIRST_CANDIDATES, len(members))
            dk = self._candidates(q, todo, members, tree, k, best_d, best_c, seed=True)
            # Queries whose k-th centroid is near enough for a farther cell to beat the best: the
            # centroids within best + r are every cell that can; count them, then take exactly
            # those (in buckets of similar counts, so each k-d tree query asks for few extra).
            todo = todo[dk[:, -1] - r < best_d[todo]]
            if not todo.size:
                continue
            need = tree.query_ball_point(q[todo], best_d[todo] + r, return_length=True)
            need = np.minimum(np.asarray(need, dtype=np.int64), len(members))
            bucket = np.ceil(np.log2(np.maximum(need, 1))).astype(np.int64)
            for b in np.unique(bucket):
                sel = todo[bucket == b]
                kb = min(int(need[bucket == b].max()), len(members))
                if kb > k:
                    self._candidates(q, sel, members, tree, kb, best_d, best_c, seed=False, skip=k)
        return self._closest(q, best_c), best_c, best_d

    def _candidates(self, q, todo, members, tree, k, best_d, best_c, seed, skip=0) -> np.ndarray:
        """Evaluate the k nearest centroids of the queries ``todo`` of one radius group, update
        their best distance and cell in place; returns the centroid distances (t, k).

        ``seed``: evaluate the nearest few unconditionally first (the best is still unknown);
        ``skip``: the nearest ``skip`` were evaluated before.  The other cells are evaluated only
        when their own bound (centroid distance - radius) can beat the best.
        """
        dk, ik = tree.query(q[todo], k=k, workers=query_workers(len(todo)))
        dk, ik = dk.reshape(len(todo), k), ik.reshape(len(todo), k)
        cand = members[ik]                                             # (t, k) cell indices
        dist = np.full((len(todo), k), np.inf)
        bound = best_d[todo]
        if seed:
            skip = min(SEED, k)
            dist[:, :skip] = self._distance(np.repeat(q[todo], skip, axis=0),
                                            cand[:, :skip].ravel()).reshape(-1, skip)
            bound = np.minimum(bound, dist[:, :skip].min(axis=1))
        fresh = dk - self._radius[cand] < bound[:, None]
        fresh[:, :skip] = False
        row, col = np.nonzero(fresh)
        dist[row, col] = self._distance(q[todo[row]], cand[row, col])
        j = np.argmin(dist, axis=1)
        d = dist[np.arange(len(todo)), j]
        better = d < best_d[todo]
        best_d[todo[better]] = d[better]
        best_c[todo[better]] = cand[better, j[better]]
        return dk

    def _closest(self, q: np.ndarray, cell: np.ndarray) -> np.ndarray:
        """Closest points (m, dim) of q (m, dim) on the cells ``cell`` (m,)."""
        return _cell_closest(q, self._sides, cell)

    def _distance(self, q: np.ndarray, cell: np.ndarray) -> np.ndarray:
        """Distances (m,) of q (m, dim) to the cells ``cell`` (m,)."""
        return _gap_length(self._closest(q, cell) - q)

    def weights(self, points: np.ndarray, cell: np.ndarray) -> np.ndarray:
        """Barycentric weights (p, 2|3) of points lying on the given cells (rows of :attr:`cells`).

        A point on a segment a-b is ``w0 a + w1 b``; on a triangle ``w0 a + w1 b + w2 c``; the
        weights are non-negative and sum to 1 (for vertices: one weight, 1).
        """
        points = np.asarray(points, dtype=np.float64)
        if self.kind == "vertices":
            return np.ones((len(points), 1))
        cell = np.asarray(cell, dtype=np.int64)
        a, ab = self._a[:, cell], self._ab[:, cell]
        if self.kind == "segments":
            t = _segment_parameter(points.T - a, ab, self._gram[0][cell])
            return np.column_stack([1.0 - t, t])
        v, w = _triangle_parameters(points.T - a, ab, self._ac[:, cell], *(g[cell] for g in self._gram))
        return np.column_stack([1.0 - v - w, v, w])


def _cell_sides(corners: list, kind: str) -> tuple:
    """Per cell, coordinates first, from its corners (2 or 3 arrays (dim, c), the cells' first,
    second, third vertices): its first vertex a (dim, c), its sides ab and ac from a (ac None for
    segments) and their Gram entries, (ab.ab,) or (ab.ab, ab.ac, ac.ac), as :func:`_closest_on`
    takes them."""
    a = np.ascontiguousarray(corners[0])
    ab = np.ascontiguousarray(corners[1] - corners[0])
    if kind == "segments":
        return a, ab, None, (_dot(ab, ab),)
    ac = np.ascontiguousarray(corners[2] - corners[0])
    return a, ab, ac, (_dot(ab, ab), _dot(ab, ac), _dot(ac, ac))


def _cell_closest(q: np.ndarray, sides: tuple, cell: np.ndarray) -> np.ndarray:
    """Closest points (m, dim) of q (m, dim) on the cells ``cell`` (m,) of ``sides``
    (:func:`_cell_sides`)."""
    a, ab, ac, gram = sides
    # np.take: a gather along the last axis several times faster than fancy indexing.
    return _closest_on(q, np.take(a, cell, axis=1), np.take(ab, cell, axis=1),
                       None if ac is None else np.take(ac, cell, axis=1),
                       tuple(g.take(cell) for g in gram))


def _closest_on(q: np.ndarray, a: np.ndarray, ab: np.ndarray, ac: Optional[np.ndarray],
                gram: tuple) -> np.ndarray:
    """Closest points (m, dim) of q (m, dim) on m segments (``ac`` None; ``gram`` (ab.ab,)) or
    triangles (``gram`` (ab.ab, ab.ac, ac.ac)); ``a``, ``ab``, ``ac`` coordinates first, (dim, m)."""
    if ac is None:
        t = _segment_parameter(q.T - a, ab, gram[0])
        return (a + t * ab).T
    v, w = _triangle_parameters(q.T - a, ab, ac, *gram)
    return (a + v * ab + w * ac).T


def _gap_length(gap: np.ndarray) -> np.ndarray:
    """Row lengths (m,) of an (m, dim) array."""
    return np.sqrt(np.einsum("ij,ij->i", gap, gap))


def small_cell_distances(points: np.ndarray, cells: np.ndarray, kind: str,
                         query: np.ndarray) -> np.ndarray:
    """Distance of every query point to the nearest cell of each of F shapes, exact, for shapes of
    few cells (up to :data:`SMALL_CELLS`), where bounding every (query, cell) pair is cheaper than
    a locator's k-d tree searches.

    Parameters
    ----------
    points : (F, n, dim) float array
        Vertices of F shapes of one topology.
    cells : (c, 2|3) int array
        Their segments or triangles (``kind``, see :func:`cells_of`).
    query : (p, dim) float array
        Query points, same unit, measured against every shape.

    Returns
    -------
    (F, p) float array
        Distances, same unit: those :meth:`CellLocator.query` returns (the same arithmetic on the
        same nearest cell).  See :class:`PairCells`, which this builds and queries (a locator keeps
        one of its own cells, :attr:`CellLocator.pairs`).
    """
    return PairCells(points, cells, kind).distances(query)


class PairCells:
    """The cells of F shapes of one topology, measured by bounds on every (query, cell) pair
    (:func:`small_cell_distances`); built once, queried many times.

    Every point of a cell is within r of its centroid m (r its largest vertex distance from m),
    and within w of the plane (2D: the line) through m normal to the cell's unit normal n (w its
    largest vertex distance from that plane, rounding's share on a flat cell).  So a query q is
    at least d - r from the cell (d = |q - m|), and at least
    sqrt(max(h - w, 0)^2 + max(rho - r, 0)^2), h and rho the parts of q - m along n and across
    it.  The cell of the nearest centroid is evaluated first; its distance u bounds the nearest
    cell's, so only the cells whose bounds are at most u can be nearer, and only those are
    evaluated exactly.  The squared centroid distances of every pair come from one matrix product
    (|q|^2 + |m|^2 - 2 q.m about a common origin); the first bound's test allows for their
    rounding (:data:`PAIR_MARGIN`), the second is taken on the exact differences, so the tests
    can only let a few more pairs through.

    ``points``, ``cells`` and ``kind`` are those of :func:`small_cell_distances`.
    """

    def __init__(self, points: np.ndarray, cells: np.ndarray, kind: str) -> None:
        points = np.asarray(points, dtype=np.float64)
        self.count, dim = points.shape[0], points.shape[2]
        self.cell_count = len(cells)
        # Every cell of every shape (F c of them, shape-major), coordinates first (each array
        # (dim, F c): gathers and products of whole rows are several times faster than of
        # short (F c, dim) rows): its corners, its first vertex, its sides and their Gram
        # entries (:func:`_cell_sides`, as the locator's: the distances are the same
        # arithmetic), its centroid, radius, unit normal (0 where it has none) and its
        # vertices' largest distance from its plane.
        # (Few temporaries of that size, for the reason given in :meth:`distances`.)
        by_axis = np.transpose(points, (2, 0, 1))                     # (dim, F, n)
        corners = [np.take(by_axis, cells[:, j], axis=2).reshape(dim, -1) for j in range(cells.shape[1])]
        self.sides = _cell_sides(corners, kind)
        _, ab, ac, _ = self.sides
        self.centroids = corners[0] + corners[1]                       # (dim, F c)
        for x in corners[2:]:
            self.centroids += x
        self.centroids /= len(corners)
        self.normal = _unit_normals(ab, ac)                            # (dim, F c)
        spoke = np.empty_like(self.centroids)
        radius2, self.slab = np.zeros(self.centroids.shape[1]), np.zeros(self.centroids.shape[1])
        for x in corners:
            np.subtract(x, self.centroids, out=spoke)
            np.maximum(radius2, _dot(spoke, spoke), out=radius2)
            np.maximum(self.slab, np.abs(_dot(spoke, self.normal)), out=self.slab)
        self.radius = np.sqrt(radius2)
        self.origin = self.centroids.mean(axis=1)
        # The product's columns: -2 m, |m|^2 and 1 for every centroid m about the origin.
        self.columns = np.empty((dim + 2, self.centroids.shape[1]))
        m = np.subtract(self.centroids, self.origin[:, None], out=self.columns[:dim])
        self.m2 = _dot(m, m)
        m *= -2.0
        self.columns[dim], self.columns[dim + 1] = self.m2, 1.0

    def distances(self, query: np.ndarray) -> np.ndarray:
        """Distances (F, p) of query points (p, dim) to the nearest cell of every shape, exact (as
        :func:`small_cell_distances`)."""
        query = np.asarray(query, dtype=np.float64)
        qc = query - self.origin
        q2 = np.sum(qc * qc, axis=1)
        lifted = np.column_stack([qc, np.ones(len(qc)), q2])           # (p, dim + 2)
        extent2 = float(self.m2.max()) + float(q2.max())
        # (r + s)^2 >= r^2 + PAIR_MARGIN extent^2: the first test's allowance for the product's
        # rounding.
        reach = (self.radius + np.sqrt(PAIR_MARGIN * extent2)).reshape(self.count, -1)
        slack = PLANE_SLACK * np.sqrt(extent2)
        c, flat = self.cell_count, self.count * self.cell_count
        # The blocks' arrays are reused: numpy allocates every temporary afresh, and one of more
        # than glibc's mmap threshold (128 KB at first) can get fresh pages whose first touch costs
        # several times the arithmetic on them.
        step = max(1, PAIR_BLOCK // flat)                              # queries, first pass
        rows = max(1, min(len(query), PAIR_BLOCK // c))                # queries, second pass
        group = max(1, PAIR_BLOCK // (rows * c))                       # shapes, second pass
        squared = np.empty(max(group * rows * c, step * flat))
        inside = np.empty(group * rows * c, dtype=bool)
        # Two passes (the product is cheaper than keeping it): the nearest centroids of blocks of
        # queries, every shape's cells at once, whose cells are then evaluated at once; the pairs
        # the centroid bound leaves open, by blocks of a few shapes' cells, put to the plane bound
        # and those it leaves open evaluated, EVAL_BLOCK at a time (a bound taken with a best
        # not yet lowered by pairs still waiting only lets more pass).
        nearest = np.empty((len(query), self.count), dtype=np.int64)
        for start in range(0, len(query), step):
            b = slice(start, start + step)
            size = len(lifted[b])
            sq = np.matmul(lifted[b], self.columns, out=squared[:size * flat].reshape(size, flat))
            nearest[b] = np.argmin(sq.reshape(size, self.count, c), axis=2)
        nearest += np.arange(self.count) * c                           # (p, F) flat cells
        best = self._distance(np.repeat(query, self.count, axis=0),
                              nearest.ravel()).reshape(len(query), self.count)
        # The second pass's columns, shape by shape: |m|^2 - reach^2 for |m|^2, and one more row,
        # 2 reach; with a query's lifted row and -u (u its best) they give |q - m|^2 - reach^2 -
        # 2 u reach, at most u^2 where |q - m| <= u + reach (the centroid bound without a bound
        # array per pair; its terms are of the size of the plain product's, so is its rounding,
        # within the allowance).
        bounded = np.concatenate([self.columns.reshape(-1, self.count, c).transpose(1, 0, 2),
                                  2.0 * reach[:, None]], axis=1)       # (F, dim + 3, c)
        bounded[:, -3] -= reach * reach
        with_best = np.empty((group, rows, lifted.shape[1] + 1))
        blocks = [(slice(f, f + group), slice(start, start + rows)) for f in range(0, self.count, group)
                  for start in range(0, len(query), rows)]

        def centroid_open(block: tuple) -> tuple:
            """(query, flat cell) pairs of one block (shapes, queries) within the centroid bound,
            shape-major, then query-major."""
            fs, b = block
            u = best[b, fs].T                                          # (g, s)
            g, size = u.shape
            with_best[:g, :size, :-1], with_best[:g, :size, -1] = lifted[b], -u
            sq = np.matmul(with_best[:g, :size], bounded[fs],
                           out=squared[:g * size * c].reshape(g, size, c))
            open_ = np.less_equal(sq, (u * u)[:, :, None], out=inside[:g * size * c].reshape(g, size, c))
            f, rest = np.divmod(np.flatnonzero(open_), size * c)
            qi, cell = np.divmod(rest, c)
            return qi + b.start, cell + (f + fs.start) * c

        by_axis = np.ascontiguousarray(query.T)
        plane_open = (self._plane_open(by_axis, qi, cell, best, nearest, slack)
                      for qi, cell in _batches(map(centroid_open, blocks), EVAL_BLOCK))
        flat_best = best.reshape(-1)
        for qi, key, cell in _batches(plane_open, EVAL_BLOCK):
            # Each (query, shape)'s pairs come in one run (shape-major, then query-major), reduced
            # to its minimum.
            q = np.take(query, qi, axis=0)
            dist = _gap_length(_cell_closest(q, self.sides, cell) - q)
            runs = np.flatnonzero(np.concatenate([[True], key[1:] != key[:-1]]))
            at = key[runs]
            flat_best[at] = np.minimum(flat_best[at], np.minimum.reduceat(dist, runs))
        return best.T

    def _plane_open(self, by_axis: np.ndarray, qi: np.ndarray, cell: np.ndarray, best: np.ndarray,
                    nearest: np.ndarray, slack: float) -> tuple:
        """The pairs (query ``qi``, flat cell) the plane bound leaves open, as (query, query-shape
        key ``query F + shape``, flat cell); ``best`` (p, F) the distances found so far,
        ``nearest`` (p, F) the cells evaluated already, ``by_axis`` the queries coordinates first
        (dim, p)."""
        key = qi * self.count + cell // self.cell_count
        gap = np.take(by_axis, qi, axis=1) - np.take(self.centroids, cell, axis=1)   # (dim, m)
        normal = np.take(self.normal, cell, axis=1)
        h = _dot(gap, normal)
        lower = np.maximum(np.abs(h) - self.slab[cell], 0.0) ** 2
        gap -= h * normal
        lower += np.maximum(np.sqrt(_dot(gap, gap)) - self.radius[cell], 0.0) ** 2
        limit = best.reshape(-1)[key] + slack
        keep = (lower <= limit * limit) & (cell != nearest.reshape(-1)[key])
        return qi[keep], key[keep], cell[keep]

    def _distance(self, q: np.ndarray, cell: np.ndarray) -> np.ndarray:
        """Distances (m,) of q (m, dim) to the flat cells ``cell`` (m,): the locator's arithmetic,
        :data:`EVAL_BLOCK` pairs at a time."""
        out = np.empty(len(q))
        for at in range(0, len(q), EVAL_BLOCK):
            pick = slice(at, at + EVAL_BLOCK)
            out[pick] = _gap_length(_cell_closest(q[pick], self.sides, cell[pick]) - q[pick])
        return out


def _batches(parts: Iterable[tuple], size: int) -> Iterator[tuple]:
    """Tuples of equally long arrays from ``parts`` (such tuples), joined end to end and cut into
    runs of ``size`` (the last one shorter)."""
    held: Optional[tuple] = None
    for part in parts:
        held = part if held is None else tuple(np.concatenate(pair) for pair in zip(held, part))
        while len(held[0]) >= size:
            yield tuple(a[:size] for a in held)
            held = tuple(a[size:] for a in held)
    if held is not None and len(held[0]):
        yield held


def _unit_normals(ab: np.ndarray, ac: Optional[np.ndarray]) -> np.ndarray:
    """Unit normals (dim, m) of m cells from their sides (all coordinates first, (dim, m)): of a
    triangle's plane (``ac`` given), of a 2D segment's line; 0 for a 3D segment and for a cell
    without area or length (any unit vector serves: the bound it enters holds for every one)."""
    if ac is not None:
        n = np.stack([ab[1] * ac[2] - ab[2] * ac[1], ab[2] * ac[0] - ab[0] * ac[2],
                      ab[0] * ac[1] - ab[1] * ac[0]])
    elif len(ab) == 2:
        n = np.stack([-ab[1], ab[0]])
    else:
        return np.zeros(ab.shape)
    size = np.sqrt(_dot(n, n))
    return np.divide(n, size, out=np.zeros_like(n), where=size > 0)


def cells_of(shape: Shape) -> tuple[np.ndarray, str]:
    """The cells a shape's distances are measured on, and their kind (see the module's text)."""
    if shape.dim == 3:
        tris = shape.triangles()
        if len(tris):
            return tris, "triangles"
    edges = shape.edges()
    if len(edges):
        return edges, "segments"
    return np.arange(shape.n, dtype=np.int64)[:, None], "vertices"


def closest_points(shape: Union[Shape, np.ndarray], query: np.ndarray) -> Closest:
    """Closest points of ``query`` (p, dim) on ``shape``'s cells: see :class:`CellLocator`."""
    return CellLocator(shape).query(query)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot products along the FIRST axis (coordinates first: each a contiguous block)."""
    out = a[0] * b[0]
    for i in range(1, len(a)):
        out += a[i] * b[i]
    return out


def _segment_parameter(aq: np.ndarray, ab: np.ndarray, d00: np.ndarray) -> np.ndarray:
    """Parameter t in [0, 1] of the point a + t (b - a) of a segment closest to q.

    Coordinates first: ``aq = q - a`` and ``ab = b - a`` are (dim, ...) arrays, ``d00 = ab . ab``;
    t = 0 on a zero-length segment.
    """
    num = _dot(aq, ab)
    t = np.divide(num, d00, out=np.zeros_like(num), where=d00 > 0)
    return np.clip(t, 0.0, 1.0, out=t)


def closest_on_segments(q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Closest points (dim, ...) on segments a-b of points q (coordinates first: (dim, ...))."""
    ab = b - a
    return a + _segment_parameter(q - a, ab, _dot(ab, ab)) * ab


def _triangle_parameters(aq, ab, ac, d00, d01, d11) -> tuple[np.ndarray, np.ndarray]:
    """Parameters (v, w) of the point a + v ab + w ac of a triangle closest to q.

    Coordinates first: ``aq = q - a``, ``ab = b - a``, ``ac = c - a`` are (3, ...) arrays, ``d00,
    d01, d11`` the Gram entries ab.ab, ab.ac, ac.ac.  The closest point is in one of 7 regions
    (a vertex, a side, the interior), told apart by the signs of the dot products of q - a, q - b,
    q - c with the sides and of the sub-areas opposite each vertex (Voronoi regions of the
    triangle's features).  Degenerate triangles (area below 1e-6 of the sides' product) take
    the closest of their sides.
    """
    d1, d2 = _dot(aq, ab), _dot(aq, ac)                   # (q - a) . ab, (q - a) . ac
    d3, d4 = d1 - d00, d2 - d01                            # (q - b) . ab, (q - b) . ac
    d5, d6 = d1 - d01, d2 - d11                            # (q - c) . ab, (q - c) . ac
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ab, t_ac = d1 / (d1 - d3), d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        area = va + vb + vc
        vi, wi = vb / area, vc / area
    # Each region's (v, w) written over the interior's, the last region first, so where regions
    # overlap the first one holds (np.select's rule, without its copies of every choice).
    v, w = vi, wi
    for region, rv, rw in ((((va <= 0) & (d4 >= d3) & (d5 >= d6)), 1.0 - t_bc, t_bc),   # side bc
                           (((vb <= 0) & (d2 >= 0) & (d6 <= 0)), 0.0, t_ac),            # side ac
                           (((d6 >= 0) & (d5 <= d6)), 0.0, 1.0),                        # vertex c
                           (((vc <= 0) & (d1 >= 0) & (d3 <= 0)), t_ab, 0.0),            # side ab
                           (((d3 >= 0) & (d4 <= d3)), 1.0, 0.0),                        # vertex b
                           (((d1 <= 0) & (d2 <= 0)), 0.0, 0.0)):                        # vertex a
        np.copyto(v, rv, where=region)
        np.copyto(w, rw, where=region)
    # Near zero area the sub-area signs are rounding noise: take the sides' closest point.
    bad = ~(area > 1e-12 * d00 * d11) | ~(np.isfinite(v) & np.isfinite(w))
    if bad.any():
        v[bad], w[bad] = _degenerate_parameters(aq[:, bad], ab[:, bad], ac[:, bad])
    return v, w


def _degenerate_parameters(aq, ab, ac) -> tuple[np.ndarray, np.ndarray]:
    """(v, w) of the closest point on the sides of (near) zero-area triangles."""
    bc = ac - ab
    t = [_segment_parameter(aq, ab, _dot(ab, ab)), _segment_parameter(aq, ac, _dot(ac, ac)),
         _segment_parameter(aq - ab, bc, _dot(bc, bc))]
    vs = [t[0], np.zeros_like(t[1]), 1.0 - t[2]]
    ws = [np.zeros_like(t[0]), t[1], t[2]]
    gaps = [_dot(g, g) for g in (v * ab + w * ac - aq for v, w in zip(vs, ws))]
    k = np.argmin(np.stack(gaps), axis=0)
    return np.choose(k, vs), np.choose(k, ws)


def closest_on_triangles(q: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Closest points (3, ...) on triangles a, b, c of points q (coordinates first: (3, ...))."""
    ab, ac = b - a, c - a
    v, w = _triangle_parameters(q - a, ab, ac, _dot(ab, ab), _dot(ab, ac), _dot(ac, ac))
    return a + v * ab + w * ac
