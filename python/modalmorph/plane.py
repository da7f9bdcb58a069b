"""Contours given in 3D coordinates on one oblique plane (a short-axis slice in scanner space).

A contour drawn on an oblique view comes out of a viewer in world coordinates: its z is not
constant, so it is not recognised as 2D, and projecting it onto x, y (``dim=2``) would foreshorten
it.  When the source and the target both lie in one plane, they are matched and morphed in that
plane's coordinates and every result is carried back into world coordinates
(:func:`common_plane`, :class:`Plane`).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from .results import Match, Morph
from .shape import FLAT_RTOL, Shape, infer_dim, spread


@dataclass(frozen=True)
class Plane:
    """A plane of world space: world = origin + x axes[0] + y axes[1] for plane coordinates x, y.

    Attributes
    ----------
    origin : (3,) array
        A point of the plane (the shapes' joint centroid), world unit.
    axes : (2, 3) array
        Orthonormal in-plane axes; (axes[0], axes[1], their cross product) is right-handed.
    """

    origin: np.ndarray
    axes: np.ndarray

    @property
    def normal(self) -> np.ndarray:
        """The unit normal axes[0] x axes[1], (3,)."""
        return np.cross(self.axes[0], self.axes[1])

    def to_plane(self, points: np.ndarray) -> np.ndarray:
        """Plane coordinates (..., 2) of world points (..., 3) on the plane."""
        return (np.asarray(points, dtype=np.float64) - self.origin) @ self.axes.T

    def to_world(self, coords: np.ndarray) -> np.ndarray:
        """World points (..., 3) of plane coordinates (..., 2)."""
        return self.origin + np.asarray(coords, dtype=np.float64) @ self.axes

    def shape(self, shape):
        """A shape (or a point array) on the plane, in plane coordinates, with its cells."""
        if isinstance(shape, Shape):
            return Shape(self.to_plane(shape.points), shape.lines, shape.polys)
        return self.to_plane(shape)

    def world_shape(self, shape: Shape) -> Shape:
        """A shape in plane coordinates, in world coordinates on the plane, with its cells."""
        return Shape(self.to_world(shape.points), shape.lines, shape.polys)

    def match(self, m: Match) -> Match:
        """A match computed in plane coordinates, in world coordinates: positions on the plane,
        the in-plane rotation R turned into the world's (Q^T R Q on the plane, the identity along
        its normal; Q the axes) and the translation that goes with it (y = s R3 x + t3 for world
        points x of the plane)."""
        Q, n = self.axes, self.normal
        R3 = Q.T @ np.asarray(m.rotation) @ Q + np.outer(n, n)
        t3 = self.origin - m.scale * R3 @ self.origin + np.asarray(m.translation) @ Q
        positions = None if m.positions is None else self.to_world(m.positions)
        return replace(m, rotation=R3, translation=t3, positions=positions,
                       info=dict(m.info, plane=self.to_dict()))

    def morph(self, m: Morph) -> Morph:
        """A morph computed in plane coordinates, in world coordinates (frames, targets, match)."""
        return replace(m, frames=self.to_world(m.frames), targets=self.to_world(m.targets),
                       match=self.match(m.match), params=dict(m.params, plane=self.to_dict()))

    def to_dict(self) -> dict:
        """The plane as JSON-ready lists (``origin``, ``axes``)."""
        return {"origin": self.origin.tolist(), "axes": self.axes.tolist(),
                "coordinates": "world = origin + x axes[0] + y axes[1]"}


def common_plane(source, target, dim: Optional[int]) -> Optional[Plane]:
    """The plane that 3D ``source`` and ``target`` (Shapes or point arrays) both lie in, or None:
    when either is not 3D, a z = const pair (recognised as 2D already), a forced ``dim=3``, or
    points spread off one plane (more than :data:`modalmorph.shape.FLAT_RTOL` of their largest
    spread, the test that refuses one planar 3D shape: an oblique plane's rounding stays orders of
    magnitude below, a real surface's thickness above); also None when the points are not finite
    or too few, so that the shapes' own checks report them.  The axes are the joint points' two principal directions, each with its largest
    component positive, so they do not depend on the shapes' order or numbering."""
    if dim == 3:
        return None
    try:
        points = [np.asarray(s.points if isinstance(s, Shape) else s) for s in (source, target)]
    except (TypeError, ValueError):
        return None
    if any(p.dtype.kind not in "iuf" or p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 3
           or not np.all(np.isfinite(p)) for p in points):
        return None                                    # the shapes' own checks name the fault
    points = [p.astype(np.float64) for p in points]
    if all(infer_dim(p) == 2 for p in points):
        return None                                    # constant z: the 2D path as it is
    joint = np.vstack(points)
    _, s = spread(joint)                    # the singular values alone first: most pairs are not flat
    if not (s[1] > FLAT_RTOL * s[0] and s[2] <= FLAT_RTOL * s[0]):
        return None
    origin, _, Vt = spread(joint, directions=True)
    return Plane(origin=origin, axes=_signed(Vt[:2]))


def planar(source, target, dim: Optional[int]) -> tuple:
    """(:func:`common_plane`, source, target): the shapes in that plane's coordinates when they
    share one, else as given (and None)."""
    plane = common_plane(source, target, dim)
    return (None, source, target) if plane is None else (plane, plane.shape(source), plane.shape(target))


def _signed(axes: np.ndarray) -> np.ndarray:
    """Each row of ``axes`` (k, 3) with its largest-magnitude component made positive."""
    big = np.abs(axes).argmax(axis=1)
    return axes * np.sign(axes[np.arange(len(axes)), big])[:, None]
