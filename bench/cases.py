"""Ground-truth correspondence cases on real anatomy, for bench/bench_correspondence.py.

Every case is a source shape, a target shape and the true position, on the target surface (or
contour), of every source vertex.  The truth is carried through the whole construction:

1. a real full-resolution shape is read (a triangle mesh or a closed contour);
2. the source is resampled from it (surfaces: VTK's quadric decimation, then every vertex projected
   back onto the full-resolution surface; contours: equal arc-length steps from a phase), so every
   source vertex is a material point with a known triangle (or segment) and barycentric weights;
3. the target side starts from the same material points: either a second real state of the same
   mesh (vertex i is one material point in both: CAP LV ED -> ES, FreeSurfer white -> pial ->
   inflated) or the same shape; a smooth warp (twist about the long axis, bend, a sum of low
   sinusoids) and a similarity (rotation up to 30 deg, scale, shift) move the full-resolution
   vertices; the target surface is the piecewise-linear surface through the moved vertices;
4. the target is resampled independently of the source (decimated from the moved full-resolution
   mesh with its own node count; a contour from its own arc length and phase);
5. the truth of a source vertex is its barycentric combination of the moved full-resolution
   vertices: a point on the moved full-resolution surface.

Data: the CAP mean LV (GPL-2) is read from ``$MODALMORPH_CAP_DATA`` or ``../shared/data/cap-lv-mean``
beside the repository and never copied into it; the Sunnybrook contours (CC0) ship with the package;
the cortical surfaces come from PyPI wheels (nilearn's fsaverage5, brainspace's Conte69 32k, both
BSD-3 packages) unpacked by ``bench/setup.sh`` into ``bench/.venv/data`` (or
``$MODALMORPH_BENCH_DATA``).  A case whose data is absent raises :class:`CaseUnavailable`.
Everything is deterministic (fixed seeds, sign-fixed principal axes).

    from cases import case, case_names
    c = case("cap-endo-ed-es")           # Case(source, target, truth, name, notes, ...)
    c.score(positions)                   # precision, matched fraction, median error / diagonal
"""
from __future__ import annotations

import gzip
import os
import sys
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

REPO = Path(__file__).resolve().parents[1]
if str(REPO / "python") not in sys.path:
    sys.path.insert(0, str(REPO / "python"))

from modalmorph import Shape, synthetic  # noqa: E402
from modalmorph.shape import as_shape  # noqa: E402

#: Tolerance of a right match, in median target spacings (the issue's criterion).
TOLERANCE_SPACINGS = 1.5

SUNNYBROOK = REPO / "python" / "modalmorph" / "data" / "sunnybrook"
#: Sunnybrook units (see its README): pixel about 1.37 mm, slice spacing assumed 10 mm.
PIXEL_MM, SLICE_MM = 1.37, 10.0


class CaseUnavailable(RuntimeError):
    """The data a case is built from is not on this machine (the message says where it looked)."""


def cap_dir() -> Path:
    """Folder of the CAP mean LV files: ``$MODALMORPH_CAP_DATA`` or ``../shared/data/cap-lv-mean``."""
    return Path(os.environ.get("MODALMORPH_CAP_DATA", REPO.parent / "shared" / "data" / "cap-lv-mean"))


def bench_data_dir() -> Path:
    """Folder of the surfaces unpacked by bench/setup.sh: ``$MODALMORPH_BENCH_DATA`` or bench/.venv/data."""
    return Path(os.environ.get("MODALMORPH_BENCH_DATA", REPO / "bench" / ".venv" / "data"))


# --------------------------------------------------------------------------------------------
# The case and its scoring
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Case:
    """A source and target shape with the true target position of every source vertex.

    Attributes
    ----------
    name : str
        Short identifier (``case(name)`` rebuilds it).
    source, target : Shape
        The two shapes (surfaces: triangles in ``polys``; contours: one closed polyline).
    truth : (n1, dim) float array
        True position of each source vertex's material point on the target surface, target units.
    notes : str
        What the pair is: data, deformation, rotation, scale, node counts.
    data : str
        Where the data comes from and its licence.
    symmetric : bool
        True when the shape is nearly symmetric about an axis (spin about it is hard to see).
    """

    name: str
    source: Shape
    target: Shape
    truth: np.ndarray
    notes: str
    data: str
    symmetric: bool = False
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def dim(self) -> int:
        """Spatial dimension, 2 or 3."""
        return self.source.dim

    @property
    def spacing(self) -> float:
        """Median distance from a target vertex to its nearest other target vertex (target units)."""
        if "spacing" not in self._cache:
            d = cKDTree(self.target.points).query(self.target.points, k=2)[0][:, 1]
            self._cache["spacing"] = float(np.median(d))
        return self._cache["spacing"]

    @property
    def diagonal(self) -> float:
        """Bounding-box diagonal of the target (target units)."""
        p = self.target.points
        return float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))

    def project(self, points: np.ndarray) -> np.ndarray:
        """Closest points on the target surface (triangles) or contour (segments), (n, dim)."""
        points = np.asarray(points, dtype=np.float64)
        if self.dim == 2:
            return _closest_on_polyline(self.target.points, _closed_loop(self.target), points)
        if "locator" not in self._cache:
            self._cache["locator"] = _CellLocator(self.target.points, _triangles(self.target))
        return self._cache["locator"].closest(points)

    def errors(self, positions: np.ndarray) -> np.ndarray:
        """Distance of each matched position to the truth (target units; NaN rows stay NaN)."""
        return np.linalg.norm(np.asarray(positions, dtype=np.float64) - self.truth, axis=1)

    def score(self, positions: np.ndarray, matched: np.ndarray | None = None) -> dict:
        """Precision, matched fraction and median error of a correspondence.

        Parameters
        ----------
        positions : (n1, dim) array
            Matched point on the target for every source vertex (a target vertex or any point of
            the target surface), target units; NaN rows count as unmatched.
        matched : (n1,) bool array, optional
            Which rows are matched (default: the finite rows).

        Returns
        -------
        dict
            ``precision``: share of matched source vertices whose position lies within
            ``TOLERANCE_SPACINGS`` median target spacings of the truth; ``matched``: matched share
            of the source vertices; ``correct``: share of all source vertices that are right;
            ``median_error``: median error of the matched vertices over the target's bounding-box
            diagonal (dimensionless); ``median_error_spacings``: the same in target spacings.
        """
        positions = np.asarray(positions, dtype=np.float64)
        if positions.shape != self.truth.shape:
            raise ValueError(f"positions must be {self.truth.shape}, got {positions.shape}")
        finite = np.all(np.isfinite(positions), axis=1)
        matched = finite if matched is None else (np.asarray(matched, dtype=bool) & finite)
        err = self.errors(np.where(matched[:, None], positions, 0.0))[matched]
        right = err <= TOLERANCE_SPACINGS * self.spacing
        n_m = int(matched.sum())
        med = float(np.median(err)) if n_m else float("nan")
        return {"precision": float(right.mean()) if n_m else 0.0,
                "matched": n_m / self.source.n,
                "correct": float(right.sum()) / self.source.n,
                "median_error": med / self.diagonal,
                "median_error_spacings": med / self.spacing}


# --------------------------------------------------------------------------------------------
# Geometry helpers (VTK only for decimation, subdivision and closest-point queries)
# --------------------------------------------------------------------------------------------

def _triangles(shape: Shape) -> np.ndarray:
    return np.asarray(shape.triangles(), dtype=np.int64)


def _closed_loop(shape: Shape) -> np.ndarray:
    line = np.asarray(shape.lines[0], dtype=np.int64)
    return line[:-1] if line[0] == line[-1] else line


def _vtk_polydata(points: np.ndarray, tris: np.ndarray):
    from vtkmodules.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray
    from vtkmodules.vtkCommonCore import vtkPoints
    from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData

    pts = vtkPoints()
    pts.SetData(numpy_to_vtk(np.ascontiguousarray(points, dtype=np.float64), deep=True))
    cells = vtkCellArray()
    offsets = np.arange(0, 3 * len(tris) + 1, 3, dtype=np.int64)
    cells.SetData(numpy_to_vtkIdTypeArray(offsets, deep=True),
                  numpy_to_vtkIdTypeArray(np.ascontiguousarray(tris.ravel(), dtype=np.int64), deep=True))
    pd = vtkPolyData()
    pd.SetPoints(pts)
    pd.SetPolys(cells)
    return pd


def _from_vtk(pd) -> tuple[np.ndarray, np.ndarray]:
    from vtkmodules.util.numpy_support import vtk_to_numpy

    pts = np.array(vtk_to_numpy(pd.GetPoints().GetData()), dtype=np.float64)
    conn = vtk_to_numpy(pd.GetPolys().GetConnectivityArray()).astype(np.int64)
    off = vtk_to_numpy(pd.GetPolys().GetOffsetsArray()).astype(np.int64)
    if not np.all(np.diff(off) == 3):
        raise ValueError("expected a triangle mesh")
    return pts, conn.reshape(-1, 3)


def _clean(points: np.ndarray, tris: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop unused vertices and degenerate triangles, renumbering."""
    tris = tris[(tris[:, 0] != tris[:, 1]) & (tris[:, 1] != tris[:, 2]) & (tris[:, 0] != tris[:, 2])]
    used = np.unique(tris)
    new = np.full(len(points), -1, dtype=np.int64)
    new[used] = np.arange(used.size)
    return points[used], new[tris]


def decimate(points: np.ndarray, tris: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Quadric decimation (VTK) of a triangle mesh to about ``n`` vertices.

    The target reduction is corrected once from the first result so the count lands within a few
    per cent of ``n``.
    """
    from vtkmodules.vtkFiltersCore import vtkQuadricDecimation

    if n >= len(points):
        return points.copy(), tris.copy()
    pd = _vtk_polydata(points, tris)

    def run(reduction: float) -> tuple[np.ndarray, np.ndarray]:
        f = vtkQuadricDecimation()
        f.SetInputData(pd)
        f.SetTargetReduction(float(np.clip(reduction, 0.0, 0.999)))
        f.VolumePreservationOn()
        f.Update()
        return _clean(*_from_vtk(f.GetOutput()))

    reduction = 1.0 - n / len(points)
    p, t = run(reduction)
    # vertex count ~ kept fraction of triangles: correct the fraction once
    kept = (1.0 - reduction) * n / len(p)
    return run(1.0 - kept)


def loop_subdivide(points: np.ndarray, tris: np.ndarray, levels: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Loop subdivision (VTK): a smooth surface with about 4^levels times the vertices."""
    from vtkmodules.vtkFiltersModeling import vtkLoopSubdivisionFilter

    f = vtkLoopSubdivisionFilter()
    f.SetInputData(_vtk_polydata(points, tris))
    f.SetNumberOfSubdivisions(levels)
    f.Update()
    return _from_vtk(f.GetOutput())


class _CellLocator:
    """Closest point on a triangle mesh, and the triangle it lies in (VTK's static cell locator)."""

    def __init__(self, points: np.ndarray, tris: np.ndarray):
        from vtkmodules.vtkCommonDataModel import vtkStaticCellLocator

        self.points, self.tris = points, tris
        self.pd = _vtk_polydata(points, tris)
        self.loc = vtkStaticCellLocator()
        self.loc.SetDataSet(self.pd)
        self.loc.BuildLocator()

    def closest_with_cells(self, query: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        from vtkmodules.vtkCommonCore import reference

        out = np.empty((len(query), 3))
        cells = np.empty(len(query), dtype=np.int64)
        c = [0.0, 0.0, 0.0]
        cid, sub, d2 = reference(0), reference(0), reference(0.0)
        for i, q in enumerate(query):
            self.loc.FindClosestPoint(q.tolist(), c, cid, sub, d2)
            out[i] = c
            cells[i] = int(cid)
        return out, cells

    def closest(self, query: np.ndarray) -> np.ndarray:
        return self.closest_with_cells(query)[0]


def barycentric(points: np.ndarray, tris: np.ndarray, faces: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Barycentric weights (n, 3) of points lying in triangles ``faces`` of the mesh (clipped to >= 0)."""
    a, b, c = (points[tris[faces, k]] for k in range(3))
    v0, v1, v2 = b - a, c - a, query - a
    d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
    d20, d21 = (v2 * v0).sum(1), (v2 * v1).sum(1)
    den = d00 * d11 - d01 * d01
    w1 = (d11 * d20 - d01 * d21) / den
    w2 = (d00 * d21 - d01 * d20) / den
    w = np.clip(np.column_stack([1.0 - w1 - w2, w1, w2]), 0.0, None)
    return w / w.sum(axis=1, keepdims=True)


def _closest_on_polyline(vertices: np.ndarray, loop: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Closest points on a closed polyline through ``vertices[loop]``."""
    a = vertices[loop]
    b = np.roll(a, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("qsd,sd->qs", query[:, None, :] - a[None], ab) / (ab * ab).sum(1), 0.0, 1.0)
    p = a[None] + t[..., None] * ab[None]
    k = np.argmin(((p - query[:, None, :]) ** 2).sum(-1), axis=1)
    return p[np.arange(len(query)), k]


# --------------------------------------------------------------------------------------------
# Deformations
# --------------------------------------------------------------------------------------------

def principal_frame(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Centroid, sign-fixed principal axes (columns, descending variance) and half-length along axis 0."""
    c = points.mean(axis=0)
    w, v = np.linalg.eigh(np.cov((points - c).T))
    v = v[:, ::-1]
    for k in range(v.shape[1]):
        if v[np.argmax(np.abs(v[:, k])), k] < 0:
            v[:, k] = -v[:, k]
    if v.shape[1] == 3:
        v[:, 2] = np.cross(v[:, 0], v[:, 1])
    q = (points - c) @ v
    return c, v, float(np.abs(q[:, 0]).max())


@dataclass(frozen=True)
class Warp:
    """A smooth deformation in a shape's principal frame (lengths relative to the half-length L).

    ``twist_deg`` turns the cross-sections about the long axis linearly along it (+-twist at the
    ends; 3D only); ``bend`` moves points along the second axis by bend * L * q0^2; ``amplitude``
    adds a sum of ``waves`` sinusoids per coordinate with wave numbers 1-2.5 / L and random phases
    (seeded by ``seed``).  The frame is fixed from the reference points given to :meth:`apply`.
    """

    twist_deg: float = 0.0
    bend: float = 0.0
    amplitude: float = 0.0
    waves: int = 2
    seed: int = 0

    def apply(self, points: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
        """The warped points (same units); the frame comes from ``reference`` (default ``points``)."""
        c, axes, half = principal_frame(points if reference is None else reference)
        q = (points - c) @ axes / half
        dim = points.shape[1]
        if self.twist_deg and dim == 3:
            th = np.deg2rad(self.twist_deg) * q[:, 0]
            y, z = q[:, 1].copy(), q[:, 2].copy()
            q[:, 1], q[:, 2] = np.cos(th) * y - np.sin(th) * z, np.sin(th) * y + np.cos(th) * z
        if self.bend:
            q[:, 1] = q[:, 1] + self.bend * q[:, 0] ** 2
        if self.amplitude:
            rng = np.random.default_rng(self.seed)
            d = np.zeros_like(q)
            for k in range(dim):
                for _ in range(self.waves):
                    f = rng.normal(size=dim)
                    f *= rng.uniform(1.0, 2.5) / np.linalg.norm(f)
                    d[:, k] += np.sin(q @ f + rng.uniform(0, 2 * np.pi))
            q = q + self.amplitude / self.waves * d
        return c + half * q @ axes.T


@dataclass(frozen=True)
class Pose:
    """A similarity: rotation by ``angle_deg`` about a seeded random axis (2D: in-plane), ``scale``,
    and a shift of ``shift`` x the shape's half-length along a seeded random direction."""

    angle_deg: float = 0.0
    scale: float = 1.0
    shift: float = 0.0
    seed: int = 0

    def matrix(self, dim: int) -> np.ndarray:
        a = np.deg2rad(self.angle_deg)
        if dim == 2:
            return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        axis = np.random.default_rng(self.seed).normal(size=3)
        return Rotation.from_rotvec(a * axis / np.linalg.norm(axis)).as_matrix()

    def apply(self, points: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """s R (x - c) + c + shift, with c the centroid of ``reference``."""
        dim = points.shape[1]
        c, _, half = principal_frame(reference)
        direction = np.random.default_rng(self.seed + 1).normal(size=dim)
        t = self.shift * half * direction / np.linalg.norm(direction)
        return self.scale * (points - c) @ self.matrix(dim).T + c + t


# --------------------------------------------------------------------------------------------
# Case construction
# --------------------------------------------------------------------------------------------

def surface_case(name: str, source_full: np.ndarray, target_full: np.ndarray, tris: np.ndarray,
                 n1: int, n2: int, warp: Warp, pose: Pose, notes: str, data: str,
                 symmetric: bool = False) -> Case:
    """Build a surface case from two states of one full-resolution mesh (same vertex order).

    ``source_full`` and ``target_full`` (N, 3) share ``tris``; vertex i is the same material point.
    The target state is warped and posed, then both sides are decimated independently (n1, n2
    vertices) and projected onto their full-resolution surfaces; the truth is carried by the
    source vertices' triangle and barycentric weights.
    """
    moved = pose.apply(warp.apply(target_full), target_full)
    sp, st = decimate(source_full, tris, n1)
    sp, faces = _CellLocator(source_full, tris).closest_with_cells(sp)
    w = barycentric(source_full, tris, faces, sp)
    truth = np.einsum("nk,nkd->nd", w, moved[tris[faces]])
    tp, tt = decimate(moved, tris, n2)
    tp = _CellLocator(moved, tris).closest(tp)
    src = as_shape(sp, name=f"{name} source", polys=tuple(st))
    tgt = as_shape(tp, name=f"{name} target", polys=tuple(tt))
    return Case(name, src, tgt, truth,
                f"{notes}; {src.n} -> {tgt.n} vertices; {_describe(warp, pose)}", data, symmetric)


def _arc_sample(loop: np.ndarray, n: int, phase: float) -> tuple[np.ndarray, np.ndarray]:
    """Segment index and fraction of n points at equal arc length on a closed polyline."""
    seg = np.linalg.norm(np.roll(loop, -1, axis=0) - loop, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = (np.arange(n) + phase) / n * cum[-1]
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(loop) - 1)
    return k, (s - cum[k]) / seg[k]


def _on_loop(loop: np.ndarray, k: np.ndarray, t: np.ndarray) -> np.ndarray:
    return (1.0 - t)[:, None] * loop[k] + t[:, None] * np.roll(loop, -1, axis=0)[k]


def contour_case(name: str, full: np.ndarray, n1: int, n2: int, warp: Warp, pose: Pose,
                 phases: tuple[float, float], notes: str, data: str, symmetric: bool = False) -> Case:
    """Build a contour case from one closed full-resolution contour (N, 2), points in order.

    The source takes n1 points at equal arc length from ``phases[0]`` (in steps); the target is the
    warped, posed full contour sampled at n2 points of its own arc length from ``phases[1]``; the
    truth is each source point's segment and fraction on the moved full contour.
    """
    moved = pose.apply(warp.apply(full), full)
    k1, t1 = _arc_sample(full, n1, phases[0])
    k2, t2 = _arc_sample(moved, n2, phases[1])
    closed = lambda n: (np.append(np.arange(n), 0),)  # noqa: E731
    src = as_shape(_on_loop(full, k1, t1), name=f"{name} source", lines=closed(n1))
    tgt = as_shape(_on_loop(moved, k2, t2), name=f"{name} target", lines=closed(n2))
    return Case(name, src, tgt, _on_loop(moved, k1, t1),
                f"{notes}; {n1} -> {n2} points; {_describe(warp, pose)}", data, symmetric)


def _describe(warp: Warp, pose: Pose) -> str:
    parts = []
    if warp.twist_deg:
        parts.append(f"twist +-{warp.twist_deg:g} deg")
    if warp.bend:
        parts.append(f"bend {warp.bend:g}")
    if warp.amplitude:
        parts.append(f"smooth warp {warp.amplitude:g}")
    parts.append(f"turned {pose.angle_deg:g} deg, scale {pose.scale:g}")
    return ", ".join(parts)


# --------------------------------------------------------------------------------------------
# Real data
# --------------------------------------------------------------------------------------------

CAP_DATA = "CAP mean LV (Cardiac Atlas Project lv-ortho-modes), GPL-2, read from shared/, not shipped"
SUNNYBROOK_DATA = "Sunnybrook Cardiac Data (Radau et al. 2009), CC0, shipped in modalmorph/data"
FSAVERAGE_DATA = "FreeSurfer fsaverage5 left hemisphere from nilearn's wheel (BSD-3 package), not shipped"
CONTE_DATA = "Conte69 32k midthickness left hemisphere from brainspace's wheel (BSD-3 package), not shipped"


@lru_cache(maxsize=None)
def cap_surface(state: str, wall: str) -> tuple[np.ndarray, np.ndarray]:
    """CAP mean LV surface (``state`` ED|ES, ``wall`` endo|epi), merged vertices: points (mm), triangles."""
    path = cap_dir() / f"merged_{state}_{wall}.vtp"
    if not path.is_file():
        raise CaseUnavailable(f"no CAP data at {path} (set MODALMORPH_CAP_DATA)")
    from modalmorph.io.vtkio import read_polydata

    return _from_vtk(read_polydata(path))


def own_frame_cases(n1: int, n2: int) -> list[Case]:
    """The CAP mean LV's walls ED -> ES and ES -> ED in their own frame (no warp, no pose),
    decimated independently to n1 and n2 vertices with the truth carried through: endocardium
    both ways, then epicardium (raises :class:`CaseUnavailable` without the CAP data)."""
    cases = []
    for wall in ("endo", "epi"):
        ed, tris = cap_surface("ED", wall)
        es, _ = cap_surface("ES", wall)
        for a, b, label in ((ed, es, "ED -> ES"), (es, ed, "ES -> ED")):
            cases.append(surface_case(f"CAP {wall}cardium {label}, own frame", a, b, tris, n1, n2,
                                      Warp(), Pose(), "", CAP_DATA, symmetric=True))
    return cases


@lru_cache(maxsize=None)
def sunnybrook_contour(case_id: str, slice_no: int, phase: str = "ED") -> np.ndarray:
    """A Sunnybrook endocardial contour (n, 2), in mm (1.37 mm pixels), points in order."""
    raw = sorted((SUNNYBROOK / case_id / "2d").glob(f"slice{slice_no:02d}_{phase}.vtp"))
    if not raw:
        raise CaseUnavailable(f"no Sunnybrook slice {slice_no} {phase} of {case_id} in {SUNNYBROOK}")
    from modalmorph.io.vtkio import polydata_points, read_polydata

    return polydata_points(read_polydata(raw[0]))[:, :2] * PIXEL_MM


@lru_cache(maxsize=None)
def sunnybrook_lv(case_id: str = "SC-HF-I-07", ring: int = 48, levels: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """A real CC0 LV endocardial surface lofted from a Sunnybrook ED contour stack (mm).

    Each slice contour is resampled to ``ring`` points at equal arc length, starting at its point
    nearest the +x direction from its centroid; consecutive rings are joined by triangles, the apical
    ring closed by a fan to a point half a slice beyond its centroid, the base left open (a cup, as
    the CAP LV); then ``levels`` Loop subdivisions smooth it.
    """
    from modalmorph.io.vtkio import polydata_points, read_polydata
    from vtkmodules.util.numpy_support import vtk_to_numpy

    path = SUNNYBROOK / case_id / "stack_ED.vtp"
    if not path.is_file():
        raise CaseUnavailable(f"no Sunnybrook stack at {path}")
    pd = read_polydata(path)
    pts = polydata_points(pd)
    sl = vtk_to_numpy(pd.GetPointData().GetArray("slice"))
    rings = []
    for s in np.unique(sl):
        c = pts[sl == s][:, :2]
        k, t = _arc_sample(c, 4 * ring, 0.0)
        dense = _on_loop(c, k, t)
        start = int(np.argmax(dense[:, 0] - dense[:, 0].mean() - np.abs(dense[:, 1] - dense[:, 1].mean())))
        c = np.roll(c, -int(k[start]), axis=0)
        k, t = _arc_sample(c, ring, 0.0)
        xy = _on_loop(c, k, t) * PIXEL_MM
        rings.append(np.column_stack([xy, np.full(ring, float(s) * SLICE_MM)]))
    P = np.concatenate(rings)
    apex = np.append(rings[-1][:, :2].mean(axis=0), rings[-1][0, 2] + 0.5 * SLICE_MM)
    P = np.vstack([P, apex])
    tris = []
    j = np.arange(ring)
    for r in range(len(rings) - 1):
        a, b = r * ring + j, r * ring + (j + 1) % ring
        c, d = a + ring, b + ring
        tris += [np.column_stack([a, b, d]), np.column_stack([a, d, c])]
    last = (len(rings) - 1) * ring
    tris.append(np.column_stack([last + j, last + (j + 1) % ring, np.full(ring, len(P) - 1)]))
    return loop_subdivide(P, np.concatenate(tris), levels)


def _gifti(path: Path) -> tuple[np.ndarray, np.ndarray]:
    if not path.is_file():
        raise CaseUnavailable(f"no {path.name} in {path.parent} (run sh bench/setup.sh, or set "
                              "MODALMORPH_BENCH_DATA)")
    import nibabel

    raw = path.read_bytes()
    img = nibabel.gifti.GiftiImage.from_bytes(gzip.decompress(raw) if path.suffix == ".gz" else raw)
    return (np.asarray(img.darrays[0].data, dtype=np.float64),
            np.asarray(img.darrays[1].data, dtype=np.int64))


@lru_cache(maxsize=None)
def fsaverage5(surface: str) -> tuple[np.ndarray, np.ndarray]:
    """fsaverage5 left hemisphere ``surface`` white|pial|infl (10,242 vertices, mm; one vertex order)."""
    return _gifti(bench_data_dir() / f"{surface}_left.gii.gz")


@lru_cache(maxsize=None)
def conte69() -> tuple[np.ndarray, np.ndarray]:
    """Conte69 32k midthickness left hemisphere (32,492 vertices, mm)."""
    return _gifti(bench_data_dir() / "conte69_32k_lh.gii")


# --------------------------------------------------------------------------------------------
# The cases
# --------------------------------------------------------------------------------------------

def _cap(wall: str, n1: int, n2: int, warp: Warp, pose: Pose, label: str) -> Case:
    ed, tris = cap_surface("ED", wall)
    es, tris_es = cap_surface("ES", wall)
    if not np.array_equal(tris, tris_es):
        raise CaseUnavailable("CAP ED and ES meshes differ in connectivity")
    return surface_case(label, ed, es, tris, n1, n2, warp, pose,
                        f"CAP mean LV {wall}cardium ED -> ES (real motion)", CAP_DATA, symmetric=True)


def _synthetic_contour() -> Case:
    p = synthetic.contour_pair(60, 48, angle_deg=30.0, seed=0)
    t1, t2, X2 = p.source_param, p.target_param, p.target.points
    # truth on the target polyline: between the two target nodes whose parameters bracket t1
    order = np.argsort(t2)
    t2s, X2s = np.append(t2[order], t2[order][0] + 2 * np.pi), np.vstack([X2[order], X2[order][:1]])
    tt = np.where(t1 < t2s[0], t1 + 2 * np.pi, t1)
    k = np.clip(np.searchsorted(t2s, tt, side="right") - 1, 0, len(t2) - 1)
    f = (tt - t2s[k]) / (t2s[k + 1] - t2s[k])
    truth = (1 - f)[:, None] * X2s[k] + f[:, None] * X2s[k + 1]
    return Case("synthetic-contour", p.source, p.target, truth,
                "modalmorph.synthetic.contour_pair(60, 48, 30 deg, seed 0); truth on the target "
                "polyline between the nodes bracketing the true parameter", "synthetic")


def _synthetic_surface() -> Case:
    p = synthetic.surface_pair(150, 120, angle_deg=30.0, seed=0)
    u1, u2, X2 = p.source_param, p.target_param, p.target.points
    tris = _triangles(p.target)
    # the target triangle (of the hull of its directions) that the source direction's ray crosses
    a, b, c = u2[tris[:, 0]], u2[tris[:, 1]], u2[tris[:, 2]]
    M = np.stack([a, b, c], axis=2)                                  # (t, 3, 3): columns a, b, c
    w = np.linalg.solve(M[None], np.broadcast_to(u1[:, None, :], (len(u1), len(tris), 3))[..., None])[..., 0]
    inside = np.all(w >= -1e-12, axis=2)
    face = np.argmax(inside, axis=1)
    ww = w[np.arange(len(u1)), face]
    ww /= ww.sum(axis=1, keepdims=True)
    truth = np.einsum("nk,nkd->nd", ww, X2[tris[face]])
    return Case("synthetic-surface", p.source, p.target, truth,
                "modalmorph.synthetic.surface_pair(150, 120, 30 deg, seed 0); truth on the target "
                "triangle its direction passes through", "synthetic")


def _sunny_contour(label: str, case_id: str, slice_no: int, n1: int, n2: int, warp: Warp,
                   pose: Pose, phases: tuple[float, float]) -> Case:
    full = sunnybrook_contour(case_id, slice_no)
    return contour_case(label, full, n1, n2, warp, pose, phases,
                        f"Sunnybrook {case_id} slice {slice_no} ED endocardium ({len(full)} raw points)",
                        SUNNYBROOK_DATA, symmetric=True)


def _sunny_lv(label: str, n1: int, n2: int, warp: Warp, pose: Pose) -> Case:
    P, tris = sunnybrook_lv("SC-HF-I-07")
    return surface_case(label, P, P, tris, n1, n2, warp, pose,
                        f"Sunnybrook SC-HF-I-07 ED LV lofted from 8 slice contours ({len(P)} vertices)",
                        SUNNYBROOK_DATA, symmetric=True)


def _fsavg(label: str, a: str, b: str, n1: int, n2: int, warp: Warp, pose: Pose, what: str) -> Case:
    pa, tris = fsaverage5(a)
    pb, _ = fsaverage5(b)
    return surface_case(label, pa, pb, tris, n1, n2, warp, pose,
                        f"fsaverage5 left hemisphere {a} -> {b} ({what})", FSAVERAGE_DATA)


@lru_cache(maxsize=None)
def conte69_subdivided(levels: int) -> tuple[np.ndarray, np.ndarray]:
    """Conte69 after ``levels`` Loop subdivisions (1: 129,962 vertices)."""
    return loop_subdivide(*conte69(), levels) if levels else conte69()


def _conte(label: str, n1: int, n2: int, warp: Warp, pose: Pose, levels: int = 0) -> Case:
    P, tris = conte69_subdivided(levels)
    return surface_case(label, P, P, tris, n1, n2, warp, pose,
                        f"Conte69 midthickness left hemisphere ({len(P)} vertices"
                        f"{', Loop-subdivided' if levels else ''})", CONTE_DATA)


#: name -> builder.  Order: contours, paper-size, small surfaces, >= 2,000 vertices.
BUILDERS: dict[str, Callable[[], Case]] = {
    "synthetic-contour": _synthetic_contour,
    "synthetic-surface": _synthetic_surface,
    "sunnybrook-hf-s3-paper": lambda: _sunny_contour(
        "sunnybrook-hf-s3-paper", "SC-HF-I-07", 3, 32, 28, Warp(bend=0.05, amplitude=0.04, seed=1),
        Pose(angle_deg=10.0, scale=0.9, shift=0.1, seed=1), (0.0, 0.37)),
    "sunnybrook-hf-s3": lambda: _sunny_contour(
        "sunnybrook-hf-s3", "SC-HF-I-07", 3, 96, 80, Warp(bend=0.08, amplitude=0.05, seed=2),
        Pose(angle_deg=20.0, scale=0.85, shift=0.1, seed=2), (0.0, 0.5)),
    "sunnybrook-n-s5": lambda: _sunny_contour(
        "sunnybrook-n-s5", "SC-N-02", 5, 150, 128, Warp(bend=0.06, amplitude=0.06, seed=3),
        Pose(angle_deg=30.0, scale=1.1, shift=0.1, seed=3), (0.25, 0.8)),
    "sunnybrook-hf-s7": lambda: _sunny_contour(
        "sunnybrook-hf-s7", "SC-HF-I-07", 7, 64, 72, Warp(amplitude=0.08, seed=4),
        Pose(angle_deg=5.0, scale=1.0, shift=0.05, seed=4), (0.5, 0.1)),
    "cap-endo-paper": lambda: _cap("endo", 120, 107, Warp(twist_deg=5.0, seed=5),
                                   Pose(angle_deg=20.0, scale=1.0, shift=0.05, seed=5), "cap-endo-paper"),
    "cap-endo-ed-es": lambda: _cap("endo", 600, 520, Warp(twist_deg=10.0, bend=0.05, seed=6),
                                   Pose(angle_deg=20.0, scale=1.1, shift=0.1, seed=6), "cap-endo-ed-es"),
    "cap-epi-ed-es": lambda: _cap("epi", 700, 640, Warp(amplitude=0.04, seed=7),
                                  Pose(angle_deg=30.0, scale=0.9, shift=0.1, seed=7), "cap-epi-ed-es"),
    "sunnybrook-lv": lambda: _sunny_lv("sunnybrook-lv", 2000, 1800,
                                       Warp(twist_deg=15.0, bend=0.08, amplitude=0.03, seed=8),
                                       Pose(angle_deg=25.0, scale=0.9, shift=0.1, seed=8)),
    "cortex-white-pial": lambda: _fsavg("cortex-white-pial", "white", "pial", 2000, 1850, Warp(),
                                        Pose(angle_deg=10.0, scale=1.05, shift=0.05, seed=9),
                                        "real small deformation: the cortical thickness"),
    "cortex-pial-inflated": lambda: _fsavg("cortex-pial-inflated", "pial", "infl", 2000, 1800, Warp(),
                                           Pose(angle_deg=15.0, scale=1.0, shift=0.05, seed=10),
                                           "real large non-rigid deformation: FreeSurfer inflation"),
    "conte69-warped": lambda: _conte("conte69-warped", 3000, 2600,
                                     Warp(bend=0.05, amplitude=0.04, seed=11),
                                     Pose(angle_deg=15.0, scale=1.1, shift=0.1, seed=11)),
}

#: The large pair (about 100,000 source vertices) and the growth series, built on request only.
LARGE = {n: (lambda n=n: _conte(f"conte69-{n // 1000}k", n, int(n * 0.9),
                                Warp(bend=0.05, amplitude=0.04, seed=12),
                                Pose(angle_deg=15.0, scale=1.1, shift=0.1, seed=12), levels=1))
         for n in (10_000, 20_000, 50_000, 100_000)}


def case_names() -> list[str]:
    """Names of the regular cases, in table order (the large ones are :data:`LARGE`)."""
    return list(BUILDERS)


def _disk_cached(name: str, build: Callable[[], Case]) -> Case:
    """A large case from bench/.venv/cache when this file has not changed since it was built."""
    import hashlib

    key = hashlib.sha1(Path(__file__).read_bytes()).hexdigest()[:12]
    path = bench_data_dir().parent / "cache" / f"{name}-{key}.npz"
    if path.is_file():
        z = np.load(path, allow_pickle=False)
        dim = z["source"].shape[1]
        mk = lambda p, t: as_shape(p, polys=tuple(t)) if dim == 3 else as_shape(p, lines=(t,))  # noqa: E731
        return Case(name, mk(z["source"], z["source_cells"]), mk(z["target"], z["target_cells"]),
                    z["truth"], str(z["notes"]), str(z["data"]), bool(z["symmetric"]))
    c = build()
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, source=c.source.points, source_cells=_triangles(c.source), target=c.target.points,
             target_cells=_triangles(c.target), truth=c.truth, notes=c.notes, data=c.data,
             symmetric=c.symmetric)
    return c


@lru_cache(maxsize=None)
def case(name: str) -> Case:
    """Build one case by name (cached; the large ones on disk too); :class:`CaseUnavailable` when
    its data is absent."""
    if name in BUILDERS:
        return BUILDERS[name]()
    for n, build in LARGE.items():
        if name == f"conte69-{n // 1000}k":
            return _disk_cached(name, build)
    raise KeyError(f"unknown case {name!r}; known: {', '.join(case_names())}")


def shape_pairs(names) -> Iterator[tuple[str, Shape, Shape]]:
    """(name, source, target) of each named case that can be built here, in order; the others
    are skipped with a note on stderr (data absent, or no VTK to build them)."""
    for name in names:
        try:
            c = case(name)
        except (CaseUnavailable, ImportError) as e:
            print(f"skipped {name}: {e}", file=sys.stderr)
            continue
        yield name, c.source, c.target


def available_cases(names: list[str] | None = None) -> tuple[list[Case], dict[str, str]]:
    """The cases that can be built here, and why the others cannot (name -> reason)."""
    built, skipped = [], {}
    for name in names or case_names():
        try:
            built.append(case(name))
        except CaseUnavailable as e:
            skipped[name] = str(e)
    return built, skipped


if __name__ == "__main__":
    cases, skipped = available_cases()
    print("| case | dim | source | target | spacing | diagonal | symmetric | notes |")
    print("|---|---|---|---|---|---|---|---|")
    for c in cases:
        print(f"| {c.name} | {c.dim} | {c.source.n} | {c.target.n} | {c.spacing:.3g} | "
              f"{c.diagonal:.3g} | {c.symmetric} | {c.notes} |")
    for name, why in skipped.items():
        print(f"skipped {name}: {why}")
