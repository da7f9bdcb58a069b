"""Small geometric helpers: normalisation, spacing, similarity transforms, distances."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dgesdd
from scipy.spatial import cKDTree

from .errors import ModalMorphError


@dataclass(frozen=True)
class Frame:
    """A normalising frame: x_normalised = (x - centre) / scale."""

    centre: np.ndarray
    scale: float

    def apply(self, x: np.ndarray) -> np.ndarray:
        """Coordinates in this frame."""
        return (x - self.centre) / self.scale

    def undo(self, x: np.ndarray) -> np.ndarray:
        """Coordinates back in the input's unit."""
        return x * self.scale + self.centre


def frame_of(points: np.ndarray) -> Frame:
    """Centroid and RMS distance to it: the frame in which a shape has unit size."""
    centre = points.mean(axis=0)
    scale = float(np.sqrt(np.mean(np.sum((points - centre) ** 2, axis=1))))
    return Frame(centre=centre, scale=scale)


def mean_spacing(points: np.ndarray) -> float:
    """Mean distance from each point to its nearest neighbour, in the points' unit."""
    d, _ = cKDTree(points).query(points, k=2)
    return float(np.mean(d[:, 1]))


def bbox_diagonal(points: np.ndarray) -> float:
    """Length of the diagonal of the axis-aligned bounding box (it changes as the shape turns:
    a measure to report against, not to decide with; see :func:`turn_free_diagonal`)."""
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))


def turn_free_diagonal(frame: Frame, dim: int) -> float:
    """2 sqrt(dim) x a shape's RMS distance from its centroid (``frame`` its :func:`frame_of`),
    in its unit: the bounding-box diagonal of a circle (2D) or sphere (3D) of that RMS radius, a
    size that, unlike the box's own diagonal, does not change as the shape turns, so a tolerance
    relative to it stops the same step in any pose."""
    return 2.0 * math.sqrt(dim) * frame.scale


@dataclass(frozen=True)
class Similarity:
    """y = scale * rotation @ x + translation."""

    rotation: np.ndarray
    scale: float
    translation: np.ndarray

    def apply(self, x: np.ndarray) -> np.ndarray:
        """Transform points (m, dim)."""
        return self.scale * x @ self.rotation.T + self.translation


def triangle_normals(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Unnormalised normals (x1 - x0) x (x2 - x0) of triangles (t, 3) over vertices (..., n, 3),
    (..., t, 3): twice each triangle's area, oriented by its vertex order; stacked frames too."""
    a = points[..., triangles[:, 0], :]
    return np.cross(points[..., triangles[:, 1], :] - a, points[..., triangles[:, 2], :] - a)


#: Facing n . n0 of a triangle's normal n against its reference normal n0 (the source triangle's,
#: turned into the triangle's frame), over scale^2 |n0|^2 (the facing an undistorted copy at that
#: scale has), at or below which the triangle counts as turned inside out
#: (:func:`inside_out`): facing away, collapsed, or collapsed to rounding.  A triangle's normal is
#: rounded by about eps |x| / |edge| of its size (|x| its coordinates' magnitude: 2e-14 for a
#: vertex 100 edges from the origin), so a collapsed triangle's rounding stays far below it in any
#: pose; at 0 instead, goals that collapse onto one target point (two source vertices on one
#: lattice vertex of a voxel-face surface) counted as flipped in one pose and not in another.
COLLAPSED_FACING = 1e-9


def inside_out(normals: np.ndarray, reference: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Whether triangles with normals ``normals`` (..., t, 3) (:func:`triangle_normals`) are turned
    inside out against ``reference`` (t, 3) or (..., t, 3), the normals they should have up to
    ``scale`` (their source triangles' turned into their frame; ``scale`` the size ratio, 1 when
    not known): n . n0 <= :data:`COLLAPSED_FACING` scale^2 |n0|^2, (..., t) bool.  A reference
    of zero (a source triangle without area) gives True: callers leave those out."""
    facing = np.sum(normals * reference, axis=-1)
    return facing <= COLLAPSED_FACING * scale * scale * np.sum(reference * reference, axis=-1)


def rotation_of(B: np.ndarray) -> np.ndarray:
    """The proper rotation R maximising tr(R^T B) for a cross-covariance B (dim, dim) =
    sum_k w_k b_k a_k^T, i.e. minimising sum_k w_k |b_k - R a_k|^2: in 2D the turn by
    atan2(B10 - B01, B00 + B11), in 3D U diag(1, 1, det(U V^T)) V^T from the SVD of B (Kabsch).

    What :meth:`scipy.spatial.transform.Rotation.align_vectors` computes (to rounding), written
    out because the EM refinement fits a rotation in every iteration: align_vectors' input
    handling costs 0.2-0.35 ms a call and :func:`proper_rotations` of one matrix (numpy's stacked
    SVD and determinant) 0.035 ms, against 0.007 ms for LAPACK's gesdd called directly (the routine
    numpy's SVD calls; the same U and V^T bit for bit) with the sign of det(U) det(V^T) from the
    entries."""
    if B.shape[0] == 2:
        (b00, b01), (b10, b11) = B.tolist()
        angle = math.atan2(b10 - b01, b00 + b11)
        c, s = math.cos(angle), math.sin(angle)
        return np.array([[c, -s], [s, c]])
    U, _, Vt, info = dgesdd(B)
    if info != 0:
        raise np.linalg.LinAlgError(f"the SVD of the cross-covariance did not converge (gesdd info {info})")
    if _det3(U) * _det3(Vt) < 0:
        U[:, 2] = -U[:, 2]
    return U @ Vt


def _det3(M: np.ndarray) -> float:
    """Determinant of a 3 x 3 matrix by its first row's cofactors (of an orthogonal one: +-1)."""
    (a, b, c), (d, e, f), (g, h, i) = M.tolist()
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)


def proper_rotations(B: np.ndarray) -> np.ndarray:
    """:func:`rotation_of` of a stack of 3D cross-covariances B (F, 3, 3), all at once: each
    U diag(1, 1, det(U V^T)) V^T from its SVD (a singular B's det 0 counts as +1)."""
    U, _, Vt = np.linalg.svd(B)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.ones(B.shape[:-2] + (3,))
    D[..., 2] = np.where(d == 0, 1.0, d)
    return (U * D[..., None, :]) @ Vt


def fit_similarity(x: np.ndarray, y: np.ndarray, with_scale: bool = True,
                   weights: np.ndarray | None = None,
                   prior: tuple[np.ndarray, float] | None = None) -> Similarity:
    """Least-squares similarity (Horn's closed form; Umeyama's scale) taking x onto y.

    ``weights`` (m,), non-negative, weight each pair's squared residual (the EM refinement passes
    its posterior masses); None weighs every pair equally.  ``prior`` = (R0, k), k >= 0: the
    rotation maximises tr(R^T (C + k R0)) instead of tr(R^T C), C the weighted cross-covariance
    of the centred pairs (a matrix von Mises-Fisher prior of concentration k about R0, in the
    units of C); centroids and scale are those of the pairs alone.  The rotation is
    :func:`rotation_of` (2D the closed-form angle, 3D Kabsch).
    """
    if len(x) < 2:
        raise ModalMorphError("a similarity transform needs at least 2 matched pairs")
    if weights is None:
        # The unweighted sums exactly as before weights existed (bitwise the same matches).
        cx, cy = x.mean(axis=0), y.mean(axis=0)
        wa = None
    else:
        w = np.asarray(weights, dtype=np.float64)
        total = float(np.sum(w))
        if not total > 0:
            raise ModalMorphError("a similarity transform needs pairs of positive weight")
        cx, cy = w @ x / total, w @ y / total
        wa = w[:, None]
    a, b = x - cx, y - cy
    aw = a if wa is None else wa * a
    # R maximises tr(R^T (C + k R0)), C = sum_k w_k b_k a_k^T the cross-covariance of the pairs.
    C = b.T @ aw
    R = rotation_of(C if prior is None or prior[1] <= 0 else C + float(prior[1]) * np.asarray(prior[0]))
    ra = aw @ R.T
    denom = float(np.sum(aw * a))
    scale = float(np.sum(ra * b) / denom) if with_scale and denom > 0 else 1.0
    if not np.isfinite(scale) or scale <= 0:
        scale = 1.0
    return Similarity(rotation=R, scale=scale, translation=cy - scale * cx @ R.T)


#: Fewest queries for which a k-d tree query runs on every core: scipy starts its threads on every
#: call, which costs more than a few thousand queries take on one (measured: 1,000 queries of 16
#: neighbours among 200 points, 2.0 ms on one thread, 2.4 ms with workers=-1 on 2 cores).
PARALLEL_QUERIES = 4096


def query_workers(count: int) -> int:
    """``workers`` argument of a k-d tree query of ``count`` points: all cores (-1) for large
    queries, one thread otherwise (same results either way)."""
    return -1 if count >= PARALLEL_QUERIES else 1


def point_tree(points: np.ndarray) -> cKDTree:
    """A k-d tree for nearest-point queries on surface samples.

    Built unbalanced and without node compaction: on 100,000 points of a surface this makes a
    build plus 100,000 queries about 3 times faster than the defaults (measured, scipy 1.17).
    """
    return cKDTree(points, balanced_tree=False, compact_nodes=False)


def symmetric_distances(a: np.ndarray, b: np.ndarray, tree_b: cKDTree | None = None) -> tuple[float, float]:
    """Mean symmetric nearest-point distance and Hausdorff distance between two point sets."""
    tree_b = point_tree(b) if tree_b is None else tree_b
    dab, _ = tree_b.query(a, workers=query_workers(len(a)))
    dba, _ = point_tree(a).query(b, workers=query_workers(len(b)))
    mean = 0.5 * (float(dab.mean()) + float(dba.mean()))
    return mean, max(float(dab.max()), float(dba.max()))


def nearest_distances(points: np.ndarray, target: np.ndarray, tree: cKDTree | None = None) -> np.ndarray:
    """Distance from each point to the nearest target point, in the points' unit."""
    tree = point_tree(target) if tree is None else tree
    return tree.query(points, workers=query_workers(len(points)))[0]
