"""Grouped linear axial (bar) elements: a truss along mesh or Delaunay edges, sparse matrices."""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix, diags
from scipy.sparse.csgraph import connected_components
from scipy.spatial import Delaunay

from ..errors import ModalMorphError
from ..materials import Material
from ..shape import Shape, unique_edges

#: Bar cross-section area in normalised units. It scales K and M alike, so it cancels from the
#: modes and the (time-normalised) dynamics; it is fixed rather than exposed.
BAR_AREA = 1.0


#: Relative tolerance below which a Delaunay triangle counts as flat (its doubled area over its
#: longest edge squared) and a neighbour's far vertex as on its circumcircle (the distance from the
#: circle over the radius).  Ties of rounding size: a contour traced on a pixel grid has exactly
#: collinear and cocircular points, and once it is turned or scaled qhull breaks those ties by the
#: rounding of the coordinates (an embedded Sunnybrook slice turned 40 degrees: 12 of 146 edges
#: differ, 28 of 389 on another); 1e-9 is far above that rounding and far below any real shape's.
DEGENERATE_RTOL = 1e-9


def delaunay_edges(points: np.ndarray) -> np.ndarray:
    """Unique edges (m, 2) of the Delaunay graph (2D) or of the Delaunay tetrahedralisation (3D).

    In 2D the graph does not depend on how degenerate points are tied (:func:`_tie_free_edges`),
    so a contour's truss is the same however the contour is turned, moved or scaled.
    """
    try:
        tri = Delaunay(points)
    except Exception as exc:  # scipy raises QhullError, whose import path changed across versions
        raise ModalMorphError(f"Delaunay triangulation failed on these points ({exc}); "
                              "check for duplicate or degenerate points") from None
    if points.shape[1] == 2:
        return _tie_free_edges(np.asarray(points, dtype=np.float64), tri.simplices, tri.neighbors)
    return _simplex_edges(tri.simplices)


def _simplex_edges(simplices: np.ndarray) -> np.ndarray:
    """Unique edges (m, 2) of simplices (s, k): every pair of each simplex's corners."""
    k = simplices.shape[1]
    return unique_edges(np.concatenate([simplices[:, [a, b]] for a in range(k) for b in range(a + 1, k)]))


def _tie_free_edges(points: np.ndarray, triangles: np.ndarray, neighbours: np.ndarray) -> np.ndarray:
    """The 2D Delaunay graph from one Delaunay triangulation (qhull's ``simplices`` and
    ``neighbors``): the pairs of points that some circle through both has no point inside.

    Where points are in general position that is the triangulation's edges.  Its ties are made
    explicit (within :data:`DEGENERATE_RTOL`): a flat triangle, three collinear points on the hull,
    adds nothing (its long edge has the middle point on it), and triangles whose neighbour's far
    vertex lies on their circumcircle are merged into one cyclic polygon, all of whose diagonals
    are Delaunay edges (qhull keeps one of them).  Should every triangle at some point be flat, the
    triangulation's own edges are returned.
    """
    corners = points[triangles]                                      # (t, 3, 2)
    b, c = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
    cross = b[:, 0] * c[:, 1] - b[:, 1] * c[:, 0]
    sides = np.stack([b, c, corners[:, 2] - corners[:, 1]], axis=1)
    longest = np.max(np.sum(sides * sides, axis=2), axis=1)
    flat = np.abs(cross) <= DEGENERATE_RTOL * longest
    # Circumcentres from the first corner, u = (|b|^2 c_perp - |c|^2 b_perp) / (2 b x c).
    with np.errstate(divide="ignore", invalid="ignore"):
        bb, cc = np.sum(b * b, axis=1), np.sum(c * c, axis=1)
        u = (np.stack([c[:, 1] * bb - b[:, 1] * cc, b[:, 0] * cc - c[:, 0] * bb], axis=1)
             / (2.0 * cross[:, None]))
    radius = np.sqrt(np.sum(u * u, axis=1))
    centre = corners[:, 0] + u
    t, k = np.nonzero(neighbours >= 0)
    other = neighbours[t, k]
    keep = (t < other) & ~flat[t] & ~flat[other]
    t, other = t[keep], other[keep]
    far = _far_vertices(triangles[other], triangles[t])
    gap = np.abs(np.sqrt(np.sum((points[far] - centre[t]) ** 2, axis=1)) - radius[t])
    tied = gap <= DEGENERATE_RTOL * radius[t]
    live = np.flatnonzero(~flat)
    if not live.size:
        return _simplex_edges(triangles)
    graph = coo_matrix((np.ones(np.count_nonzero(tied)), (t[tied], other[tied])),
                       shape=(len(triangles), len(triangles)))
    _, cell = connected_components(graph, directed=False)
    alone = np.bincount(cell[live], minlength=len(triangles))[cell[live]] == 1
    pairs = [_simplex_edges(triangles[live[alone]])]
    # A cell of several triangles: every pair of its corners.
    merged = np.unique(np.column_stack([cell[live[~alone]].repeat(3), triangles[live[~alone]].ravel()]),
                       axis=0)
    if len(merged):
        for group in np.split(merged[:, 1], np.flatnonzero(np.diff(merged[:, 0])) + 1):
            i, j = np.triu_indices(len(group), 1)
            pairs.append(np.column_stack([group[i], group[j]]))
    edges = unique_edges(np.concatenate(pairs))
    if np.unique(edges).size < np.unique(triangles).size:       # a point left only on flat ones
        return _simplex_edges(triangles)
    return edges


def _far_vertices(theirs: np.ndarray, mine: np.ndarray) -> np.ndarray:
    """For each row, the corner of ``theirs`` (p, 3) that is not among the corners of ``mine``
    (p, 3): the vertex of a neighbouring triangle opposite the edge the two share."""
    shared = (theirs[:, :, None] == mine[:, None, :]).any(axis=2)
    return theirs[np.arange(len(theirs)), np.argmin(shared, axis=1)]


def hinge_edges(triangles: np.ndarray) -> np.ndarray:
    """Bars between the two far vertices of every pair of triangles sharing an edge.

    On an open surface the mesh edges alone leave mechanisms (a triangulated disc has fewer than
    3n - 6 edges); these bars give the truss bending stiffness, as in cloth models.
    """
    if len(triangles) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    t = np.asarray(triangles, dtype=np.int64)
    a = np.concatenate([t[:, 0], t[:, 1], t[:, 2]])
    b = np.concatenate([t[:, 1], t[:, 2], t[:, 0]])
    apex = np.concatenate([t[:, 2], t[:, 0], t[:, 1]])
    # One int64 key per undirected edge, sorted stably: the order of a lexsort of sorted rows,
    # several times faster.
    lo, span = int(t.min()), int(t.max()) - int(t.min()) + 1
    key = (np.minimum(a, b) - lo) * span + (np.maximum(a, b) - lo)
    order = np.argsort(key, kind="stable")
    key, apex = key[order], apex[order]
    same = key[1:] == key[:-1]
    pairs = np.column_stack([apex[:-1][same], apex[1:][same]])
    return unique_edges(pairs[pairs[:, 0] != pairs[:, 1]])


def bar_edges(shape: Shape) -> np.ndarray:
    """The bars of a shape's truss.

    A 2D contour uses the edges of the Delaunay triangulation of its points (a ring of bars alone
    is a mechanism).  A 3D surface uses its mesh edges plus hinge bars; a 3D point set without
    polygons uses its Delaunay tetrahedralisation.
    """
    if shape.dim == 2 or not shape.polys:
        return delaunay_edges(shape.points)
    return unique_edges(np.concatenate([shape.edges(), hinge_edges(shape.triangles())]))


def bar_parts(n: int, edges: np.ndarray) -> int:
    """Connected parts of the truss of n nodes joined by ``edges`` (m, 2): more than one is a
    mechanism, the parts moving rigidly against each other at no strain energy."""
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    return int(connected_components(graph, directed=False)[0])


def bar_matrices(points: np.ndarray, edges: np.ndarray, material: Material,
                 mass: str = "consistent") -> tuple[csr_matrix, csr_matrix]:
    """Sparse stiffness and mass of a truss, node-major dof (x0, y0, [z0,] x1, ...).

    Each bar (i, j) of length L and direction e adds (E A / L) [[e e^T, -e e^T], [-e e^T, e e^T]]
    to K.  Lumped mass puts rho A L / 2 on each end; consistent mass is rho A L / 6 [[2, 1], [1, 2]]
    per component.
    """
    n, dim = points.shape
    edges = np.asarray(edges, dtype=np.int64)
    m = edges.shape[0]
    vec = points[edges[:, 1]] - points[edges[:, 0]]
    length = np.linalg.norm(vec, axis=1)
    if np.any(length <= 0):
        raise ModalMorphError("a bar joins two coincident points; merge duplicate points first")
    e = vec / length[:, None]
    ke = (material.E * BAR_AREA / length)[:, None, None] * np.einsum("ma,mb->mab", e, e)
    bar_mass = material.rho * BAR_AREA * length
    # 32-bit entry indices when K's count of entries (the larger) allows: half the memory traffic.
    index = np.int32 if max(4 * m * dim * dim, n * dim) <= np.iinfo(np.int32).max else np.int64
    col, bar, comp, row_len = _row_entries(edges, n, dim, index)
    # K's entries are 1 x dim blocks: row `comp` of the bar's +-ke, over the column node's dofs.
    # (np.take gathers rows about twice as fast as fancy indexing.)
    signed_ke = np.concatenate([ke, -ke]).reshape(2 * m * dim, dim)
    K = _summed_csr(np.take(signed_ke, bar * np.intp(dim) + comp, axis=0),
                    col[:, None] + np.arange(dim, dtype=index), row_len * dim, n * dim)
    if mass == "lumped":
        node_mass = np.bincount(edges.ravel(), weights=np.repeat(bar_mass / 2.0, 2), minlength=n)
        M = diags(np.repeat(node_mass, dim)).tocsr()
    else:
        weighted = np.concatenate([2.0 * bar_mass / 6.0, bar_mass / 6.0])
        M = _summed_csr(weighted[bar], col + comp, row_len, n * dim)
    if np.any(M.diagonal() <= 0):
        raise ModalMorphError("a node belongs to no bar; the truss is disconnected")
    return K, M


def _row_entries(edges: np.ndarray, n: int, dim: int,
                 index: type) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The truss matrices' entries row by row, duplicates (the bars meeting at a node) unsummed.

    Row (node i, component a) holds an entry in i's own dofs for each bar at i, then one in the
    other end's dofs for each bar again; bars that start at i come before bars that end there,
    in bar order.  That is the order in which a COO matrix of the bar blocks (i, i), (j, j),
    (i, j), (j, i) holds them after ``tocsr``'s (stable) bucketing by row, and it has to be kept:
    scipy sums duplicates in the order its (unstable) sort of each row leaves them, so it fixes
    the last bits of the sums.  Building the rows directly skips the COO matrix's index arrays
    (two int64 copies of every entry) and their conversion, most of the assembly time.

    Returns
    -------
    col : (s,) int array
        First dof of the entry's column node (node * dim).
    bar : (s,) int array
        The entry's bar, plus m for an entry in the other end's dofs (whose sign flips in K).
    comp : (s,) int array
        The row's component a.
    row_len : (n * dim,) int array
        Entries per row.
    """
    m = edges.shape[0]
    node = edges.T.ravel()                      # half-edge t: bar t % m seen from end t // m
    order = np.argsort(node, kind="stable")     # grouped by node; starts, then ends, bar order
    degree = np.bincount(node, minlength=n)
    first = np.cumsum(degree) - degree
    col_node = np.concatenate([node[order], edges[:, ::-1].T.ravel()[order]]).astype(index)
    bar_of = np.concatenate([order % m, order % m + m]).astype(index)
    # One segment per (node, component, own / other end): the node's half-edges, as positions
    # in col_node and bar_of; the segments' ranges are concatenated in one vectorised pass.
    seg_len = np.repeat(degree, 2 * dim)
    seg_start = np.repeat(first[:, None] + np.array([[0, 2 * m]]), dim, axis=0).ravel()
    seg_end = np.cumsum(seg_len)
    slot = np.arange(seg_end[-1] if n else 0) + np.repeat(seg_start - seg_end + seg_len, seg_len)
    comp = np.repeat(np.tile(np.arange(dim, dtype=index).repeat(2), n), seg_len)
    return np.take(col_node, slot) * index(dim), np.take(bar_of, slot), comp, 2 * degree.repeat(dim)


def _summed_csr(data: np.ndarray, indices: np.ndarray, row_len: np.ndarray,
                size: int) -> csr_matrix:
    """Square CSR matrix of entries listed row by row (``row_len`` per row), duplicates summed.

    Its indices are 32-bit unless the entries or the size need 64, as in scipy's own conversion.
    """
    index = np.int32 if max(data.size, size) <= np.iinfo(np.int32).max else np.int64
    indptr = np.zeros(size + 1, dtype=index)
    np.cumsum(row_len, out=indptr[1:])
    A = csr_matrix((data.ravel(), indices.ravel().astype(index, copy=False), indptr),
                   shape=(size, size))
    A.sum_duplicates()
    return A
