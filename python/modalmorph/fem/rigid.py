"""Rigid-body motions: translations and infinitesimal rotations as nodal fields."""
from __future__ import annotations

import numpy as np


def rigid_basis(points: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Rigid translations and infinitesimal rotations about ``centre`` evaluated at ``points``:
    (n dim, 3 or 6), node-major; columns t_x, t_y, [t_z,] then w_z (2D) or w_x, w_y, w_z (3D),
    the field of column w_e being e x (X - centre).  Same length unit as the points."""
    n, dim = points.shape
    c = points - centre
    # Rotation about axis e: e x c, whose components p, q (e, p, q cyclic) are -c_q and c_p: the
    # values of np.cross, filled in without its general-purpose overhead.
    turns = ((0, 1),) if dim == 2 else ((1, 2), (2, 0), (0, 1))
    B = np.zeros((n, dim, dim + len(turns)))
    for a in range(dim):
        B[:, a, a] = 1.0
    for e, (p, q) in enumerate(turns):
        B[:, p, dim + e] = -c[:, q]
        B[:, q, dim + e] = c[:, p]
    return B.reshape(n * dim, -1)


def rigid_fields(points: np.ndarray) -> np.ndarray:
    """Orthonormal basis (n dim, 3 or 6) of rigid translations and small rotations, node-major."""
    q, _ = np.linalg.qr(rigid_basis(points, points.mean(axis=0)))
    return q
