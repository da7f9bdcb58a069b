"""Rigid-body motions: translations and infinitesimal rotations as nodal fields."""
from __future__ import annotations

import numpy as np


def rigid_basis(points: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Rigid translations and infinitesimal rotations about ``centre`` evaluated at ``points``:
    (n dim, 3 or 6), node-major; columns t_x, t_y, [t_z,] then w_z (2D) or w_x, w_y, w_z (3D),
    the field of column w_e being e x (X - centre).  Same length unit as the points."""
    n, dim = points.shape
    c = points - centre
    fields = [np.tile(np.eye(dim)[a], n) for a in range(dim)]
    if dim == 2:
        fields.append(np.column_stack([-c[:, 1], c[:, 0]]).ravel())
    else:
        for axis in np.eye(3):
            fields.append(np.cross(axis, c).ravel())
    return np.column_stack(fields)


def rigid_fields(points: np.ndarray) -> np.ndarray:
    """Orthonormal basis (n dim, 3 or 6) of rigid translations and small rotations, node-major."""
    q, _ = np.linalg.qr(rigid_basis(points, points.mean(axis=0)))
    return q
