"""Quality of a morph's frames, measured independently of the engine (tests and bench/).

Excursion: the largest distance of a vertex from the straight segment between its first and last
positions; overshoot: how far past its last position a vertex goes along that segment; final
distances: the last frame's vertices to the target's cells (polyline segments in 2D, exact; in 3D
the target's vertices, an upper bound of the distance to its triangles).  All over the target's
bounding-box diagonal.  Folds: 2D crossings of non-adjacent segments and 3D triangles whose normal
turned by more than 90 degrees from the source's turned with the frame (the rotation that best
aligns the source's vertices with the frame's), the largest count over the frames.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from modalmorph.cells import closest_points


def diagonal(points: np.ndarray) -> float:
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))


def path_deviation(frames: np.ndarray) -> tuple[float, float]:
    """(largest excursion, largest overshoot) in the frames' length unit."""
    p0, p1 = frames[0], frames[-1]
    seg = p1 - p0
    length = np.linalg.norm(seg, axis=1)
    u = seg / np.where(length > 0, length, 1.0)[:, None]
    rel = frames - p0[None]
    along = np.einsum("fvd,vd->fv", rel, u)
    beyond = np.maximum(along - length[None], 0.0)
    before = np.maximum(-along, 0.0)
    perp = np.linalg.norm(rel - along[..., None] * u[None], axis=2)
    excursion = np.sqrt(perp ** 2 + (beyond + before) ** 2)
    return float(excursion.max()), float(beyond.max())


def final_distances(frame: np.ndarray, target) -> np.ndarray:
    return closest_points(target, frame).distance


def self_intersections(points: np.ndarray, lines) -> int:
    """Crossings between non-adjacent segments of a 2D contour's polylines."""
    idx = np.vstack([np.column_stack([line[:-1], line[1:]]) for line in lines])
    a, b = points[idx[:, 0]], points[idx[:, 1]]

    def orient(p, q, r):
        return np.sign((q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1])
                       - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0]))

    A, B, C, D = a[:, None], b[:, None], a[None], b[None]
    cross = (orient(A, B, C) * orient(A, B, D) < 0) & (orient(C, D, A) * orient(C, D, B) < 0)
    share = (idx[:, None, :, None] == idx[None, :, None, :]).any(axis=(2, 3))
    return int(np.count_nonzero(np.triu(cross & ~share, 1)))


def flipped_triangles(source, frame: np.ndarray) -> int:
    """Triangles of a 3D surface whose normal turned by more than 90 degrees from the source's
    turned by the frame's rotation: a frame turned as a whole (up to 180 degrees) folds nothing."""
    tri = np.asarray([p for p in source.polys if len(p) == 3])
    def normals(x):
        return np.cross(x[tri[:, 1]] - x[tri[:, 0]], x[tri[:, 2]] - x[tri[:, 0]])
    turn, _ = Rotation.align_vectors(frame - frame.mean(axis=0),
                                     source.points - source.points.mean(axis=0))
    turned = turn.apply(normals(source.points))
    return int(np.count_nonzero(np.sum(turned * normals(frame), axis=1) < 0))


def quality(morph, source, target) -> dict:
    """Every acceptance measure of one morph (lengths over the target's diagonal)."""
    diag = diagonal(target.points)
    exc, over = path_deviation(morph.frames)
    d = final_distances(morph.frames[-1], target)
    out = dict(excursion=exc / diag, overshoot=over / diag, final_mean=float(d.mean()) / diag,
               final_hausdorff=float(d.max()) / diag)
    if source.dim == 2 and source.lines:
        out["crossings"] = max(self_intersections(f, source.lines) for f in morph.frames)
    elif source.dim == 3 and source.polys:
        out["flipped"] = max(flipped_triangles(source, f) for f in morph.frames)
    return out


#: Acceptance bounds of issue 10: distances as fractions of the target's diagonal; no 2D
#: self-intersection and no flipped triangle in any frame (counts).
BOUNDS = dict(excursion=0.10, overshoot=0.05, final_mean=0.01, final_hausdorff=0.03, crossings=0,
              flipped=0)


def failures(q: dict) -> list:
    """Names of the acceptance measures ``q`` violates (a fold count it lacks is 0)."""
    return [k for k, v in BOUNDS.items() if q.get(k, 0) > v]
