"""VTK translation layer: vtkPolyData <-> :class:`~modalmorph.shape.Shape`, readers and writers.

Only this module and the VTK algorithm adapters import VTK; the numerical core never does.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
from vtkmodules.util.numpy_support import numpy_to_vtk, vtk_to_numpy
from vtkmodules.vtkCommonCore import vtkDoubleArray, vtkIntArray, vtkPoints, vtkStringArray
from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData

from ..errors import ModalMorphError
from ..geometry import nearest_distances, point_tree
from ..results import Morph
from ..shape import Shape, as_shape, infer_dim

#: File endings :func:`read_polydata` understands.
READABLE = (".vtp", ".vtk", ".stl", ".ply", ".obj", ".csv", ".txt")


def _cells(cell_array: vtkCellArray) -> tuple:
    if cell_array is None or cell_array.GetNumberOfCells() == 0:
        return ()
    offsets = vtk_to_numpy(cell_array.GetOffsetsArray()).astype(np.int64)
    conn = vtk_to_numpy(cell_array.GetConnectivityArray()).astype(np.int64)
    return tuple(conn[offsets[i]:offsets[i + 1]] for i in range(len(offsets) - 1))


def polydata_points(pd: vtkPolyData) -> np.ndarray:
    """The points of a polydata as an (n, 3) float64 array (empty (0, 3) when it has none)."""
    if pd is None or pd.GetPoints() is None or pd.GetNumberOfPoints() == 0:
        return np.zeros((0, 3))
    return np.array(vtk_to_numpy(pd.GetPoints().GetData()), dtype=np.float64).reshape(-1, 3)


def shape_from_polydata(pd: vtkPolyData, dim: int | None = None, name: str = "shape") -> Shape:
    """Validated :class:`Shape` from a polydata: 2D when its z is constant (or ``dim=2``).

    Raises
    ------
    ModalMorphError
        On an empty input, NaN points, duplicates, degenerate geometry (see :func:`as_shape`), or a
        polydata holding triangle strips (run vtkTriangleFilter first).
    """
    if pd is None or not pd.IsA("vtkPolyData"):
        raise ModalMorphError(f"{name}: expected a vtkPolyData")
    pts = polydata_points(pd)
    if pts.shape[0] == 0:
        raise ModalMorphError(f"{name} is empty: it has no points")
    if pd.GetNumberOfStrips() > 0:
        raise ModalMorphError(f"{name} holds triangle strips; apply vtkTriangleFilter (ParaView: "
                              "Triangulate) first")
    d = infer_dim(pts, dim)
    return as_shape(pts[:, :d], name=name, lines=_cells(pd.GetLines()), polys=_cells(pd.GetPolys()))


def polydata_like(template: vtkPolyData, points: np.ndarray) -> vtkPolyData:
    """A copy of ``template``'s cells with new point coordinates.

    2D points get the template's own z per point, so a contour stays in its plane.
    The template's point and cell data are not copied: they describe the template's geometry.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.shape[1] == 2:
        z = polydata_points(template)[:, 2:3]
        points = np.hstack([points, z])
    out = vtkPolyData()
    out.CopyStructure(template)
    vpts = vtkPoints()
    vpts.SetData(numpy_to_vtk(np.ascontiguousarray(points), deep=True))
    out.SetPoints(vpts)
    return out


def polydata_from_shape(shape: Shape) -> vtkPolyData:
    """A polydata holding a Shape's points (z = 0 in 2D), polylines and polygons."""
    pts = shape.points if shape.dim == 3 else np.hstack([shape.points, np.zeros((shape.n, 1))])
    pd = vtkPolyData()
    vpts = vtkPoints()
    vpts.SetData(numpy_to_vtk(np.ascontiguousarray(pts), deep=True))
    pd.SetPoints(vpts)
    for cells, setter in ((shape.lines, pd.SetLines), (shape.polys, pd.SetPolys)):
        if cells:
            ca = vtkCellArray()
            for c in cells:
                ca.InsertNextCell(len(c), [int(v) for v in c])
            setter(ca)
    if not shape.lines and not shape.polys:
        verts = vtkCellArray()
        for i in range(shape.n):
            verts.InsertNextCell(1, [i])
        pd.SetVerts(verts)
    return pd


def add_point_array(pd: vtkPolyData, name: str, values: np.ndarray) -> None:
    """Attach a numpy array (n,) or (n, k) as point data ``name`` (int arrays stay int)."""
    values = np.ascontiguousarray(values)
    if np.issubdtype(values.dtype, np.integer):
        arr = numpy_to_vtk(values.astype(np.int32), deep=True, array_type=vtkIntArray().GetDataType())
    else:
        arr = numpy_to_vtk(values.astype(np.float64), deep=True)
    arr.SetName(name)
    pd.GetPointData().AddArray(arr)


def add_field_value(pd: vtkPolyData, name: str, value) -> None:
    """Attach a scalar (number or string) as a one-tuple field-data array ``name``."""
    if isinstance(value, str):
        arr = vtkStringArray()
        arr.SetName(name)
        arr.InsertNextValue(value)
    else:
        arr = vtkDoubleArray()
        arr.SetName(name)
        arr.InsertNextValue(float(value))
    pd.GetFieldData().AddArray(arr)


def morph_frame(source_pd: vtkPolyData, result: Morph, time: float, target_points: np.ndarray,
                target_tree=None) -> vtkPolyData:
    """The morph's shape at ``time`` with the source's cells, as written by the CLI and the
    ParaView filter alike.

    Point data, in the input's length unit: ``Displacement`` (vector from the source's points),
    ``DistanceToTarget`` (to the nearest target point) and ``DistanceToGoal`` (to the point the
    vertex is pulled to: its match, or its neighbourhood target).  Field data: ``TimeValue`` and
    the frame's metrics, named from their keys (``mean_distance`` -> ``MeanDistance``); per-frame
    ones are interpolated in time like the shape, so at a frame time they are that frame's.

    Parameters
    ----------
    target_tree : cKDTree, optional
        :func:`modalmorph.geometry.point_tree` of ``target_points``, to share between frames.
    """
    points = result.at(time)
    tree = point_tree(target_points) if target_tree is None else target_tree
    frame = polydata_like(source_pd, points)
    add_point_array(frame, "Displacement", polydata_points(frame) - polydata_points(source_pd))
    add_point_array(frame, "DistanceToTarget", nearest_distances(points, target_points, tree))
    add_point_array(frame, "DistanceToGoal", np.linalg.norm(points - result.targets, axis=1))
    add_field_value(frame, "TimeValue", time)
    for name, value in result.metrics.items():
        if np.ndim(value) == 1 and len(value) == len(result.times):
            value = np.interp(time, result.times, value)
        add_field_value(frame, "".join(part[:1].upper() + part[1:] for part in name.split("_")),
                        float(value))
    return frame


def read_polydata(path: str | os.PathLike) -> vtkPolyData:
    """Read a surface or contour: .vtp, .vtk, .stl, .ply, .obj, or a .csv/.txt point list.

    A point list holds one point per line, 2 or 3 numbers separated by commas or white space
    (a non-numeric first line is taken as a header); it becomes a polydata of vertices.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if not path.is_file():
        raise ModalMorphError(f"{path}: no such file")
    if ext not in READABLE:
        raise ModalMorphError(f"{path}: unsupported file type {ext!r}; use one of {', '.join(READABLE)}")
    if ext in (".csv", ".txt"):
        return polydata_from_shape(_read_point_list(path))
    if ext == ".vtp":
        from vtkmodules.vtkIOXML import vtkXMLPolyDataReader as Reader
    elif ext == ".vtk":
        from vtkmodules.vtkIOLegacy import vtkPolyDataReader as Reader
    elif ext == ".stl":
        from vtkmodules.vtkIOGeometry import vtkSTLReader as Reader
    elif ext == ".obj":
        from vtkmodules.vtkIOGeometry import vtkOBJReader as Reader
    else:
        from vtkmodules.vtkIOPLY import vtkPLYReader as Reader
    reader = Reader()
    reader.SetFileName(str(path))
    reader.Update()
    out = reader.GetOutput()
    if out is None or not out.IsA("vtkPolyData") or out.GetNumberOfPoints() == 0:
        raise ModalMorphError(f"{path}: could not read a non-empty polydata from it")
    return out


def _read_point_list(path: Path) -> Shape:
    text = path.read_text().replace(",", " ").splitlines()
    rows = [line.split() for line in text if line.strip() and not line.lstrip().startswith("#")]
    if rows:
        try:
            [float(v) for v in rows[0]]
        except ValueError:
            rows = rows[1:]
    try:
        pts = np.array([[float(v) for v in r] for r in rows], dtype=np.float64)
    except ValueError as exc:
        raise ModalMorphError(f"{path}: not a list of numbers ({exc})") from None
    if pts.size == 0:
        raise ModalMorphError(f"{path} is empty: it has no points")
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise ModalMorphError(f"{path}: each line must hold 2 or 3 coordinates")
    return Shape(points=pts)


def write_polydata(pd: vtkPolyData, path: str | os.PathLike) -> None:
    """Write a polydata atomically (.vtp XML binary, .vtk legacy, .stl or .ply by the ending)."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext == ".vtp":
        from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter as Writer
    elif ext == ".vtk":
        from vtkmodules.vtkIOLegacy import vtkPolyDataWriter as Writer
    elif ext == ".stl":
        from vtkmodules.vtkIOGeometry import vtkSTLWriter as Writer
    elif ext == ".ply":
        from vtkmodules.vtkIOPLY import vtkPLYWriter as Writer
    else:
        raise ModalMorphError(f"{path}: cannot write {ext!r}; use .vtp, .vtk, .stl or .ply")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=ext, dir=path.parent)
    os.close(fd)
    try:
        writer = Writer()
        writer.SetFileName(tmp)
        writer.SetInputData(pd)
        if not writer.Write():
            raise ModalMorphError(f"{path}: VTK could not write the file")
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_pvd(path: str | os.PathLike, frames: list[vtkPolyData], times: np.ndarray) -> list[Path]:
    """Write a ParaView collection: ``path`` (.pvd) and one .vtp per frame in ``<stem>_frames/``.

    The frames are written to a temporary folder first, so an error leaves no partial collection.
    """
    path = Path(path)
    if path.suffix.lower() != ".pvd":
        raise ModalMorphError(f"{path}: a morph is written as a .pvd collection")
    folder = path.parent / f"{path.stem}_frames"
    path.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{path.stem}_", dir=path.parent))
    try:
        names = []
        for i, frame in enumerate(frames):
            name = f"frame_{i:04d}.vtp"
            write_polydata(frame, staging / name)
            names.append(name)
        lines = ['<?xml version="1.0"?>',
                 '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
                 "  <Collection>"]
        for t, name in zip(times, names):
            lines.append(f'    <DataSet timestep={quoteattr(repr(float(t)))} group="" part="0" '
                         f'file={quoteattr(folder.name + "/" + name)}/>')
        lines += ["  </Collection>", "</VTKFile>", ""]
        (staging / "collection.pvd").write_text("\n".join(lines))
        if folder.exists():
            for old in folder.glob("frame_*.vtp"):
                old.unlink()
            folder.rmdir()
        (staging / "collection.pvd").replace(path)
        staging.rename(folder)
    finally:
        if staging.exists():
            for f in staging.iterdir():
                f.unlink()
            staging.rmdir()
    return [folder / n for n in names]
