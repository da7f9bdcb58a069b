"""The rigid part of a morph (co-rotational split): a rotation about the source's weighted centroid
and a translation, fitted to the goals and taken out before the modal analysis.

The shape at profile value s (0 at the source, 1 at the end) is

    x(s) = c + s t + R(s theta) (X + u - c),

with c the weighted centroid of the source X, t the shift of the centroids, R(s theta) the
rotation by the fraction s of the fitted rotation (its angle in 2D, its rotation vector in 3D:
the geodesic interpolation, so a finite rotation keeps the shape's size all the way) and u the
deformation, solved in the co-rotated frame.  A rigid motion of the source is then all rotation
and translation: its deformation goal is zero to rounding and it stores no strain energy.  A
change of size is a deformation.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import ModalMorphError


@dataclass(frozen=True)
class RigidPart:
    """x -> c + t + R(theta) (x - c).

    Attributes
    ----------
    centre : (dim,) array
        Weighted centroid c of the source, normalised length.
    shift : (dim,) array
        Translation t (goals' weighted centroid minus c), normalised length.
    theta : (1,) or (3,) array
        Rotation angle (2D, radians) or rotation vector (3D, radians).
    """

    centre: np.ndarray
    shift: np.ndarray
    theta: np.ndarray

    @property
    def angle(self) -> float:
        """Rotation angle, radians."""
        return float(np.linalg.norm(self.theta))

    def rotations(self, s: np.ndarray) -> np.ndarray:
        """Rotation matrices (len(s), dim, dim) at profile values s."""
        s = np.atleast_1d(np.asarray(s, dtype=np.float64))
        if self.theta.size == 1:
            a = s * float(self.theta[0])
            c, n = np.cos(a), np.sin(a)
            return np.stack([np.stack([c, -n], -1), np.stack([n, c], -1)], -2)
        return Rotation.from_rotvec(s[:, None] * self.theta[None, :]).as_matrix()

    def place(self, s: np.ndarray, shapes: np.ndarray) -> np.ndarray:
        """x(s) for shapes (F, n, dim) of the co-rotated body (X + u), one profile value each."""
        R = self.rotations(s)
        s = np.atleast_1d(np.asarray(s, dtype=np.float64))
        return (self.centre + s[:, None, None] * self.shift
                + np.einsum("fij,fnj->fni", R, shapes - self.centre))

    def corotate(self, goals: np.ndarray) -> np.ndarray:
        """Goals pulled back into the source's frame: R^T (g - c - t) + c."""
        R = self.rotations(np.ones(1))[0]
        return (goals - self.centre - self.shift) @ R + self.centre


def fit_rigid(points: np.ndarray, goals: np.ndarray, weights: np.ndarray) -> RigidPart:
    """Weighted least-squares rotation and translation taking ``points`` (n, dim) onto ``goals``.

    The closed-form angle in 2D; scipy's ``Rotation.align_vectors`` (Kabsch) in 3D.  No scale: a
    change of size is elastic.
    """
    w = np.asarray(weights, dtype=np.float64)
    if not np.sum(w) > 0:
        raise ModalMorphError("no model node has a trusted goal (every confidence is 0); the "
                              "matching found no usable correspondence (try a larger max_affinity)")
    w = w / w.sum()
    c, g = w @ points, w @ goals
    a, b = points - c, goals - g
    if points.shape[1] == 2:
        wa = a * w[:, None]
        theta = np.array([np.arctan2(np.sum(wa[:, 0] * b[:, 1] - wa[:, 1] * b[:, 0]),
                                     np.sum(wa * b))])
    else:
        theta = Rotation.align_vectors(b, a, weights=w)[0].as_rotvec()
    return RigidPart(centre=c, shift=g - c, theta=theta)
