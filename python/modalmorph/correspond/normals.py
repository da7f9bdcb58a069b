"""Unsigned vertex normals of a contour or surface, for the registration's E-step.

A vertex's normal is the principal eigenvector of sum_c a_c n_c n_c^T over its cells c (segments
in 2D, triangles in 3D; a_c the cell's length or area, n_c its unit normal).  The sign is
arbitrary: the E-step compares normals by |n_y . n_z|, so meshes whose cells are not consistently
oriented (common after decimation or from a point list turned into a polyline) need no
re-orientation.  numpy's batched ``eigh`` does the per-vertex 2x2 / 3x3 eigenproblems.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from ..geometry import triangle_normals
from ..shape import Shape


def cell_normals(points: np.ndarray, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (c, dim) and sizes (c,) of segments (2D, cells (c, 2)) or triangles (3D,
    cells (c, 3)); size = length or area, in the points' unit (^2).  Zero-size cells get a zero
    normal and size 0."""
    if cells.shape[1] == 2:
        e = points[cells[:, 1]] - points[cells[:, 0]]
        raw = np.column_stack([-e[:, 1], e[:, 0]])
        size = np.linalg.norm(raw, axis=1)
    else:
        raw = triangle_normals(points, cells)
        size = 0.5 * np.linalg.norm(raw, axis=1)
    norm = np.linalg.norm(raw, axis=1)
    unit = np.divide(raw, norm[:, None], out=np.zeros_like(raw), where=norm[:, None] > 0)
    return unit, size


def vertex_normals(shape: Shape) -> Optional[np.ndarray]:
    """Unsigned unit normal (n, dim) at every vertex of ``shape``, or None when the shape has no
    cells of its dimension (a point list; 3D polylines) or some vertex touches none."""
    points = np.asarray(shape.points, dtype=np.float64)
    dim = points.shape[1]
    cells = shape.edges() if dim == 2 else shape.triangles()
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, dim)
    if cells.shape[0] == 0:
        return None
    unit, size = cell_normals(points, cells)
    outer = size[:, None, None] * unit[:, :, None] * unit[:, None, :]
    tensor = np.zeros((points.shape[0], dim, dim))
    for corner in range(dim):
        np.add.at(tensor, cells[:, corner], outer)
    if np.any(np.trace(tensor, axis1=1, axis2=2) <= 0.0):
        return None
    return np.linalg.eigh(tensor)[1][:, :, -1]
