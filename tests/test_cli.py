"""The modalmorph command: match, morph and demo write what the README promises; bad input exits 2."""
import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("vtkmodules")

import modalmorph
from modalmorph.frontends.cli import main
from modalmorph.io.vtkio import polydata_from_shape, polydata_points, read_polydata, write_polydata


@pytest.fixture()
def files(tmp_path, contour_pair):
    src, tgt = tmp_path / "src.vtp", tmp_path / "tgt.vtp"
    write_polydata(polydata_from_shape(contour_pair.source), src)
    write_polydata(polydata_from_shape(contour_pair.target), tgt)
    return src, tgt


def _point_array(pd, name):
    from vtkmodules.util.numpy_support import vtk_to_numpy
    return vtk_to_numpy(pd.GetPointData().GetArray(name))


def test_match_writes_arrays(files, tmp_path, contour_pair):
    out = tmp_path / "m.vtp"
    assert main(["match", *map(str, files), "-o", str(out), "--quiet"]) == 0
    pd = read_polydata(out)
    assert pd.GetNumberOfPoints() == contour_pair.source.n
    idx = _point_array(pd, "MatchedTarget")
    positions, confidence = _point_array(pd, "MatchedPosition"), _point_array(pd, "MatchConfidence")
    assert pd.GetPointData().GetArray("MatchAffinity") is not None
    # Refined (the default): every vertex matched, its position a point of the target's plane
    # (z of the source) near the target, its confidence in [0, 1].
    assert np.all(idx >= 0) and positions.shape == (contour_pair.source.n, 3)
    assert np.all((confidence >= 0) & (confidence <= 1))
    target = contour_pair.target.points
    gap = np.min(np.linalg.norm(positions[:, None, :2] - target[None], axis=2), axis=1)
    assert np.all(gap <= np.max(np.linalg.norm(np.diff(target, axis=0), axis=1)))
    # The paper's method alone: its matches, as before.
    paper = tmp_path / "paper.vtp"
    assert main(["match", *map(str, files), "-o", str(paper), "--quiet", "--refine", "none"]) == 0
    assert min(contour_pair.precision_recall(_point_array(read_polydata(paper), "MatchedTarget"))) > 0.9


def test_min_confidence_unmatches_below_it(files, tmp_path):
    out = tmp_path / "m.vtp"
    assert main(["match", *map(str, files), "-o", str(out), "--quiet", "--min-confidence", "1"]) == 0
    pd = read_polydata(out)
    idx, confidence = _point_array(pd, "MatchedTarget"), _point_array(pd, "MatchConfidence")
    np.testing.assert_array_equal(idx < 0, confidence < 1)


def test_morph_writes_pvd_frames_and_report(files, tmp_path, contour_pair):
    out = tmp_path / "m.pvd"
    assert main(["morph", *map(str, files), "-o", str(out), "--quiet", "--steps", "40",
                 "--damping", "0.7", "1.0", "--element", "sclaroff"]) == 0
    root = ET.parse(out).getroot()
    sets = root.findall("./Collection/DataSet")
    report = json.loads(out.with_suffix(".json").read_text())
    assert len(sets) == report["frames"]["count"]
    times = [float(s.get("timestep")) for s in sets]
    assert times == pytest.approx(report["frames"]["time"])
    last = read_polydata(tmp_path / sets[-1].get("file"))
    assert last.GetNumberOfLines() == 1
    fd = last.GetFieldData()
    assert fd.GetArray("Hausdorff").GetValue(0) == pytest.approx(report["frames"]["hausdorff_to_target"][-1])
    assert fd.GetArray("MeanDistance").GetValue(0) < 0.02
    assert fd.GetArray("TimeValue").GetValue(0) == pytest.approx(times[-1])
    for name in ("Displacement", "DistanceToTarget", "DistanceToGoal"):
        assert last.GetPointData().GetArray(name) is not None
    assert report["parameters"]["damping"] == [0.7, 1.0]
    assert {"numpy", "scipy", "vtk", "modalmorph"} <= set(report["versions"])
    assert set(report["timings_s"]) == {"model", "modes", "matching", "dynamics"}
    np.testing.assert_allclose(polydata_points(read_polydata(tmp_path / sets[0].get("file")))[:, :2],
                               contour_pair.source.points)


def test_point_list_input(tmp_path, contour_pair, files):
    src = tmp_path / "src.csv"
    np.savetxt(src, contour_pair.source.points, delimiter=",", header="x,y", comments="")
    assert main(["match", str(src), str(files[1]), "-o", str(tmp_path / "m.vtp"), "--quiet"]) == 0


@pytest.mark.parametrize("args, text", [
    (["--k", "-2"], "k must"),
    (["--nu", "0.7"], "Poisson"),
])
def test_bad_parameters_exit_2_with_one_line(files, tmp_path, args, text):
    env = dict(os.environ, PYTHONPATH=str(Path(modalmorph.__file__).parents[1]))
    proc = subprocess.run([sys.executable, "-m", "modalmorph.frontends.cli", "morph", *map(str, files), "-o",
                           str(tmp_path / "x.pvd"), "--quiet", *args], capture_output=True, text=True,
                          env=env)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and text in lines[0]
    assert not (tmp_path / "x.pvd").exists()


def test_missing_and_empty_files_exit_2(tmp_path, files):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    assert main(["match", str(tmp_path / "nope.vtp"), str(files[1]), "-o", str(tmp_path / "m.vtp"), "--quiet"]) == 2
    assert main(["match", str(empty), str(files[1]), "-o", str(tmp_path / "m.vtp"), "--quiet"]) == 2


def test_demo_writes_morph_and_pictures(tmp_path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "demo"
    assert main(["demo", "-o", str(out), "--quiet"]) == 0
    for name in ("morph.pvd", "morph.json", "matches.png", "shapes.png", "morph.gif"):
        assert (out / name).stat().st_size > 0
    from PIL import Image
    gif = Image.open(out / "morph.gif")
    assert gif.n_frames == json.loads((out / "morph.json").read_text())["frames"]["count"]
