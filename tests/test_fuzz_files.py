"""Fuzz of the input files and the command line: a corrupt file or a bad flag is exit code 2 and
one line on stderr, never a crash, a traceback or a lost point (issue 12, classes 1, 3, 5, 6)."""
import codecs
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

pytest.importorskip("vtkmodules")

import modalmorph as mm  # noqa: E402
from modalmorph import synthetic  # noqa: E402
from modalmorph.frontends.cli import main  # noqa: E402
from modalmorph.io.vtkio import polydata_from_shape, polydata_points, read_polydata, write_polydata  # noqa: E402

FUZZ = settings(max_examples=40, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
SURFACE = synthetic.surface_pair(seed=1)
CONTOUR = synthetic.contour_pair(seed=1)
FORMATS = (".vtp", ".vtk", ".stl", ".ply", ".obj")


def cli(*args, env=None, timeout=120, **kwargs):
    """The command in a fresh interpreter, as a user runs it."""
    env = dict(os.environ if env is None else env, PYTHONPATH=str(Path(mm.__file__).parents[1]))
    return subprocess.run([sys.executable, "-m", "modalmorph.frontends.cli", *map(str, args)],
                          capture_output=True, text=True, env=env, timeout=timeout, **kwargs)


def assert_one_line_exit_2(proc, *words):
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    assert len(lines) == 1 and lines[0].startswith("modalmorph: error: "), proc.stderr[-2000:]
    for w in words:
        assert w in lines[0], lines[0]


@pytest.fixture(scope="module")
def good_files(tmp_path_factory):
    """A valid file of every format (the surface pair's source) and the target as .vtp."""
    folder = tmp_path_factory.mktemp("good")
    files = {}
    for ext in FORMATS:
        path = folder / f"source{ext}"
        if ext == ".obj":  # VTK has no polydata OBJ writer: write the text format by hand
            pts, tris = SURFACE.source.points, SURFACE.source.triangles()
            path.write_text("".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in pts.tolist())
                            + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in tris))
        else:
            write_polydata(polydata_from_shape(SURFACE.source), path)
        files[ext] = path.read_bytes()
    target = folder / "target.vtp"
    write_polydata(polydata_from_shape(SURFACE.target), target)
    return files, target


@st.composite
def corruptions(draw, files):
    """A valid file of some format, truncated, overwritten in places, or with bytes inserted."""
    ext = draw(st.sampled_from(FORMATS))
    data = bytearray(files[ext])
    kind = draw(st.sampled_from(["truncate", "overwrite", "insert"]))
    at = draw(st.integers(0, len(data) - 1))
    if kind == "truncate":
        data = data[:at]
    elif kind == "overwrite":
        chunk = draw(st.binary(min_size=1, max_size=16))
        data[at:at + len(chunk)] = chunk
    else:
        data[at:at] = draw(st.binary(min_size=1, max_size=16))
    return ext, bytes(data)


def test_truncated_binary_ply_is_an_error_not_a_crash(good_files, tmp_path):
    files, target = good_files
    bad = tmp_path / "truncated.ply"
    bad.write_bytes(files[".ply"][:len(files[".ply"]) // 2])
    proc = cli("match", bad, target, "-o", tmp_path / "m.vtp", "--quiet")
    assert_one_line_exit_2(proc, "truncated.ply", "corrupt")
    assert not (tmp_path / "m.vtp").exists()


@pytest.mark.parametrize("ext", [".vtp", ".stl", ".obj", ".vtk"])
def test_corrupt_file_is_one_line_without_vtk_log(good_files, tmp_path, ext):
    files, target = good_files
    bad = tmp_path / f"corrupt{ext}"
    bad.write_bytes(files[ext][:len(files[ext]) // 3] + b"\x00garbage\xff" * 3)
    proc = cli("match", bad, target, "-o", tmp_path / "m.vtp", "--quiet")
    assert_one_line_exit_2(proc, f"corrupt{ext}")
    assert "\x1b[" not in proc.stderr and "vtkExecutive" not in proc.stderr


@FUZZ
@given(data=st.data())
def test_any_corrupted_file_is_a_polydata_or_one_error(good_files, tmp_path, capfd, data):
    """In-process: the reader may not take the test process down, print VTK's log, or raise
    anything but a ModalMorphError."""
    files, _ = good_files
    ext, content = data.draw(corruptions(files))
    path = tmp_path / f"fuzzed{ext}"
    path.write_bytes(content)
    capfd.readouterr()
    try:
        pd = read_polydata(path)
    except mm.ModalMorphError as exc:
        assert "\n" not in str(exc) and str(path) in str(exc)
    else:
        assert pd.GetNumberOfPoints() > 0
    out, err = capfd.readouterr()
    assert out == "" and err == "", (out, err)


# --- point lists --------------------------------------------------------------------------------

_ENCODINGS = {
    "utf-8": lambda t: t.encode("utf-8"),
    "utf-8 with BOM": lambda t: codecs.BOM_UTF8 + t.encode("utf-8"),
    "utf-16": lambda t: t.encode("utf-16"),
    "utf-16-be with BOM": lambda t: codecs.BOM_UTF16_BE + t.encode("utf-16-be"),
    "latin-1": lambda t: t.encode("latin-1"),
}


@FUZZ
@given(st.sampled_from(sorted(_ENCODINGS)), st.sampled_from(["", "x,y\n", "# mesures\n", "länge,höhe\n"]),
       st.sampled_from([",", " ", "\t", ", "]), st.sampled_from(["\n", "\r\n"]))
def test_point_lists_in_any_common_encoding_keep_every_point(tmp_path_factory, encoding, header,
                                                              separator, newline):
    pts = CONTOUR.source.points
    text = header.replace("\n", newline) + "".join(
        f"{float(x)!r}{separator}{float(y)!r}{newline}" for x, y in pts)
    path = tmp_path_factory.mktemp("csv") / "points.csv"
    path.write_bytes(_ENCODINGS[encoding](text))
    got = polydata_points(read_polydata(path))[:, :2]
    np.testing.assert_array_equal(got, pts)


@pytest.mark.parametrize("content, words", [
    (b"1,2\n3,4\n\x00\x01\x02\xff\xfe binary", "binary"),
    (bytes(range(256)) * 4, "binary"),
    ("x,y\n1,2\nabc,def\n".encode(), "not a list of numbers"),
])
def test_unreadable_point_lists_exit_2(tmp_path, content, words):
    bad = tmp_path / "bad.csv"
    bad.write_bytes(content)
    good = tmp_path / "good.csv"
    np.savetxt(good, CONTOUR.target.points, delimiter=",")
    assert_one_line_exit_2(cli("match", bad, good, "-o", tmp_path / "m.vtp", "--quiet"), words)


def test_extreme_coordinates_exit_2(tmp_path):
    src, tgt = tmp_path / "s.csv", tmp_path / "t.csv"
    np.savetxt(src, CONTOUR.source.points * 1e300, delimiter=",")
    np.savetxt(tgt, CONTOUR.target.points * 1e300, delimiter=",")
    assert_one_line_exit_2(cli("morph", src, tgt, "-o", tmp_path / "m.pvd", "--quiet"), "unit")


# --- flags ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("args, words", [
    (["--material", "wood"], "--material"),
    (["--element", "beam"], "--element"),
    (["--dim", "4"], "--dim"),
    (["--steps", "1.5"], "--steps"),
    (["--damping", "0.7"], "--damping"),
    (["--no-such-flag"], "unrecognized"),
])
def test_bad_flags_are_one_line_exit_2(tmp_path, args, words):
    proc = cli("morph", "a.vtp", "b.vtp", "-o", tmp_path / "m.pvd", *args)
    assert_one_line_exit_2(proc, words)


@FUZZ
@given(st.lists(st.sampled_from(["--k", "--dt", "--steps", "--tol", "--nodes", "--sigma", "--dim",
                                 "--element", "--scale", "1.5", "-3", "nan", "inf", "1e400", "x", "2",
                                 "--damping", "--quiet", "-o"]), max_size=6))
def test_any_flags_are_one_line_exit_2_or_run(tmp_path, capsys, argv):
    """In-process over random flag soups: argparse's usage errors are one line too."""
    code = main(["match", "nope.vtp", "nope2.vtp", "-o", str(tmp_path / "m.vtp"), *argv])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and "modalmorph: error:" in err and "usage:" not in err


@pytest.mark.parametrize("name", ["labels.nii", "labels.nii.gz"])
@pytest.mark.parametrize("keep", [0.5, 0.1])
def test_truncated_label_image_is_one_error_not_garbage_labels(tmp_path, capfd, name, keep):
    """VTK's NIfTI reader hands back the voxels it could not read, uninitialised, and logs a
    dozen lines: both become one error."""
    from vtkmodules.vtkIOImage import vtkNIFTIImageWriter
    from vtkmodules.util.numpy_support import numpy_to_vtk
    from vtkmodules.vtkCommonDataModel import vtkImageData
    from modalmorph.io.labels import read_label_image
    vol = np.zeros((24, 24, 24), np.uint8)
    vol[6:18, 6:18, 6:18] = 1
    image = vtkImageData()
    image.SetDimensions(vol.shape)
    image.GetPointData().SetScalars(numpy_to_vtk(vol.ravel(order="F"), deep=True))
    good = tmp_path / name
    writer = vtkNIFTIImageWriter()
    writer.SetFileName(str(good))
    writer.SetInputData(image)
    writer.Write()
    assert set(np.unique(read_label_image(good).labels)) == {0, 1}
    bad = tmp_path / f"cut_{name}"
    data = good.read_bytes()
    bad.write_bytes(data[:max(1, int(len(data) * keep))])
    capfd.readouterr()
    with pytest.raises(mm.ModalMorphError) as exc:
        read_label_image(bad)
    assert "\n" not in str(exc.value)
    assert capfd.readouterr() == ("", "")
