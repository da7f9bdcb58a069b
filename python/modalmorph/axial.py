"""Grouped linear axial (bar) elements: a truss along mesh or Delaunay edges, sparse matrices."""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix, diags
from scipy.spatial import Delaunay

from .errors import ModalMorphError
from .materials import Material
from .shape import Shape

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
    return np.unique(np.sort(pairs, axis=1), axis=0)


def hinge_edges(triangles: np.ndarray) -> np.ndarray:
    """Bars between the two far vertices of every pair of triangles sharing an edge.

    On an open surface the mesh edges alone leave mechanisms (a triangulated disc has fewer than
    3n - 6 edges); these bars give the truss bending stiffness, as in cloth models.
    """
    if len(triangles) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    t = np.asarray(triangles, dtype=np.int64)
    edges = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    apex = np.concatenate([t[:, 2], t[:, 0], t[:, 1]])
    key = np.sort(edges, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    key, apex = key[order], apex[order]
    same = np.all(key[1:] == key[:-1], axis=1)
    pairs = np.column_stack([apex[:-1][same], apex[1:][same]])
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    return np.unique(np.sort(pairs, axis=1), axis=0)


def bar_edges(shape: Shape) -> np.ndarray:
    """The bars of a shape's truss.

    A 2D contour uses the edges of the Delaunay triangulation of its points (a ring of bars alone
    is a mechanism).  A 3D surface uses its mesh edges plus hinge bars; a 3D point set without
    polygons uses its Delaunay tetrahedralisation.
    """
    if shape.dim == 2 or not shape.polys:
        return delaunay_edges(shape.points)
    edges = np.concatenate([shape.edges(), hinge_edges(shape.triangles())])
    return np.unique(np.sort(edges, axis=1), axis=0)


def bar_matrices(points: np.ndarray, edges: np.ndarray, material: Material,
                 mass: str = "consistent") -> tuple[csr_matrix, csr_matrix]:
    """Sparse stiffness and mass of a truss, node-major dof (x0, y0, [z0,] x1, ...).

    Each bar (i, j) of length L and direction e adds (E A / L) [[e e^T, -e e^T], [-e e^T, e e^T]]
    to K.  Lumped mass puts rho A L / 2 on each end; consistent mass is rho A L / 6 [[2, 1], [1, 2]]
    per component.
    """
    n, dim = points.shape
    edges = np.asarray(edges, dtype=np.int64)
    vec = points[edges[:, 1]] - points[edges[:, 0]]
    length = np.linalg.norm(vec, axis=1)
    if np.any(length <= 0):
        raise ModalMorphError("a bar joins two coincident points; merge duplicate points first")
    e = vec / length[:, None]
    ke = (material.E * BAR_AREA / length)[:, None, None] * np.einsum("ma,mb->mab", e, e)
    rows, cols, vals = [], [], []
    for (p, q, sign) in ((0, 0, 1.0), (1, 1, 1.0), (0, 1, -1.0), (1, 0, -1.0)):
        r = edges[:, p][:, None, None] * dim + np.arange(dim)[None, :, None]
        c = edges[:, q][:, None, None] * dim + np.arange(dim)[None, None, :]
        rows.append(np.broadcast_to(r, ke.shape).ravel())
        cols.append(np.broadcast_to(c, ke.shape).ravel())
        vals.append(sign * ke.ravel())
    K = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                   shape=(n * dim, n * dim)).tocsr()
    bar_mass = material.rho * BAR_AREA * length
    if mass == "lumped":
        node_mass = np.bincount(edges.ravel(), weights=np.repeat(bar_mass / 2.0, 2), minlength=n)
        M = diags(np.repeat(node_mass, dim)).tocsr()
    else:
        rows, cols, vals = [], [], []
        for (p, q, w) in ((0, 0, 2.0), (1, 1, 2.0), (0, 1, 1.0), (1, 0, 1.0)):
            for a in range(dim):
                rows.append(edges[:, p] * dim + a)
                cols.append(edges[:, q] * dim + a)
                vals.append(w * bar_mass / 6.0)
        M = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(n * dim, n * dim)).tocsr()
    if np.any(M.diagonal() <= 0):
        raise ModalMorphError("a node belongs to no bar; the truss is disconnected")
    return K, M
