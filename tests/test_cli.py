"""The modalmorph command: match, morph and demo write what the README promises; bad input exits 2."""
import io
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
    assert set(report["timings_s"]) == {"model", "modes", "matching", "dynamics", "metrics"}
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


def test_python_dash_m_modalmorph_is_the_command_line_tool(files, tmp_path):
    """``python -m modalmorph`` runs the same tool as the ``modalmorph`` script: its usage line,
    and a match written from it."""
    env = dict(os.environ, PYTHONPATH=str(Path(modalmorph.__file__).parents[1]))
    usage = subprocess.run([sys.executable, "-m", "modalmorph", "--help"], capture_output=True,
                           text=True, env=env)
    assert usage.returncode == 0 and usage.stdout.startswith("usage: modalmorph ")
    out = tmp_path / "m.vtp"
    proc = subprocess.run([sys.executable, "-m", "modalmorph", "match", *map(str, files), "-o",
                           str(out), "--quiet"], capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr
    assert out.stat().st_size > 0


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
    # The embedded cycle ED -> ES -> ED (CC0 Sunnybrook): one collection through both phases.
    cycle = json.loads((out / "cycle.json").read_text())
    assert cycle["keyframe_times"] == [0.0, 1.0, 2.0]
    assert max(cycle["keyframe_mean_distance"]) <= 0.01
    assert len(ET.parse(out / "cycle.pvd").getroot().findall("./Collection/DataSet")) == cycle["frames"]["count"]
    assert Image.open(out / "cycle.gif").n_frames == cycle["frames"]["count"]


def test_frames_carry_every_quality_measure(files, tmp_path):
    out = tmp_path / "q.pvd"
    assert main(["morph", *map(str, files), "-o", str(out), "--quiet"]) == 0
    report = json.loads(out.with_suffix(".json").read_text())["frames"]
    sets = ET.parse(out).getroot().findall("./Collection/DataSet")
    for i in (0, len(sets) // 2, len(sets) - 1):
        fd = read_polydata(tmp_path / sets[i].get("file")).GetFieldData()
        for name, key in (("Excursion", "excursion"), ("Overshoot", "overshoot"),
                          ("SelfIntersections", "self_intersections"),
                          ("FlippedTriangles", "flipped_triangles")):
            assert fd.GetArray(name).GetValue(0) == pytest.approx(report[key][i])
        assert fd.GetArray("Folds").GetValue(0) == report["folds"]


def test_fold_warnings_are_one_stderr_line(files, tmp_path, capsys, monkeypatch):
    from modalmorph.dynamics.quality import warn_folds
    from modalmorph.frontends import commands

    def folding(*args, **kwargs):
        warn_folds({"folds": 3, "self_intersections": np.array([0, 2, 5]),
                    "flipped_triangles": np.zeros(3, dtype=int)})

    monkeypatch.setattr(commands, "run_morph", folding)
    assert main(["morph", *map(str, files), "-o", str(tmp_path / "w.pvd"), "--quiet"]) == 0
    err = [line for line in capsys.readouterr().err.splitlines() if line]
    assert err == ["modalmorph: warning: 3 frames fold in the morph (up to 5 self-intersections); "
                   "see metrics['self_intersections'] and metrics['flipped_triangles']"]


def test_sequence_writes_one_collection_through_the_keyframes(tmp_path):
    from modalmorph import synthetic
    from modalmorph.cells import closest_points
    from modalmorph.io.vtkio import shape_from_polydata
    a, b = synthetic.contour_pair(50, 40, seed=1), synthetic.contour_pair(50, 44, seed=3, angle_deg=5.0)
    keys = [a.source, a.target, b.target]
    paths = []
    for i, k in enumerate(keys):
        paths.append(tmp_path / f"k{i}.vtp")
        write_polydata(polydata_from_shape(k), paths[-1])
    out = tmp_path / "seq.pvd"
    assert main(["sequence", *map(str, paths), "-o", str(out), "--periodic", "--frames-per-segment", "4",
                 "--quiet"]) == 0
    report = json.loads(out.with_suffix(".json").read_text())
    sets = ET.parse(out).getroot().findall("./Collection/DataSet")
    times = [float(s.get("timestep")) for s in sets]
    assert len(sets) == report["frames"]["count"] == 13
    assert report["keyframe_times"] == [0.0, 1.0, 2.0, 3.0]
    assert len(report["segments"]) == 3
    for i, t in enumerate(report["keyframe_times"]):
        frame = read_polydata(tmp_path / sets[times.index(t)].get("file"))
        assert frame.GetNumberOfPoints() == keys[0].n and frame.GetNumberOfLines() == 1
        assert frame.GetFieldData().GetArray("Keyframe").GetValue(0) == i
        key = keys[i % 3]
        pts = polydata_points(frame)[:, :2]
        diag = np.linalg.norm(np.ptp(key.points, axis=0))
        assert closest_points(key, pts).distance.mean() <= 0.01 * diag
    mid = read_polydata(tmp_path / sets[6].get("file")).GetFieldData()          # time 1.5
    assert mid.GetArray("Segment").GetValue(0) == 1 and mid.GetArray("Keyframe").GetValue(0) == -1
    end = read_polydata(tmp_path / sets[8].get("file")).GetFieldData()          # time 2: ends segment 1
    assert end.GetArray("Segment").GetValue(0) == 1 and end.GetArray("Keyframe").GetValue(0) == 2
    assert shape_from_polydata(read_polydata(tmp_path / sets[2].get("file"))).n == keys[0].n


class _Stream(io.StringIO):
    """A text stream that says whether it is a terminal."""

    def __init__(self, tty: bool) -> None:
        super().__init__()
        self.tty = tty

    def isatty(self) -> bool:
        return self.tty


def test_progress_in_a_log_is_one_plain_line_per_stage():
    from modalmorph.frontends.cli import ProgressBar
    log = _Stream(tty=False)
    bar = ProgressBar(stream=log)
    for fraction, stage in ((0.0, "source modes"), (0.2, "source modes"), (0.5, "matching"), (1.0, "done")):
        bar(fraction, stage)
    bar.end_line()
    assert log.getvalue() == ("modalmorph:   0% source modes\nmodalmorph:  50% matching\n"
                              "modalmorph: 100% done\n")


def test_progress_on_a_terminal_is_redrawn_in_place_and_its_line_ended_before_an_error():
    from modalmorph.frontends.cli import ProgressBar
    term = _Stream(tty=True)
    bar = ProgressBar(stream=term, width=4)
    bar(0.5, "matching")
    assert term.getvalue() == "\r[##  ]  50% matching            "
    bar.end_line()
    bar.end_line()                                       # only one line end
    assert term.getvalue().endswith("matching            \n")
    bar(1.0, "done")
    assert term.getvalue().endswith("\r[####] 100% done                \n")
    assert ProgressBar(quiet=True, stream=term)(0.5, "x") is None and term.getvalue().count("\n") == 2


def test_a_failed_command_in_a_log_prints_its_stages_and_one_error_line(tmp_path, files):
    env = dict(os.environ, PYTHONPATH=str(Path(modalmorph.__file__).parents[1]))
    proc = subprocess.run([sys.executable, "-m", "modalmorph.frontends.cli", "morph", *map(str, files), "-o",
                           str(tmp_path / "x.pvd"), "--k", "-2"], capture_output=True, text=True, env=env)
    assert proc.returncode == 2
    assert "\r" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert lines[-1].startswith("modalmorph: error: ") and "k must" in lines[-1]
    assert all(line.startswith("modalmorph: ") for line in lines)
