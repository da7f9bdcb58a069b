"""Grouped linear axial (bar) elements: a truss along mesh or Delaunay edges, sparse matrices."""
from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix, diags
from scipy.spatial import Delaunay

from ..errors import ModalMorphError
from ..materials import Material
from ..shape import Shape, unique_edges

#: Bar cross-section area in normalised units. It scales K and M alike, so it cancels from the
#: modes and the (time-normalised) dynamics; it is fixed rather than exposed.
BAR_AREA = 1.0


def delaunay_edges(points: np.ndarray) -> np.ndarray:
    """Unique edges (m, 2) of the Delaunay triangulation (2D) or tetrahedralisation (3D)."""
    try:
        simplices = Delaunay(points).simplices
    except Exception as exc:  # scipy raises QhullError, whose import path changed across versions
        raise ModalMorphError(f"Delaunay triangulation failed on these points ({exc}); "
                              "check for duplicate or degenerate points") from None
    k = simplices.shape[1]
    pairs = np.concatenate([simplices[:, [a, b]] for a in range(k) for b in range(a + 1, k)])
    return unique_edges(pairs)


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
