"""Synthetic shape pairs with known correspondences, for tests and benchmarks (numpy only).

Each pair is two different samplings of one smooth shape, the second deformed smoothly, scaled,
rotated and shifted.  Every node carries its parameter (angle on a contour, direction on a sphere),
so the true correspondence of any source node is known.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from .shape import Shape


@dataclass(frozen=True)
class SyntheticPair:
    """A source and a target shape and each node's parameter on the common underlying shape.

    ``source_param`` / ``target_param`` are angles (n,) in 2D and unit directions (n, 3) in 3D;
    ``tolerance`` is the parameter distance within which a matched target node counts as correct
    (one target node spacing).
    """

    source: Shape
    target: Shape
    source_param: np.ndarray
    target_param: np.ndarray
    tolerance: float

    def _param_distance(self) -> np.ndarray:
        a, b = self.source_param, self.target_param
        if a.ndim == 1:
            d = np.abs(a[:, None] - b[None, :]) % (2 * np.pi)
            return np.minimum(d, 2 * np.pi - d)
        return np.arccos(np.clip(a @ b.T, -1.0, 1.0))

    def correct(self, target_index: np.ndarray) -> np.ndarray:
        """Boolean mask over source nodes: matched, and within ``tolerance`` of the truth."""
        matched = target_index >= 0
        ok = np.zeros(target_index.shape, dtype=bool)
        d = self._param_distance()
        rows = np.flatnonzero(matched)
        ok[rows] = d[rows, target_index[rows]] <= self.tolerance
        return ok

    def errors_in_spacings(self, target_index: np.ndarray) -> np.ndarray:
        """For each matched source node, how far its partner is from the truth, in target spacings."""
        rows = np.flatnonzero(target_index >= 0)
        return self._param_distance()[rows, target_index[rows]] / self.tolerance

    def precision_recall(self, target_index: np.ndarray) -> tuple[float, float]:
        """Precision (correct / matched) and recall (correct / min(n1, n2))."""
        good = int(np.count_nonzero(self.correct(target_index)))
        matched = int(np.count_nonzero(target_index >= 0))
        possible = min(self.source.n, self.target.n)
        return (good / matched if matched else 0.0), good / possible


def _contour(theta: np.ndarray) -> np.ndarray:
    r = 1.0 + 0.25 * np.cos(2 * theta) + 0.1 * np.sin(3 * theta)
    return np.column_stack([1.2 * r * np.cos(theta), r * np.sin(theta)])


def _warp(p: np.ndarray, amount: float) -> np.ndarray:
    out = p.copy()
    out[:, 0] += amount * np.sin(1.3 * p[:, 1])
    out[:, 1] += amount * 0.7 * np.sin(1.1 * p[:, 0] + 0.5)
    if p.shape[1] == 3:
        out[:, 2] += amount * 0.6 * np.sin(0.9 * p[:, 0] + 1.1 * p[:, 1])
    return out


def _closed_line(n: int) -> tuple:
    return (np.append(np.arange(n), 0),)


def contour_pair(n1: int = 60, n2: int = 48, angle_deg: float = 30.0, warp: float = 0.12,
                 scale: float = 0.8, jitter: float = 0.3, seed: int = 0) -> SyntheticPair:
    """Two samplings of a smooth closed contour; the target is warped, scaled and rotated."""
    rng = np.random.default_rng(seed)
    t1 = np.sort((np.arange(n1) + jitter * rng.uniform(-0.5, 0.5, n1)) * 2 * np.pi / n1)
    t2 = np.sort((np.arange(n2) + 0.5 + jitter * rng.uniform(-0.5, 0.5, n2)) * 2 * np.pi / n2)
    a = np.deg2rad(angle_deg)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    X1 = _contour(t1) * 40.0 + np.array([120.0, 130.0])
    X2 = scale * _warp(_contour(t2), warp) @ R.T * 40.0 + np.array([128.0, 121.0])
    return SyntheticPair(Shape(X1, lines=_closed_line(n1)), Shape(X2, lines=_closed_line(n2)),
                         t1, t2, tolerance=2 * np.pi / n2)


def _sphere_directions(n: int, rng: np.random.Generator) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (1.0 + 5 ** 0.5) * i
    u = np.column_stack([np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z])
    return u @ Rotation.random(random_state=rng).as_matrix().T


def _blob(u: np.ndarray) -> np.ndarray:
    r = 1.0 + 0.2 * u[:, 0] * u[:, 1] + 0.15 * u[:, 2] ** 2
    return u * r[:, None] * np.array([1.4, 1.0, 0.8])


def surface_pair(n1: int = 150, n2: int = 120, angle_deg: float = 30.0, warp: float = 0.12,
                 scale: float = 0.85, seed: int = 0) -> SyntheticPair:
    """Two samplings of a smooth closed surface, triangulated; the target warped and rotated."""
    rng = np.random.default_rng(seed)
    u1, u2 = _sphere_directions(n1, rng), _sphere_directions(n2, rng)
    R = Rotation.from_rotvec(np.deg2rad(angle_deg) * np.array([0.3, 0.5, 0.81]) /
                             np.linalg.norm([0.3, 0.5, 0.81])).as_matrix()
    X1 = _blob(u1) * 30.0
    X2 = scale * _warp(_blob(u2), warp) @ R.T * 30.0 + np.array([5.0, -3.0, 2.0])
    tri1, tri2 = ConvexHull(u1).simplices, ConvexHull(u2).simplices
    return SyntheticPair(Shape(X1, polys=tuple(tri1)), Shape(X2, polys=tuple(tri2)), u1, u2,
                         tolerance=float(np.sqrt(4 * np.pi / n2)))


def correspondence_angles(pair: SyntheticPair, target_index: np.ndarray) -> np.ndarray:
    """Error of every source node's correspondence on a 3D pair, radians (NaN when unmatched).

    The angle between the node's direction on the underlying sphere and its partner's; O(n), so
    it also serves pairs too large for the pairwise parameter distances of :class:`SyntheticPair`.
    """
    ti = np.asarray(target_index)
    out = np.full(ti.shape, np.nan)
    m = ti >= 0
    cos = np.sum(pair.source_param[m] * pair.target_param[ti[m]], axis=1)
    out[m] = np.arccos(np.clip(cos, -1.0, 1.0))
    return out
