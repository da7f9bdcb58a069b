"""Unsigned vertex normals of a contour or surface, for the registration's E-step.

A vertex's normal is the principal eigenvector of sum_c a_c n_c n_c^T over its cells c (segments
in 2D, triangles in 3D; a_c the cell's length or area, n_c its unit normal); on a contour, where
that tensor is isotropic (two segments of one length at a right angle, as at the corners of a
contour traced on a pixel grid), the normal of the chord between the vertex's two neighbours; on
a surface, where its top two eigenvalues tie (planar fans of one area at a right angle, as on a
voxel-face surface), the vertex's area vector projected onto the tied eigenvectors' span.
The sign is arbitrary: the E-step compares normals by |n_y . n_z|, so meshes whose cells are not
consistently oriented (common after decimation or from a point list turned into a polyline) need
no re-orientation.  numpy's batched ``eigh`` does the per-vertex 2x2 / 3x3 eigenproblems.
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
    w, V = np.linalg.eigh(tensor)
    normals = V[:, :, -1]
    # Where the tensor has no single principal direction (its top two eigenvalues equal to
    # rounding): on a contour the chord's normal, on a surface the area vector's direction within
    # the top eigenspace.
    tied = w[:, -1] - w[:, -2] <= ISOTROPIC_RTOL * w[:, -1]
    if tied.any() and dim == 2:
        _chord_normals(points, cells, normals, tied)
    elif tied.any():
        area = _corner_sums(cells, unit * size[:, None], points.shape[0])
        _area_normals(area, w, V, normals, tied)
    return normals


def _area_normals(area: np.ndarray, w: np.ndarray, V: np.ndarray, normals: np.ndarray,
                  which: np.ndarray) -> None:
    """The normal of each surface vertex in ``which`` ((n,) bool): its area vector ``area`` (n, 3),
    the sum of its triangles' oriented area vectors, projected onto the top eigenspace of its
    triangles' tensor (eigenvalues w (n, 3) ascending, eigenvectors V (n, 3, 3)) and normalised,
    in place in ``normals`` (n, 3); a vertex whose projection vanishes (its triangles wound both
    ways) keeps its eigenvector.

    The tensor's top two eigenvalues tie where two planar fans of one area meet at a right angle,
    along the edges and at the corners of a voxel-face surface (a mask exported without
    smoothing; at a corner all three tie); there its eigenvector is whatever the rounding makes
    it, and the same surface turned got normals up to 90 degrees apart.  The top eigenspace is
    the span of the tied eigenvectors (all of space where the third ties too); the area vector's
    part in it is the bisector of the fans (the corner's diagonal), which turns with the surface.
    """
    rows = np.flatnonzero(which)
    top = V[rows][:, :, 1:]                                            # (k, 3, 2)
    full = w[rows, 1] - w[rows, 0] <= ISOTROPIC_RTOL * w[rows, 2]      # the third ties too
    a = area[rows]
    projected = np.einsum("kij,kj->ki", top, np.einsum("kij,ki->kj", top, a))
    projected[full] = a[full]
    length = np.linalg.norm(projected, axis=1)
    ok = length > ISOTROPIC_RTOL * np.linalg.norm(a, axis=1)
    normals[rows[ok]] = projected[ok] / length[ok, None]


#: Relative gap (lambda_max - lambda_min) / lambda_max of a contour vertex's segment tensor at or
#: below which it counts as isotropic and the vertex takes its chord's normal
#: (:func:`_chord_normals`): equal to rounding where two segments of one length meet at a right
#: angle; a real gap, however small, keeps the tensor's eigenvector, which then turns with the
#: contour.  On a surface, the same relative gap between the two largest eigenvalues of a
#: vertex's triangle tensor (and between the two smallest, over the largest, for a corner where
#: all three tie) marks the ties of :func:`_area_normals`.
ISOTROPIC_RTOL = 1e-9


def _chord_normals(points: np.ndarray, segments: np.ndarray, normals: np.ndarray,
                   which: np.ndarray) -> None:
    """The normal of each vertex in ``which`` ((n,) bool) that has two segments: perpendicular to
    the chord between its two neighbours (in place in ``normals`` (n, 2); the others keep theirs).

    The segments' tensor has no principal direction where two segments of one length meet at a
    right angle, the corners of a contour traced on a pixel grid, and there its eigenvector is
    whatever the rounding makes it: the same contour turned got other normals (on an embedded
    Sunnybrook slice the two differed by up to 88 degrees) and so another registration.  The chord
    is the length-weighted sum of the two segments' tangents: the bisector of the corner, which
    the tensor's eigenvector approaches as the corner's two segments tend to one length.
    """
    n = points.shape[0]
    ends = np.concatenate([segments, segments[:, ::-1]])               # (vertex, neighbour) rows
    degree = np.bincount(ends[:, 0], minlength=n)
    ends = ends[np.argsort(ends[:, 0], kind="stable")]
    two = np.flatnonzero((degree == 2) & which)
    first = np.concatenate([[0], np.cumsum(degree)[:-1]])[two]
    chord = points[ends[first + 1, 1]] - points[ends[first, 1]]
    length = np.linalg.norm(chord, axis=1)
    ok = length > 0
    normals[two[ok]] = np.column_stack([-chord[ok, 1], chord[ok, 0]]) / length[ok, None]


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
