"""Label images (segmentations) in: read a label map in world coordinates and extract one label's
surface (3D) or contour (one slice: 2D) as a polydata the engine can morph.

Readers (checked against files written by nibabel, SimpleITK and VTK, see ``tests/test_labels.py``):

``.nii`` ``.nii.gz``
    VTK's ``vtkNIFTIImageReader`` (correct in VTK 9.2 and 9.7): the voxel grid maps to scanner
    coordinates (RAS+) through its ``SFormMatrix`` when ``sform_code > 0``, else its
    ``QFormMatrix`` when ``qform_code > 0`` (the reader reverses the slices when qfac = -1 and
    adjusts both matrices), else pixdim scaling alone (NIfTI "method 1").
``.nrrd`` ``.nhdr`` ``.mha`` ``.mhd``
    SimpleITK.  VTK's ``vtkNrrdReader`` keeps only the lengths of NRRD's "space directions" (the
    direction is dropped, 9.2 and 9.7); ``vtkMetaImageReader`` ignores ``TransformMatrix`` in 9.2
    and reads it transposed in 9.7.  ITK reports physical points in LPS+ (it converts an RAS
    NRRD space itself).
``.vti``
    VTK's XML reader: origin, spacing and direction as stored (VTK's world coordinates).

Extraction: ``vtkSurfaceNets3D`` (VTK >= 9.3, made for label maps) else
``vtkDiscreteFlyingEdges3D``; in 2D ``vtkSurfaceNets2D`` else ``vtkDiscreteFlyingEdges2D``.
The surface is extracted in voxel-index space and mapped to world coordinates by the image's
4 x 4 index-to-world matrix, then: largest connected component, windowed-sinc smoothing (does not
shrink), decimation to a vertex target (quadric, volume-preserving; a contour by
``vtkDecimatePolylineFilter``).  Every step's parameters are in :attr:`LabelSurface.info`.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np
from vtkmodules.util.numpy_support import numpy_to_vtk, vtk_to_numpy
from vtkmodules.vtkCommonDataModel import vtkImageData, vtkPolyData
from vtkmodules.vtkCommonMath import vtkMatrix4x4
from vtkmodules.vtkCommonTransforms import vtkTransform
from vtkmodules.vtkFiltersCore import (vtkCleanPolyData, vtkDecimatePolylineFilter, vtkPolyDataConnectivityFilter,
                                       vtkPolyDataNormals, vtkQuadricDecimation, vtkStripper,
                                       vtkTriangleFilter, vtkWindowedSincPolyDataFilter)
from vtkmodules.vtkFiltersGeneral import vtkDiscreteFlyingEdges2D, vtkDiscreteFlyingEdges3D, vtkTransformFilter

from ..errors import ModalMorphError
from ..scale import DEFAULT_NODES
from ..shape import Shape
from .vtkio import shape_from_polydata

try:  # VTK >= 9.3
    from vtkmodules.vtkFiltersCore import vtkSurfaceNets3D
except ImportError:
    vtkSurfaceNets3D = None
try:  # VTK >= 9.2 has the 2D one
    from vtkmodules.vtkFiltersCore import vtkSurfaceNets2D
except ImportError:
    vtkSurfaceNets2D = None

#: File endings :func:`read_label_image` understands.
LABEL_ENDINGS = (".nii", ".nii.gz", ".nrrd", ".nhdr", ".mha", ".mhd", ".vti")
#: Extractors by name; ``auto`` takes surface nets where VTK has them.
EXTRACTORS = ("auto", "surface-nets", "flying-edges")


def is_label_image(path: str | os.PathLike) -> bool:
    """Whether ``path`` ends like a label image (:data:`LABEL_ENDINGS`)."""
    return str(path).lower().endswith(LABEL_ENDINGS)


@dataclass(frozen=True)
class LabelImage:
    """A label map on a voxel grid and where the grid lies.

    Attributes
    ----------
    labels : (nk, nj, ni) int64 array
        Label of every voxel; i (the first image axis) varies fastest, as in VTK.
    affine : (4, 4) array
        Voxel index (i, j, k, 1) to world coordinates (mm, or the file's length unit).
    space : str
        The world coordinate system: ``RAS`` (NIfTI scanner), ``LPS`` (ITK's, for NRRD and
        MetaImage), ``VTK world`` (.vti as stored), ``voxel`` (NIfTI without sform or qform).
    geometry : str
        Where the affine came from (e.g. ``sform (code 2)``).
    reader : str
        The library and class that read the file.
    path : str
        The file.
    """

    labels: np.ndarray
    affine: np.ndarray
    space: str
    geometry: str
    reader: str
    path: str = ""

    @property
    def spacing(self) -> np.ndarray:
        """Voxel size along i, j, k in the world's length unit."""
        return np.linalg.norm(self.affine[:3, :3], axis=0)

    def present(self) -> list[int]:
        """The non-zero labels in the image, ascending."""
        values = np.unique(self.labels)
        return [int(v) for v in values if v != 0]


@dataclass(frozen=True)
class LabelSurface:
    """One label's surface (or contour) in world coordinates.

    Attributes
    ----------
    polydata : vtkPolyData
        Triangles (3D) or one closed polyline (2D), world coordinates; a contour of a slice whose
        normal is not the world z axis is given in the slice's plane coordinates (see ``info``).
    shape : Shape
        The same, validated for the engine.
    info : dict
        JSON-ready: the file, reader, world space, geometry source, label, voxel spacing, and
        every extraction step's parameters and result counts.
    """

    polydata: vtkPolyData
    shape: Shape
    info: dict = field(default_factory=dict)


def _matrix(m: vtkMatrix4x4) -> np.ndarray:
    return np.array([[m.GetElement(r, c) for c in range(4)] for r in range(4)])


def _grid_affine(origin, spacing, direction: np.ndarray) -> np.ndarray:
    a = np.eye(4)
    a[:3, :3] = np.asarray(direction, dtype=np.float64).reshape(3, 3) * np.asarray(spacing, dtype=np.float64)
    a[:3, 3] = origin
    return a


def _scalars(image: vtkImageData, path: str) -> np.ndarray:
    scalars = image.GetPointData().GetScalars()
    if scalars is None:
        raise ModalMorphError(f"{path}: the image holds no voxel values")
    if scalars.GetNumberOfComponents() != 1:
        raise ModalMorphError(f"{path}: the image has {scalars.GetNumberOfComponents()} components "
                              "per voxel (a time series or a colour image); give one 3D label map")
    nx, ny, nz = image.GetDimensions()
    return vtk_to_numpy(scalars).reshape(nz, ny, nx)


def _as_labels(values: np.ndarray, path: str) -> np.ndarray:
    if values.size == 0:
        raise ModalMorphError(f"{path}: the image has no voxels")
    if np.issubdtype(values.dtype, np.integer) or values.dtype == np.bool_:
        return values.astype(np.int64)
    if not np.all(np.isfinite(values)):
        raise ModalMorphError(f"{path}: the image holds NaN or infinite values; give an integer label map")
    off = values != np.round(values)
    if np.any(off):
        raise ModalMorphError(f"{path} holds non-integer values (e.g. {float(values[off][0]):g}): it is "
                              "not a label map; give a segmentation with integer labels")
    return values.astype(np.int64)


def _read_with_vtk(reader, path: Path) -> vtkImageData:
    """Run a VTK image reader with its messages kept off the terminal; an error it reports (a
    truncated file: VTK then hands back the voxels it did not read, uninitialised) is ours."""
    from .messages import vtk_messages
    reader.SetFileName(str(path))
    with vtk_messages() as messages:
        reader.Update()
    error = messages.error()
    if error or reader.GetErrorCode():
        raise ModalMorphError(f"{path}: not a readable image ({error or 'VTK error code %d' % reader.GetErrorCode()}); "
                              "export it again")
    return reader.GetOutput()


def _read_nifti(path: Path) -> LabelImage:
    from vtkmodules.vtkIOImage import vtkNIFTIImageReader
    reader = vtkNIFTIImageReader()
    image = _read_with_vtk(reader, path)
    if image is None or image.GetNumberOfPoints() == 0:
        raise ModalMorphError(f"{path}: VTK could not read a NIfTI image from it")
    header = reader.GetNIFTIHeader()
    grid = _grid_affine(image.GetOrigin(), image.GetSpacing(), np.eye(3))
    if header.GetSFormCode() > 0:
        affine, geometry, space = _matrix(reader.GetSFormMatrix()) @ grid, f"sform (code {header.GetSFormCode()})", "RAS"
    elif header.GetQFormCode() > 0:
        affine, geometry, space = _matrix(reader.GetQFormMatrix()) @ grid, f"qform (code {header.GetQFormCode()})", "RAS"
    else:
        affine, geometry, space = grid, "pixdim only (no sform or qform)", "voxel"
    return LabelImage(_as_labels(_scalars(image, str(path)), str(path)), affine, space, geometry,
                      "VTK vtkNIFTIImageReader", str(path))


def _read_itk(path: Path) -> LabelImage:
    try:
        import SimpleITK as sitk
    except ImportError:
        raise ModalMorphError(f"{path}: NRRD and MetaImage files are read with SimpleITK (VTK's readers "
                              "drop or transpose their direction); pip install SimpleITK") from None
    try:
        image = sitk.ReadImage(str(path))
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[-1] if str(exc).strip() else "unreadable"
        raise ModalMorphError(f"{path}: SimpleITK could not read it ({first})") from None
    if image.GetNumberOfComponentsPerPixel() != 1:
        raise ModalMorphError(f"{path}: the image has {image.GetNumberOfComponentsPerPixel()} components "
                              "per voxel; give one label map")
    dim = image.GetDimension()
    if dim not in (2, 3):
        raise ModalMorphError(f"{path}: a {dim}D image; give a 2D or 3D label map")
    values = sitk.GetArrayFromImage(image)
    direction = np.eye(3)
    direction[:dim, :dim] = np.array(image.GetDirection()).reshape(dim, dim)
    spacing, origin = np.ones(3), np.zeros(3)
    spacing[:dim], origin[:dim] = image.GetSpacing(), image.GetOrigin()
    if dim == 2:
        values = values[None]
    kind = "NRRD space directions and space origin" if path.suffix.lower() in (".nrrd", ".nhdr") else \
        "MetaImage TransformMatrix, Offset, ElementSpacing"
    return LabelImage(_as_labels(values, str(path)), _grid_affine(origin, spacing, direction), "LPS",
                      kind, f"SimpleITK {sitk.Version.VersionString()}", str(path))


def image_affine(image: vtkImageData) -> np.ndarray:
    """Index (i, j, k) to world matrix of a vtkImageData: origin, spacing, direction and extent."""
    direction = _matrix3(image.GetDirectionMatrix()) if hasattr(image, "GetDirectionMatrix") else np.eye(3)
    affine = _grid_affine(image.GetOrigin(), image.GetSpacing(), direction)
    start = np.array(image.GetExtent()[::2], dtype=np.float64)
    affine[:3, 3] = affine[:3, 3] + affine[:3, :3] @ start
    return affine


def _matrix3(m) -> np.ndarray:
    return np.array([[m.GetElement(r, c) for c in range(3)] for r in range(3)])


def label_image_from_vtk(image: vtkImageData, name: str = "image") -> LabelImage:
    """A :class:`LabelImage` from a vtkImageData (its origin, spacing and direction: VTK world)."""
    if image is None or not image.IsA("vtkImageData") or image.GetNumberOfPoints() == 0:
        raise ModalMorphError(f"{name}: expected a non-empty vtkImageData")
    return LabelImage(_as_labels(_scalars(image, name), name), image_affine(image), "VTK world",
                      "origin, spacing, direction", "vtkImageData", name)


def read_label_image(path: str | os.PathLike) -> LabelImage:
    """Read a label map (:data:`LABEL_ENDINGS`) with its voxel-to-world matrix.

    Raises
    ------
    ModalMorphError
        A missing or unreadable file, an unsupported ending, several components per voxel, or
        non-integer values (an intensity image rather than a segmentation).
    """
    path = Path(path)
    if not path.is_file():
        raise ModalMorphError(f"{path}: no such file")
    name = path.name.lower()
    if name.endswith((".nii", ".nii.gz")):
        return _read_nifti(path)
    if name.endswith((".nrrd", ".nhdr", ".mha", ".mhd")):
        return _read_itk(path)
    if name.endswith(".vti"):
        from vtkmodules.vtkIOXML import vtkXMLImageDataReader
        reader = vtkXMLImageDataReader()
        image = _read_with_vtk(reader, path)
        if image is None or image.GetNumberOfPoints() == 0:
            raise ModalMorphError(f"{path}: VTK could not read an image from it")
        out = label_image_from_vtk(image, str(path))
        return LabelImage(out.labels, out.affine, out.space, out.geometry, "VTK vtkXMLImageDataReader", str(path))
    raise ModalMorphError(f"{path}: not a label image; use one of {', '.join(LABEL_ENDINGS)}")


def _pick_label(image: LabelImage, label: Optional[int]) -> int:
    present = image.present()
    listed = ", ".join(str(v) for v in present)
    if label is None:
        if not present:
            raise ModalMorphError(f"{image.path}: the image holds no non-zero label (an empty segmentation)")
        if len(present) > 1:
            raise ModalMorphError(f"{image.path} holds labels {listed}; pick one with --label (label=)")
        return present[0]
    if int(label) != label or label == 0:
        raise ModalMorphError(f"label must be a non-zero whole number, got {label!r}")
    if int(label) not in present:
        raise ModalMorphError(f"{image.path}: label {int(label)} is empty (no voxel has it); labels present: "
                              f"{listed or 'none'}")
    return int(label)


def _check_border(mask: np.ndarray, path: str, label: int) -> None:
    for axis, name in zip((2, 1, 0), "ijk"):
        if mask.shape[axis] == 1:
            continue
        ends = np.take(mask, [0, mask.shape[axis] - 1], axis=axis)
        if np.any(ends):
            raise ModalMorphError(f"{path}: label {label} touches the volume border (along image axis {name}), so "
                                  "its surface would be open; pad the image with background or crop less")


def _run(algorithm, data):
    algorithm.SetInputData(data)
    algorithm.Update()
    out = vtkPolyData()
    out.DeepCopy(algorithm.GetOutput())
    return out


def _mask_image(mask: np.ndarray) -> vtkImageData:
    image = vtkImageData()
    image.SetDimensions(mask.shape[2], mask.shape[1], mask.shape[0])
    image.GetPointData().SetScalars(numpy_to_vtk(np.ascontiguousarray(mask, dtype=np.uint8).ravel(), deep=True))
    return image


def _extractor(dim: int, extractor: str):
    if extractor not in EXTRACTORS:
        raise ModalMorphError(f"extractor must be one of {', '.join(EXTRACTORS)}, got {extractor!r}")
    nets = vtkSurfaceNets3D if dim == 3 else vtkSurfaceNets2D
    if extractor == "surface-nets" and nets is None:
        raise ModalMorphError(f"this VTK has no vtkSurfaceNets{dim}D (VTK >= 9.3); use extractor='flying-edges'")
    if extractor != "flying-edges" and nets is not None:
        f = nets()
        f.SetLabel(0, 1)
        f.SetBackgroundLabel(0)
        f.SmoothingOff()  # windowed-sinc smoothing follows, in world coordinates
        if dim == 3:
            f.SetOutputMeshTypeToTriangles()
        return f, {"filter": f.GetClassName(), "internal_smoothing": False}
    f = vtkDiscreteFlyingEdges3D() if dim == 3 else vtkDiscreteFlyingEdges2D()
    f.SetValue(0, 1)
    if dim == 3:
        f.ComputeNormalsOff()
        f.ComputeGradientsOff()
    f.ComputeScalarsOff()
    return f, {"filter": f.GetClassName(), "value": 1}


def _to_world(pd: vtkPolyData, affine: np.ndarray) -> vtkPolyData:
    m = vtkMatrix4x4()
    for r in range(4):
        for c in range(4):
            m.SetElement(r, c, float(affine[r, c]))
    t = vtkTransform()
    t.SetMatrix(m)
    f = vtkTransformFilter()
    f.SetTransform(t)
    return _run(f, pd)


def _largest(pd: vtkPolyData, keep: bool) -> tuple[vtkPolyData, dict]:
    f = vtkPolyDataConnectivityFilter()
    f.SetExtractionModeToAllRegions()
    f.SetInputData(pd)
    f.Update()
    regions = int(f.GetNumberOfExtractedRegions())
    if not keep or regions <= 1:
        return pd, {"largest_component": keep, "components": regions}
    f.SetExtractionModeToLargestRegion()
    out = _run(f, pd)
    return _run(vtkCleanPolyData(), out), {"largest_component": True, "components": regions}


def _smooth(pd: vtkPolyData, iterations: int, pass_band: float) -> tuple[vtkPolyData, dict]:
    info = {"filter": "vtkWindowedSincPolyDataFilter", "iterations": int(iterations), "pass_band": float(pass_band),
            "normalize_coordinates": True, "boundary_smoothing": False, "feature_edge_smoothing": False}
    if iterations == 0:
        return pd, dict(info, filter=None)
    f = vtkWindowedSincPolyDataFilter()
    f.SetNumberOfIterations(int(iterations))
    f.SetPassBand(float(pass_band))
    f.NormalizeCoordinatesOn()
    f.BoundarySmoothingOff()
    f.FeatureEdgeSmoothingOff()
    f.NonManifoldSmoothingOn()
    return _run(f, pd), info


def _decimate_surface(pd: vtkPolyData, target: int) -> tuple[vtkPolyData, dict]:
    n = pd.GetNumberOfPoints()
    info = {"filter": "vtkQuadricDecimation", "target_vertices": int(target), "volume_preservation": True,
            "vertices_before": int(n)}
    # Quadric decimation removes a fraction of the triangles; a closed surface has about twice as
    # many triangles as vertices, so the same fraction of vertices goes.  A second pass corrects
    # the estimate when the first leaves more than 5 % too many.
    reductions = []
    for _ in range(2):
        n = pd.GetNumberOfPoints()
        if n <= 1.05 * target:
            break
        f = vtkQuadricDecimation()
        f.SetTargetReduction(1.0 - target / n)
        f.VolumePreservationOn()
        reductions.append(round(1.0 - target / n, 6))
        pd = _run(f, pd)
    info.update(target_reduction=reductions)
    return pd, info


def _decimate_contour(pd: vtkPolyData, target: int) -> tuple[vtkPolyData, dict]:
    n = pd.GetNumberOfPoints()
    info = {"filter": "vtkDecimatePolylineFilter", "target_vertices": int(target), "vertices_before": int(n)}
    if n <= target:
        return pd, dict(info, target_reduction=[])
    f = vtkDecimatePolylineFilter()
    f.SetTargetReduction(1.0 - target / n)
    return _run(f, pd), dict(info, target_reduction=[round(1.0 - target / n, 6)])


def _plane_frame(affine: np.ndarray, flat_axis: int) -> tuple[np.ndarray, np.ndarray]:
    """Origin (3,) and orthonormal in-plane axes (2, 3) of a one-slice image's plane."""
    axes = [a for a in range(3) if a != flat_axis]
    u = affine[:3, axes[0]] / np.linalg.norm(affine[:3, axes[0]])
    v = affine[:3, axes[1]] - (affine[:3, axes[1]] @ u) * u
    return affine[:3, 3], np.vstack([u, v / np.linalg.norm(v)])


def surface_from_labels(image, label: Optional[int] = None, target_vertices: Optional[int] = None,
                        smoothing_iterations: int = 20, pass_band: float = 0.1,
                        largest_component: bool = True, extractor: str = "auto") -> LabelSurface:
    """One label's surface (a 3D label map) or contour (a one-slice map) in world coordinates.

    Parameters
    ----------
    image : path, LabelImage or vtkImageData
        A label-map file (:data:`LABEL_ENDINGS`), an image already read, or a VTK image (its
        origin, spacing and direction are honoured).
    label : int, optional
        The label to extract; by default the image's only non-zero label.
    target_vertices : int, optional
        Decimate to about this many vertices; default :data:`modalmorph.scale.DEFAULT_NODES`
        (800 in 3D, 400 in 2D), so the engine's dense path applies.
    smoothing_iterations : int
        Windowed-sinc iterations (0: no smoothing).
    pass_band : float
        Windowed-sinc pass band in (0, 2], dimensionless (lower smooths more).
    largest_component : bool
        Keep only the largest connected piece (True), or every piece.
    extractor : {'auto', 'surface-nets', 'flying-edges'}
        Surface nets where VTK has them (``auto``), or discrete flying edges.

    Raises
    ------
    ModalMorphError
        No non-zero label, several labels and no ``label``, an empty label, a label touching the
        volume border, a non-integer image, bad parameters.
    """
    if isinstance(image, LabelImage):
        img = image
    elif isinstance(image, vtkImageData):
        img = label_image_from_vtk(image)
    else:
        img = read_label_image(image)
    if not (isinstance(smoothing_iterations, (int, np.integer)) and 0 <= smoothing_iterations <= 1000):
        raise ModalMorphError(f"smoothing_iterations must be a whole number in [0, 1000], got {smoothing_iterations!r}")
    if not (isinstance(pass_band, (int, float)) and 0.0 < pass_band <= 2.0):
        raise ModalMorphError(f"pass_band must lie in (0, 2], got {pass_band!r}")
    value = _pick_label(img, label)
    mask = img.labels == value
    _check_border(mask, img.path, value)
    flat = [axis for axis, size in zip((0, 1, 2), mask.shape[::-1]) if size == 1]  # image axes i, j, k
    if len(flat) > 1:
        raise ModalMorphError(f"{img.path}: the image is one row of voxels; give a 2D slice or a 3D volume")
    dim = 2 if flat else 3
    if target_vertices is None:
        target_vertices = DEFAULT_NODES[dim]
    if not (isinstance(target_vertices, (int, np.integer)) and 10 <= target_vertices <= 10 ** 6):
        raise ModalMorphError(f"target_vertices must be a whole number in [10, 1000000], got {target_vertices!r}")
    steps: dict = {}
    if dim == 3:
        grid, affine = mask, img.affine
    else:
        # The 2D extractors work on an (i, j) grid: move the single-slice axis last.
        keep = [a for a in range(3) if a != flat[0]]
        grid = np.moveaxis(mask, 2 - flat[0], 0)
        affine = img.affine[:, keep + [flat[0], 3]]
    f, steps["extraction"] = _extractor(dim, extractor)
    pd = _run(f, _mask_image(grid))
    pd = _to_world(pd, affine)
    if dim == 2:
        pd, steps["components"] = _largest(pd, largest_component)
        stripper = vtkStripper()
        stripper.JoinContiguousSegmentsOn()
        pd = _run(stripper, pd)
        pd, steps["smoothing"] = _smooth(pd, smoothing_iterations, pass_band)
        pd, steps["decimation"] = _decimate_contour(pd, int(target_vertices))
        pd = _run(vtkCleanPolyData(), pd)
        pd, plane = _in_plane(pd, img.affine, flat[0])
        steps["plane"] = plane
    else:
        pd, steps["components"] = _largest(pd, largest_component)
        pd, steps["smoothing"] = _smooth(pd, smoothing_iterations, pass_band)
        pd, steps["decimation"] = _decimate_surface(pd, int(target_vertices))
        pd = _run(vtkTriangleFilter(), _run(vtkCleanPolyData(), pd))
        normals = vtkPolyDataNormals()
        normals.ConsistencyOn()
        normals.AutoOrientNormalsOn()
        normals.SplittingOff()
        normals.ComputeCellNormalsOff()
        pd = _run(normals, pd)
        pd.GetPointData().Initialize()
    steps["decimation"]["vertices"] = int(pd.GetNumberOfPoints())
    try:
        shape = shape_from_polydata(pd, dim, name=f"label {value} of {img.path}")
    except ModalMorphError as exc:
        raise ModalMorphError(f"{img.path}: the surface of label {value} is not usable ({exc}); try a larger "
                              "target_vertices or less smoothing") from None
    info = {"file": img.path, "reader": img.reader, "space": img.space, "geometry": img.geometry,
            "label": value, "labels_present": img.present(), "voxels": int(np.count_nonzero(mask)),
            "image_size": [int(s) for s in mask.shape[::-1]], "spacing": img.spacing.tolist(),
            "index_to_world": img.affine.tolist(), "dim": dim, "steps": steps}
    return LabelSurface(pd, shape, info)


def _in_plane(pd: vtkPolyData, affine: np.ndarray, flat_axis: int) -> tuple[vtkPolyData, dict]:
    """A contour whose slice lies in a world plane z = const keeps its world coordinates; any other
    slice is given in its plane's coordinates (origin and axes in the returned dict)."""
    origin, axes = _plane_frame(affine, flat_axis)
    normal = np.cross(axes[0], axes[1])
    if abs(abs(normal[2]) - 1.0) < 1e-9:
        return pd, {"coordinates": "world (the slice is a plane z = const)"}
    pts = vtk_to_numpy(pd.GetPoints().GetData()).astype(np.float64)
    uv = (pts - origin) @ axes.T
    out = vtkPolyData()
    out.DeepCopy(pd)
    out.GetPoints().SetData(numpy_to_vtk(np.ascontiguousarray(np.column_stack([uv, np.zeros(len(uv))])), deep=True))
    return out, {"coordinates": "slice plane: world = origin + x * u + y * v", "origin": origin.tolist(),
                 "u": axes[0].tolist(), "v": axes[1].tolist()}
