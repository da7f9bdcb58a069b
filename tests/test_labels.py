"""Label images in: real files written by nibabel, SimpleITK and VTK (anisotropic voxels, rotated
direction, two labels) give surfaces that match the analytic ellipsoid in world coordinates; the
CC0 Sunnybrook contours rasterised into a one-slice label image come back as 2D contours."""
import json
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("vtkmodules")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation
from vtkmodules.util.numpy_support import numpy_to_vtk
from vtkmodules.vtkCommonDataModel import vtkImageData
from vtkmodules.vtkFiltersCore import vtkMassProperties

import modalmorph as mm
from modalmorph.frontends.cli import main
from modalmorph.io import labels
from modalmorph.io.labels import LabelImage, read_label_image, surface_from_labels
from modalmorph.io.vtkio import read_polydata, shape_from_polydata

SUNNYBROOK = "python/modalmorph/data/sunnybrook/SC-HF-I-07/2d/slice03_{}.vtp"
SIZE = (40, 36, 24)                       # voxels along i, j, k
SPACING = np.array([1.25, 1.5, 2.5])      # mm, anisotropic
ORIGIN = np.array([-20.0, 35.0, 12.0])    # mm
ROTATION = Rotation.from_euler("zyx", [30, 20, 10], degrees=True).as_matrix()
AXES = np.array([16.0, 12.0, 10.0])       # ellipsoid semi-axes, mm
TURN = Rotation.from_euler("x", 40, degrees=True).as_matrix()


def affine(rotation=ROTATION, spacing=SPACING, origin=ORIGIN):
    a = np.eye(4)
    a[:3, :3] = rotation * spacing
    a[:3, 3] = origin
    return a


def world_grid(A, size=SIZE):
    ijk = np.stack(np.meshgrid(*[np.arange(n) for n in size], indexing="ij"), -1)
    return ijk @ A[:3, :3].T + A[:3, 3]   # (ni, nj, nk, 3)


def ellipsoid_centre(A, size=SIZE, shift=(0.0, 0.0, 0.0)):
    return A[:3, :3] @ (np.array(size) / 2.0 - 0.5 + np.asarray(shift)) + A[:3, 3]


def two_labels(A, size=SIZE):
    """(nk, nj, ni) uint8: label 1 the turned ellipsoid AXES at the volume's centre, label 2 a
    ball of radius 4 mm in a corner (separate from label 1)."""
    X = world_grid(A, size)
    c1 = ellipsoid_centre(A, size, shift=(-3, 0, 0))
    inside1 = np.sum((((X - c1) @ TURN) / AXES) ** 2, -1) <= 1.0
    c2 = A[:3, :3] @ np.array([size[0] - 5, size[1] - 5, size[2] - 3]) + A[:3, 3]
    inside2 = np.sum((X - c2) ** 2, -1) <= 4.0 ** 2
    lab = np.where(inside1, 1, np.where(inside2, 2, 0)).astype(np.uint8)
    return lab.transpose(2, 1, 0), c1


def check_ellipsoid(surface, centre, volume_tol=0.03):
    P = surface.shape.points
    assert surface.shape.dim == 3 and surface.polydata.GetNumberOfPolys() > 0
    props = vtkMassProperties()
    props.SetInputData(surface.polydata)
    props.Update()
    assert props.GetVolume() == pytest.approx(4.0 / 3.0 * np.pi * np.prod(AXES), rel=volume_tol)
    r = np.linalg.norm(((P - centre) @ TURN) / AXES, axis=1)   # 1 on the ellipsoid
    assert np.mean(np.abs(r - 1.0)) < 0.03
    assert np.max(np.abs(r - 1.0)) < 0.15
    # In world coordinates: a reader dropping the direction or origin puts the centre tens of mm off.
    assert np.linalg.norm(P.mean(axis=0) - centre) < 0.5


def write_nibabel(path, lab, A, sform=True, qform=None):
    nib = pytest.importorskip("nibabel")
    img = nib.Nifti1Image(np.ascontiguousarray(lab.transpose(2, 1, 0)), A)
    if sform:
        img.set_sform(A, code=2)
        img.set_qform(np.diag([2.0, 2.0, 2.0, 1.0]) if qform is None else qform, code=1)  # must be ignored
    else:
        img.set_sform(None, code=0)
        img.set_qform(A, code=1)
    nib.save(img, str(path))


def write_sitk(path, lab, A):
    sitk = pytest.importorskip("SimpleITK")
    img = sitk.GetImageFromArray(lab)
    spacing = np.linalg.norm(A[:3, :3], axis=0)
    img.SetSpacing(tuple(float(s) for s in spacing))
    img.SetOrigin(tuple(float(o) for o in A[:3, 3]))
    img.SetDirection(tuple(float(d) for d in (A[:3, :3] / spacing).ravel()))
    sitk.WriteImage(img, str(path))


def vtk_image(lab, A):
    img = vtkImageData()
    img.SetDimensions(lab.shape[2], lab.shape[1], lab.shape[0])
    spacing = np.linalg.norm(A[:3, :3], axis=0)
    img.SetSpacing(*spacing)
    img.SetOrigin(*A[:3, 3])
    img.SetDirectionMatrix(*(A[:3, :3] / spacing).ravel())
    arr = numpy_to_vtk(np.ascontiguousarray(lab).ravel(), deep=True)
    arr.SetName("labels")
    img.GetPointData().SetScalars(arr)
    return img


def write_vti(path, lab, A):
    from vtkmodules.vtkIOXML import vtkXMLImageDataWriter
    w = vtkXMLImageDataWriter()
    w.SetFileName(str(path))
    w.SetInputData(vtk_image(lab, A))
    assert w.Write()


def write_vtk_nifti(path, lab, A):
    from vtkmodules.vtkCommonMath import vtkMatrix4x4
    from vtkmodules.vtkIOImage import vtkNIFTIImageWriter
    img = vtk_image(lab, np.diag(np.append(SPACING, 1.0)))
    m = vtkMatrix4x4()
    scanner = A.copy()
    scanner[:3, :3] = A[:3, :3] / SPACING    # the writer's matrices act on spacing-scaled coordinates
    for r in range(4):
        for c in range(4):
            m.SetElement(r, c, scanner[r, c])
    w = vtkNIFTIImageWriter()
    w.SetFileName(str(path))
    w.SetInputData(img)
    w.SetSFormMatrix(m)
    w.SetQFormMatrix(m)
    w.Write()


WRITERS = {
    "nibabel-sform.nii.gz": lambda p, lab, A: write_nibabel(p, lab, A, sform=True),
    "nibabel-qform.nii": lambda p, lab, A: write_nibabel(p, lab, A, sform=False),
    "sitk.nrrd": write_sitk, "sitk.nhdr": write_sitk, "sitk.mha": write_sitk, "sitk.mhd": write_sitk,
    "vtk.vti": write_vti, "vtk.nii": write_vtk_nifti,
}
SPACES = {"nii": "RAS", "gz": "RAS", "nrrd": "LPS", "nhdr": "LPS", "mha": "LPS", "mhd": "LPS", "vti": "VTK world"}


@pytest.mark.parametrize("name", sorted(WRITERS))
def test_written_label_volume_gives_the_ellipsoid_in_world_coordinates(tmp_path, name):
    A = affine()
    lab, centre = two_labels(A)
    path = tmp_path / name
    WRITERS[name](path, lab, A)
    image = read_label_image(path)
    np.testing.assert_allclose(image.affine, A, atol=1e-4)
    np.testing.assert_allclose(image.spacing, SPACING, rtol=1e-5)
    assert image.present() == [1, 2]
    surface = surface_from_labels(path, label=1)
    check_ellipsoid(surface, centre)
    info = surface.info
    assert info["space"] == SPACES[name.rsplit(".", 1)[-1]]
    assert info["label"] == 1 and info["labels_present"] == [1, 2]
    if name.startswith("nibabel-sform"):
        assert info["geometry"].startswith("sform")
    if name.startswith("nibabel-qform"):
        assert info["geometry"].startswith("qform")
    steps = info["steps"]
    assert set(steps) == {"extraction", "components", "smoothing", "decimation"}
    assert steps["decimation"]["vertices"] == surface.shape.n <= 1.05 * 800
    json.dumps(info)


def test_nifti_qform_with_negative_determinant(tmp_path):
    """qfac = -1: VTK reverses the slices and its matrices; the surface must stay put."""
    A = affine()
    A[:3, 2] *= -1.0
    lab, centre = two_labels(A)
    write_nibabel(tmp_path / "flip.nii", lab, A, sform=False)
    check_ellipsoid(surface_from_labels(tmp_path / "flip.nii", label=1), centre)


@pytest.mark.parametrize("extractor", ["surface-nets", "flying-edges"])
def test_both_extractors_and_vtk_image_input(extractor):
    if extractor == "surface-nets" and labels.vtkSurfaceNets3D is None:
        pytest.skip("vtkSurfaceNets3D needs VTK >= 9.3")
    A = affine()
    lab, centre = two_labels(A)
    surface = mm.surface_from_labels(vtk_image(lab, A), label=1, extractor=extractor,
                                     target_vertices=400)
    check_ellipsoid(surface, centre)
    assert surface.shape.n <= 420
    assert surface.info["steps"]["extraction"]["filter"].startswith(
        "vtkSurfaceNets" if extractor == "surface-nets" else "vtkDiscreteFlyingEdges")


def test_second_label_and_components():
    A = affine()
    lab, _ = two_labels(A)
    ball = surface_from_labels(LabelImage(lab.astype(np.int64), A, "RAS", "test", "test", "two"), label=2,
                               target_vertices=200)
    centre = A[:3, :3] @ np.array([SIZE[0] - 5, SIZE[1] - 5, SIZE[2] - 3]) + A[:3, 3]
    assert np.linalg.norm(ball.shape.points.mean(axis=0) - centre) < 0.5
    both = np.where(lab > 0, 1, 0)
    one = LabelImage(both, A, "RAS", "test", "test", "merged")
    kept = surface_from_labels(one, target_vertices=400)
    assert kept.info["steps"]["components"] == {"largest_component": True, "components": 2}
    every = surface_from_labels(one, target_vertices=400, largest_component=False)
    assert every.info["steps"]["components"]["components"] == 2
    assert every.shape.points[:, 0].max() > kept.shape.points[:, 0].max() or \
        every.shape.points[:, 1].max() > kept.shape.points[:, 1].max()


def _image(labels, path="img"):
    return LabelImage(np.asarray(labels), affine(), "RAS", "test", "test", path)


def test_clear_errors():
    A = affine()
    lab, _ = two_labels(A)
    with pytest.raises(mm.ModalMorphError, match=r"holds labels 1, 2; pick one with --label"):
        surface_from_labels(_image(lab.astype(np.int64)))
    with pytest.raises(mm.ModalMorphError, match=r"label 3 is empty .*labels present: 1, 2"):
        surface_from_labels(_image(lab.astype(np.int64)), label=3)
    with pytest.raises(mm.ModalMorphError, match="no non-zero label"):
        surface_from_labels(_image(np.zeros((5, 6, 7), np.int64)))
    edge = np.zeros((8, 9, 10), np.int64)
    edge[2:5, 3:6, 0:4] = 1
    with pytest.raises(mm.ModalMorphError, match="touches the volume border .*axis i"):
        surface_from_labels(_image(edge))


def test_non_integer_image_is_refused(tmp_path):
    nib = pytest.importorskip("nibabel")
    rng = np.random.default_rng(0)
    nib.save(nib.Nifti1Image(rng.random((10, 10, 6)).astype(np.float32), affine()), str(tmp_path / "t1.nii"))
    with pytest.raises(mm.ModalMorphError, match="non-integer values .*not a label map"):
        read_label_image(tmp_path / "t1.nii")
    # Integer labels stored as floats (common in NIfTI) are accepted.
    lab, centre = two_labels(affine())
    nib.save(nib.Nifti1Image(lab.transpose(2, 1, 0).astype(np.float32), affine()), str(tmp_path / "f.nii"))
    assert read_label_image(tmp_path / "f.nii").present() == [1, 2]


def _inside(poly, q):
    """Even-odd rule: which of the points q (m, 2) lie inside the closed polygon poly (n, 2)."""
    out = np.zeros(len(q), bool)
    for (x1, y1), (x2, y2) in zip(poly, np.roll(poly, -1, axis=0)):
        crosses = (y1 > q[:, 1]) != (y2 > q[:, 1])
        x = x1 + (q[:, 1] - y1) * (x2 - x1) / np.where(y2 == y1, 1.0, y2 - y1)
        out ^= crosses & (q[:, 0] < x)
    return out


def _area(p):
    return 0.5 * abs(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))


def sunnybrook_slice(phase="ED", n=256):
    """The expert contour (pixel coordinates) and its rasterisation, one slice (1, n, n)."""
    P = shape_from_polydata(read_polydata(SUNNYBROOK.format(phase))).points
    yy, xx = np.mgrid[0:n, 0:n]
    lab = _inside(P, np.column_stack([xx.ravel(), yy.ravel()]).astype(float)).reshape(1, n, n)
    return P, lab.astype(np.uint8)


def check_contour(surface, truth):
    Q = surface.shape.points
    assert surface.shape.dim == 2 and len(surface.shape.lines) == 1
    loop = surface.shape.lines[0]
    assert loop[0] == loop[-1] and len(loop) == surface.shape.n + 1
    assert _area(Q[loop[:-1]]) == pytest.approx(_area(truth), rel=0.02)
    d = cKDTree(truth).query(Q)[0]
    assert np.mean(d) < 0.5 * PIXEL and np.max(d) < 1.0 * PIXEL


PIXEL = 1.37  # mm


def test_sunnybrook_contour_rasterised_and_back(tmp_path):
    """Through a one-slice NIfTI written by nibabel (slice thickness 8 mm, z = -40 mm)."""
    nib = pytest.importorskip("nibabel")
    P, lab = sunnybrook_slice()
    A = np.diag([PIXEL, PIXEL, 8.0, 1.0])
    A[:3, 3] = [10.0, -5.0, -40.0]
    nib.save(nib.Nifti1Image(lab.transpose(2, 1, 0), A), str(tmp_path / "ed.nii.gz"))
    surface = surface_from_labels(tmp_path / "ed.nii.gz")
    check_contour(surface, P * PIXEL + A[:2, 3])
    assert surface.info["dim"] == 2
    assert np.all(surface.polydata.GetPoints().GetBounds()[4:] == np.array([-40.0, -40.0]))


def test_oblique_slice_is_given_in_its_plane():
    P, lab = sunnybrook_slice()
    A = affine(spacing=np.array([PIXEL, PIXEL, 8.0]))
    surface = surface_from_labels(LabelImage(lab.astype(np.int64), A, "RAS", "test", "test", "oblique"))
    plane = surface.info["steps"]["plane"]
    assert plane["coordinates"].startswith("slice plane")
    # Back to world, the contour is the rasterised one (distances preserved in the plane).
    world = np.array(plane["origin"]) + surface.shape.points @ np.array([plane["u"], plane["v"]])
    truth = np.column_stack([P, np.zeros(len(P))]) @ A[:3, :3].T + A[:3, 3]
    d = cKDTree(truth).query(world)[0]
    assert np.mean(d) < 0.5 * PIXEL
    assert _area(surface.shape.points[surface.shape.lines[0][:-1]]) == pytest.approx(_area(P * PIXEL), rel=0.02)


def test_cli_morphs_two_label_images(tmp_path):
    """ED -> ES Sunnybrook slices as one-slice label images: the morph, with the extraction in the JSON."""
    nib = pytest.importorskip("nibabel")
    A = np.diag([PIXEL, PIXEL, 8.0, 1.0])
    for phase in ("ED", "ES"):
        nib.save(nib.Nifti1Image(sunnybrook_slice(phase)[1].transpose(2, 1, 0), A), str(tmp_path / f"{phase}.nii.gz"))
    out = tmp_path / "m.pvd"
    assert main(["morph", str(tmp_path / "ED.nii.gz"), str(tmp_path / "ES.nii.gz"), "-o", str(out), "--quiet",
                 "--target-vertices", "80", "--steps", "10"]) == 0
    report = json.loads(out.with_suffix(".json").read_text())
    src = report["inputs"]["source_labels"]
    assert src["space"] == "RAS" and src["geometry"].startswith("sform") and src["label"] == 1
    assert src["steps"]["decimation"]["target_vertices"] == 80
    assert report["inputs"]["source_points"] == src["steps"]["decimation"]["vertices"] <= 84
    assert len(ET.parse(out).getroot().findall("./Collection/DataSet")) == report["frames"]["count"]


def _phase_masks(semi_axes, size=(30, 34, 46)):
    """(nk, nj, ni) uint8 masks (label 3) of ellipsoids of the given semi-axes (voxels, scaled by
    30 / 14) about bench/bench_voxel_pose.py's centre (off the voxel centres, scaled alike):
    cardiac phases segmented on one image grid."""
    from bench_voxel_pose import CENTRE, ellipsoid
    return [ellipsoid(np.asarray(a) * 30 / 14, size, CENTRE * 30 / 14).astype(np.uint8).transpose(2, 1, 0) * 3
            for a in semi_axes]


#: Semi-axes of ED, mid-systole and ES, in units of 14 / 30 voxels (bench/bench_voxel_pose.py's
#: masks on a grid 30 / 14 times as fine).
PHASES = ((4.6, 5.3, 7.5), (4.3, 5.0, 7.2), (3.9, 4.6, 6.8))
PHASE_AFFINE = np.array([[1.3, 0, 0, -20.0], [0, 1.3, 0, -30.0], [0, 0, 2.5, 10.0], [0, 0, 0, 1.0]])


def test_decimated_label_surfaces_match_without_a_flipped_goal(tmp_path):
    """ED and mid-systole masks on one grid, extracted with the defaults (surface nets, smoothing,
    decimation to 800 vertices): a thin triangle of the decimated ED surface (area 0.16 of the
    median; longest side squared 11.6 times its area, the median triangle's 2.6) had its goal flipped across a fold of the target, and
    the shape-preserving relaxation rebuilt it flipped at every step; the umbrella Laplacian that
    follows a stalled relaxation evens it out (foldfree.unfolded_on_surface)."""
    from modalmorph.dynamics.quality import flipped_triangles
    shapes = []
    for name, lab in zip(("ed", "mid"), _phase_masks(PHASES[:2])):
        write_vti(tmp_path / f"{name}.vti", lab, PHASE_AFFINE)
        shapes.append(surface_from_labels(tmp_path / f"{name}.vti").shape)
    S, T = shapes
    assert S.n > 800 and T.n > 800
    m = mm.match(S, T)
    assert flipped_triangles(m.positions, S.points, S.triangles()) == 0


def test_cli_sequence_through_label_images(tmp_path):
    """``modalmorph sequence`` takes one label image per phase (ED, mid-systole, ES, periodic):
    the collection passes through every keyframe, and each extraction is in the report."""
    paths = []
    for name, lab in zip(("ed", "mid", "es"), _phase_masks(PHASES)):
        paths.append(tmp_path / f"{name}.vti")
        write_vti(paths[-1], lab, PHASE_AFFINE)
    out = tmp_path / "cycle.pvd"
    assert main(["sequence", *map(str, paths), "--periodic", "-o", str(out), "--quiet",
                 "--target-vertices", "120", "--frames-per-segment", "4"]) == 0
    report = json.loads(out.with_suffix(".json").read_text())
    assert report["keyframe_times"] == [0.0, 1.0, 2.0, 3.0]
    assert max(report["keyframe_mean_distance"]) <= 0.01
    extracted = report["inputs"]["keyframe_labels"]
    assert [e["label"] for e in extracted] == [3, 3, 3]
    assert all(e["steps"]["decimation"]["target_vertices"] == 120 for e in extracted)
    assert len(ET.parse(out).getroot().findall("./Collection/DataSet")) == 13


def test_cli_label_errors_exit_2(tmp_path, capsys):
    nib = pytest.importorskip("nibabel")
    lab, _ = two_labels(affine())
    nib.save(nib.Nifti1Image(lab.transpose(2, 1, 0), affine()), str(tmp_path / "two.nii.gz"))
    assert main(["morph", str(tmp_path / "two.nii.gz"), str(tmp_path / "two.nii.gz"), "-o",
                 str(tmp_path / "m.pvd"), "--quiet"]) == 2
    assert "holds labels 1, 2; pick one with --label" in capsys.readouterr().err
    write_sitk(tmp_path / "two.nrrd", lab, affine())
    assert main(["match", str(tmp_path / "two.nii.gz"), str(tmp_path / "two.nrrd"), "-o",
                 str(tmp_path / "m.vtp"), "--quiet", "--label", "1"]) == 2
    assert "different world spaces (LPS and RAS)" in capsys.readouterr().err
