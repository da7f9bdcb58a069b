"""VTK translation layer: vtkPolyData <-> :class:`~modalmorph.shape.Shape`, readers and writers.

Only this module and the VTK algorithm adapters import VTK; the numerical core never does.
"""
from __future__ import annotations

import codecs
import os
import re
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
from vtkmodules.util.numpy_support import numpy_to_vtk, vtk_to_numpy
from vtkmodules.vtkCommonCore import vtkDoubleArray, vtkIntArray, vtkPoints, vtkStringArray
from vtkmodules.vtkCommonMisc import vtkErrorCode
from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData

from ..errors import ModalMorphError
from ..cells import CellLocator
from ..results import Morph
from ..shape import Shape, as_shape, infer_dim
from .isolated import read_isolated
from .messages import vtk_messages
from .publish import OutputSet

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
    # A 3D contour on an oblique plane is checked with the other shape (modalmorph.plane).
    return as_shape(pts[:, :d], name=name, lines=_cells(pd.GetLines()), polys=_cells(pd.GetPolys()),
                    planar=True)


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


def points_like(template: vtkPolyData, points: np.ndarray) -> np.ndarray:
    """(n, 3) coordinates for a point array on ``template``: 2D points get the template's z (as
    :func:`polydata_like` places them), 3D points are returned as they are."""
    points = np.asarray(points, dtype=np.float64)
    return points if points.shape[1] == 3 else np.hstack([points, polydata_points(template)[:, 2:3]])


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


def morph_frame(source_pd: vtkPolyData, result: Morph, time: float, target: Shape,
                locator: CellLocator | None = None) -> vtkPolyData:
    """The morph's shape at ``time`` with the source's cells, as written by the CLI and the
    ParaView filter alike.

    Point data, in the input's length unit: ``Displacement`` (vector from the source's points),
    ``DistanceToTarget`` (to the closest point of the target's cells, see
    :mod:`modalmorph.cells`) and ``DistanceToGoal`` (to the point the vertex is pulled to: its
    match, or its neighbourhood target).  Field data: ``TimeValue`` and the frame's metrics,
    named from their keys (``mean_distance`` -> ``MeanDistance``, ``self_intersections`` ->
    ``SelfIntersections``); per-frame ones are interpolated in time like the shape (counts take
    the larger of the two frames around ``time``), so at a frame time they are that frame's.

    Parameters
    ----------
    target : Shape
        The morph's target.
    locator : CellLocator, optional
        :class:`modalmorph.cells.CellLocator` of ``target``, to share between frames.
    """
    points = result.at(time)
    locator = CellLocator(target) if locator is None else locator
    frame = polydata_like(source_pd, points)
    add_point_array(frame, "Displacement", polydata_points(frame) - polydata_points(source_pd))
    add_point_array(frame, "DistanceToTarget", locator.query(points).distance)
    add_point_array(frame, "DistanceToGoal", np.linalg.norm(points - result.targets, axis=1))
    add_field_value(frame, "TimeValue", time)
    for name, value in result.metrics.items():
        add_field_value(frame, "".join(part[:1].upper() + part[1:] for part in name.split("_")),
                        _at_time(value, time, result.times))
    return frame


def sequence_frame(source_pd: vtkPolyData, seq, time: float, locators: dict) -> vtkPolyData:
    """The frame of a keyframe sequence (:class:`modalmorph.sequence.Sequence`) at ``time``, on
    the first keyframe's cells: :func:`morph_frame` of the segment showing ``time`` (measured
    against the keyframe it moves to), plus field data ``Segment`` (its index) and ``Keyframe``
    (the keyframe index at a keyframe time, else -1).

    ``locators`` caches a :class:`CellLocator` per keyframe index between calls (a dict, filled
    here).
    """
    i = seq.segment_at(time)
    k = i + 1
    if k not in locators:
        locators[k] = CellLocator(seq.keyframes[k])
    frame = morph_frame(source_pd, seq.segments[i], time, seq.keyframes[k], locators[k])
    add_field_value(frame, "Segment", i)
    hit = np.flatnonzero(seq.keyframe_times == time)
    add_field_value(frame, "Keyframe", int(hit[0]) if len(hit) else -1)
    return frame


def _at_time(value, time: float, times: np.ndarray) -> float:
    """A metric at ``time``: per-frame floats interpolated, per-frame counts the larger of the
    two frames around it, scalars as they are."""
    if np.ndim(value) != 1 or len(value) != len(times):
        return float(value)
    value = np.asarray(value)
    if np.issubdtype(value.dtype, np.integer):
        i = int(np.clip(np.searchsorted(times, time, side="right") - 1, 0, len(times) - 1))
        exact = times[i] == time or i == len(times) - 1
        return float(value[i] if exact else max(value[i], value[i + 1]))
    return float(np.interp(time, times, value))


def read_polydata(path: str | os.PathLike) -> vtkPolyData:
    """Read a surface or contour: .vtp, .vtk, .stl, .ply, .obj, or a .csv/.txt point list.

    A point list holds one point per line, 2 or 3 numbers separated by commas or white space
    (a non-numeric first line is taken as a header; UTF-8 with or without a byte-order mark,
    UTF-16 with one, or Latin-1); it becomes a polydata of vertices.  The VTK readers run where
    a crash on a corrupt file cannot take this process down (:mod:`modalmorph.io.isolated`), and
    their messages become the one line of the error.

    Raises
    ------
    ModalMorphError
        When the file is missing, of an unknown type, unreadable, corrupt or empty.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if not path.is_file():
        raise ModalMorphError(f"{path}: no such file")
    if ext not in READABLE:
        raise ModalMorphError(f"{path}: unsupported file type {ext!r}; use one of {', '.join(READABLE)}")
    if not os.access(path, os.R_OK):
        raise ModalMorphError(f"{path}: not readable (permission denied)")
    if ext in (".csv", ".txt"):
        return polydata_from_shape(_read_point_list(path))
    if ext == ".obj" and b"\x00" in path.read_bytes():
        # VTK's OBJ reader stops at the first unreadable byte and returns the part before it.
        raise ModalMorphError(f"{path}: holds binary data, but an OBJ file is text: it is corrupt; "
                              "export it again")
    return read_isolated(lambda: _run_reader(path, ext), str(path))


def _run_reader(path: Path, ext: str):
    """Run the VTK reader of ``ext`` on ``path``: (its output, an error text or None)."""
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
    code = reader.GetErrorCode()
    return reader.GetOutput(), (_code_text(code) if code else None)


def _code_text(code: int) -> str:
    """A VTK error code in words: ``PrematureEndOfFileError`` -> ``premature end of file``."""
    if code == vtkErrorCode.OutOfDiskSpaceError:
        return "the disk is full or the file too large"
    name = vtkErrorCode.GetStringFromErrorCode(code).removesuffix("Error")
    return re.sub(r"(?<!^)([A-Z])", r" \1", name).lower() or "VTK error"



def _decoded(path: Path) -> str:
    """The text of a point list: UTF-8 (with or without a byte-order mark), UTF-16 with its
    byte-order mark, else Latin-1 (a header in a legacy encoding); binary data is refused."""
    data = path.read_bytes()
    if data.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        try:
            return data.decode("utf-16")
        except UnicodeDecodeError:
            raise ModalMorphError(f"{path}: not valid UTF-16 text; save the point list as UTF-8") from None
    if b"\x00" in data:
        raise ModalMorphError(f"{path}: holds binary data, not a text list of points; save it as "
                              "text (UTF-8), one point per line")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def _read_point_list(path: Path) -> Shape:
    text = _decoded(path).replace(",", " ").splitlines()
    rows = [line.split() for line in text if line.strip() and not line.lstrip().startswith("#")]
    if rows:
        try:
            [float(v) for v in rows[0]]
        except ValueError:
            rows = rows[1:]
    try:
        pts = np.array([[float(v) for v in r] for r in rows], dtype=np.float64)
    except ValueError as exc:
        raise ModalMorphError(f"{path}: not a list of numbers ({_short(exc)})") from None
    if pts.size == 0:
        raise ModalMorphError(f"{path} is empty: it has no points")
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise ModalMorphError(f"{path}: each line must hold 2 or 3 coordinates")
    return Shape(points=pts)


def _short(exc: Exception, limit: int = 80) -> str:
    """An exception's text on one line, at most ``limit`` characters."""
    text = " ".join(str(exc).split())
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _writer(path: Path):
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
    return Writer()


def write_vtk_file(pd: vtkPolyData, path: Path, name: Path | None = None) -> None:
    """Write ``pd`` to ``path`` with the VTK writer of its ending, VTK's messages collected.

    ``name`` is the output named in an error (the final path, when ``path`` is staged).
    """
    writer = _writer(path)
    writer.SetFileName(str(path))
    writer.SetInputData(pd)
    with vtk_messages() as messages:
        ok = writer.Write()
    code = writer.GetErrorCode()
    if not ok or code or messages.error():
        reason = _code_text(code) if code else (messages.error() or "VTK could not write it")
        raise ModalMorphError(f"{name or path}: could not write the file ({reason}); free some "
                              "space or choose another output place")


def write_polydata(pd: vtkPolyData, path: str | os.PathLike, inputs: tuple = ()) -> None:
    """Write a polydata atomically (.vtp XML binary, .vtk legacy, .stl or .ply by the ending).

    The new file replaces an old one in one rename (:class:`modalmorph.io.publish.OutputSet`);
    ``inputs`` are files it must not overwrite.
    """
    path = Path(path)
    _writer(path)
    with OutputSet([path], inputs=inputs) as out:
        write_vtk_file(pd, out.path(path.name), path)
        out.commit()


#: Names of the frame files in a collection's ``<stem>_frames/`` folder.
FRAME_FILES = r"frame_\d{4,}\.vtp"


def pvd_outputs(path: str | os.PathLike, inputs: tuple = (), extra: tuple = ()) -> OutputSet:
    """The :class:`~modalmorph.io.publish.OutputSet` of a ParaView collection: ``path`` (.pvd),
    its ``<stem>_frames/`` folder and the ``extra`` files beside it (a report), not yet open."""
    path = Path(path)
    if path.suffix.lower() != ".pvd":
        raise ModalMorphError(f"{path}: a morph is written as a .pvd collection")
    return OutputSet([path, *map(Path, extra)], folder=path.parent / f"{path.stem}_frames",
                     folder_entries=FRAME_FILES, inputs=inputs)


def stage_pvd(out: OutputSet, path: str | os.PathLike, frames: list[vtkPolyData],
              times: np.ndarray) -> list[Path]:
    """Write a collection into the open set ``out`` of :func:`pvd_outputs`; returns the frame files'
    final paths (in place once ``out`` is committed)."""
    path = Path(path)
    folder = out.folder
    names = []
    for i, frame in enumerate(frames):
        name = f"frame_{i:04d}.vtp"
        write_vtk_file(frame, out.path(f"{folder.name}/{name}"), path)
        names.append(name)
    lines = ['<?xml version="1.0"?>',
             '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
             "  <Collection>"]
    for t, name in zip(times, names):
        lines.append(f'    <DataSet timestep={quoteattr(repr(float(t)))} group="" part="0" '
                     f'file={quoteattr(folder.name + "/" + name)}/>')
    lines += ["  </Collection>", "</VTKFile>", ""]
    write_text(out.path(path.name), "\n".join(lines), path)
    return [folder / n for n in names]


def write_text(path: Path, text: str, name: Path | None = None) -> None:
    """Write ``text`` to a new file (created with the umask); an OS error names ``name``."""
    try:
        with open(path, "x", encoding="utf-8") as fh:
            fh.write(text)
    except OSError as exc:
        raise ModalMorphError(f"{name or path}: could not write the file ({exc.strerror}); free some "
                              "space or choose another output place") from None


def write_pvd(path: str | os.PathLike, frames: list[vtkPolyData], times: np.ndarray,
              inputs: tuple = ()) -> list[Path]:
    """Write a ParaView collection: ``path`` (.pvd) and one .vtp per frame in ``<stem>_frames/``.

    The whole collection is written beside the old one and switched in at once
    (:class:`~modalmorph.io.publish.OutputSet`): an error or an interruption leaves the old
    collection as it was, never a mix.
    """
    with pvd_outputs(path, inputs) as out:
        files = stage_pvd(out, path, frames, times)
        out.commit()
    return files
