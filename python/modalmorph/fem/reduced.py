"""The reduced Gaussian path: Sclaroff's element built on m nodes sampled from a large surface, and
every original vertex carried along by the element's own interpolation functions.

The isoparametric Gaussian element interpolates displacement anywhere in space,
u(X) = r(X) + sum_k c_k g_k(X) with g_k(X) = exp(-|X - X_k|^2 / (2 sigma^2)) and r a rigid motion
(see :func:`modalmorph.fem.modes.gaussian_modes`), so once the model's modal coordinates x(t) are
known on the m nodes, the coefficients c(t) = Psi x(t) and a(t) = Psi_r x(t) (the modes' Gaussian
and rigid parts) give the displacement of any vertex X as g(X)^T c(t) + R(X) a(t): no extra
warping model.
"""
from __future__ import annotations

from typing import Optional

import numpy as np
from scipy.spatial.distance import cdist

from .rigid import rigid_basis

#: Rows of the vertex-by-node Gaussian matrix evaluated at once (bounds the scratch memory to
#: about CHUNK_ROWS x m x 8 bytes, 64 MB for m = 1000).
CHUNK_ROWS = 8192


def farthest_point_sample(points: np.ndarray, m: int) -> np.ndarray:
    """Indices (m,) of a farthest-point sample of ``points`` (n, dim), in pick order.

    Starts at the point farthest from the centroid (deterministic) and adds, one at a time, the
    point farthest from those picked; ties (:data:`TIE_RTOL`) go to the lowest index, so the
    sample of a turned, moved or scaled shape is the same.  The sample is nearly uniform in space
    (a Poisson-disk-like set whose spacing is about the largest gap).

    Every pick updates every point's squared distance to the sample, coordinate by coordinate on
    contiguous columns (the sum of the squared differences in coordinate order, as np.sum over a
    row adds them): a few vectorised passes per pick, O(n m) in all.  Updating only the points
    within the largest gap of the pick (found in a k-d tree, O(n log m) updates) gives the same
    picks but costs more per pick in its query than the passes save, at every size measured up to
    100,000 points and 4,000 picks.
    """
    pts = np.asarray(points, dtype=np.float64)
    n = pts.shape[0]
    m = int(min(max(m, 1), n))
    picked = np.empty(m, dtype=np.int64)
    near = np.empty(n, dtype=bool)
    first = _farthest(np.sum((pts - pts.mean(axis=0)) ** 2, axis=1), near)
    picked[0] = first
    d2 = np.sum((pts - pts[first]) ** 2, axis=1)
    columns = np.ascontiguousarray(pts.T)
    new, term = np.empty(n), np.empty(n)
    for i in range(1, m):
        nxt = _farthest(d2, near)
        picked[i] = nxt
        p = pts[nxt]
        np.subtract(columns[0], p[0], out=new)
        np.multiply(new, new, out=new)
        for c in range(1, columns.shape[0]):
            np.subtract(columns[c], p[c], out=term)
            np.multiply(term, term, out=term)
            np.add(new, term, out=new)
        np.minimum(d2, new, out=d2)
    return picked


#: Relative tolerance of a tie between farthest points (:func:`farthest_point_sample`): squared
#: distances within it of the largest count as equal, and the lowest index among them is picked.
#: A shape traced on a pixel grid has exact ties, which the rounding of turned or scaled
#: coordinates would otherwise break one way or the other.
TIE_RTOL = 1e-9


def _farthest(d2: np.ndarray, near: np.ndarray) -> int:
    """Index of the largest of ``d2`` (n,), the lowest among those within :data:`TIE_RTOL` of it
    (``near``: an (n,) bool work array, overwritten)."""
    np.greater_equal(d2, (1.0 - TIE_RTOL) * float(d2.max()), out=near)
    return int(np.argmax(near))


def interpolate(points: np.ndarray, nodes: np.ndarray, sigma: float,
                coefficients: np.ndarray, rigid: Optional[np.ndarray] = None) -> np.ndarray:
    """Displacements u(X) = R(X) a + sum_k c_k g_k(X) at ``points`` for one or more coefficient sets.

    Parameters
    ----------
    points : (n, dim) array
        Where to evaluate, in the model's (normalised) length unit.
    nodes : (m, dim) array
        The element's nodes X_k, same unit.
    sigma : float
        Gaussian width, same unit.
    coefficients : (dim m,) or (dim m, f) array
        Gaussian-basis coefficients, component-major (all x coefficients, then y, [then z]), as in
        :func:`modalmorph.fem.modes.gaussian_modes`.
    rigid : (3 or 6,) or (3 or 6, f) array, optional
        Coefficients a of the rigid part over :func:`modalmorph.fem.rigid.rigid_basis` about the
        nodes' centroid (``Modes.rigid_coefficients`` times the modal coordinates).

    Returns
    -------
    (n, dim) or (n, dim, f) array
        Displacement of every point, same unit.
    """
    m, dim = nodes.shape
    C = np.asarray(coefficients, dtype=np.float64)
    single = C.ndim == 1
    C = C.reshape(dim, m, -1)                                       # (dim, m, f)
    f = C.shape[2]
    C = np.ascontiguousarray(np.transpose(C, (1, 0, 2)).reshape(m, dim * f))
    out = np.empty((points.shape[0], dim * f))
    scale = -1.0 / (2.0 * sigma * sigma)
    for start in range(0, points.shape[0], CHUNK_ROWS):
        block = points[start:start + CHUNK_ROWS]
        g = cdist(block, nodes, "sqeuclidean")
        np.multiply(g, scale, out=g)
        np.exp(g, out=g)
        out[start:start + block.shape[0]] = g @ C
    out = out.reshape(-1, dim, f)
    if rigid is not None:
        a = np.asarray(rigid, dtype=np.float64).reshape(-1, f)
        out += (rigid_basis(points, nodes.mean(axis=0)) @ a).reshape(-1, dim, f)
    return out[:, :, 0] if single else out

