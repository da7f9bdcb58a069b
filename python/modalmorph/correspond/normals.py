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
    tensor = _corner_sums(cells, outer.reshape(-1, dim * dim), points.shape[0]).reshape(-1, dim, dim)
    if np.any(np.trace(tensor, axis1=1, axis2=2) <= 0.0):
        return None
    return np.linalg.eigh(tensor)[1][:, :, -1]


def _corner_sums(cells: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Per vertex (n, k), the sum of ``values`` (c, k) over the cells (c, corners) it is a corner
    of: one bincount, summing corner 0's cells in order, then corner 1's, ... (the order of
    np.add.at once per corner, so the same sums bit for bit, without add.at's per-index cost)."""
    k = values.shape[1]
    slots = (cells.T.reshape(-1, 1) * k + np.arange(k)).ravel()
    weights = np.tile(values, (cells.shape[1], 1)).ravel()
    return np.bincount(slots, weights, minlength=n * k).reshape(n, k)


#: Points put inside each segment of a contour (at the quarter, half and three-quarter marks), so
#: that with its vertices a contour is sampled 4 times as densely.  See :func:`segment_points`.
SEGMENT_POINTS = 3


def segment_points(points: np.ndarray, segments: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points of a contour between its vertices, with the unit normals of their segments.

    :data:`SEGMENT_POINTS` evenly spaced points inside every segment.  With the vertices they
    sample the contour 4 times as densely, so that a registration against them fits the contour,
    not the places where its vertices happen to lie: against the vertices alone, two different
    samplings of one contour pull a registration along it until vertices face vertices.

    Parameters
    ----------
    points : (n, 2) array
        Contour vertices, any unit.
    segments : (c, 2) int array
        Its segments (vertex index pairs).

    Returns
    -------
    (c * SEGMENT_POINTS, 2) array, (c * SEGMENT_POINTS, 2) array
        The points (the vertices' unit) and their segments' unit normals (zero for a zero-length
        segment; the sign is arbitrary, as for :func:`vertex_normals`).
    """
    points = np.asarray(points, dtype=np.float64)
    segments = np.asarray(segments, dtype=np.int64).reshape(-1, 2)
    a, b = points[segments[:, 0]], points[segments[:, 1]]
    unit, _ = cell_normals(points, segments)
    f = np.arange(1, SEGMENT_POINTS + 1) / (SEGMENT_POINTS + 1)
    inside = (a[None] + f[:, None, None] * (b - a)[None]).reshape(-1, 2)
    return inside, np.tile(unit, (SEGMENT_POINTS, 1))
