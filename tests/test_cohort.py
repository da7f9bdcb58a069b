"""Cohorts on Dask distributed: a real LocalCluster (2 worker processes), a worker killed mid-batch,
a rerun that does nothing, and a run against a ``dask scheduler`` process started here."""
import csv
import json
import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("vtkmodules")
distributed = pytest.importorskip("distributed")

import modalmorph
from modalmorph import synthetic
from modalmorph.errors import ModalMorphError
from modalmorph.frontends.cli import main
from modalmorph.frontends.cohort import STAGING, estimate_bytes, read_manifest, run_batch
from modalmorph.io.vtkio import polydata_from_shape, write_polydata

PYTHON_DIR = str(Path(modalmorph.__file__).resolve().parents[1])


def write_pair(folder: Path, name: str, seed: int) -> tuple[str, str]:
    pair = synthetic.contour_pair(seed=seed)
    src, tgt = folder / f"{name}_src.vtp", folder / f"{name}_tgt.vtp"
    write_polydata(polydata_from_shape(pair.source), src)
    write_polydata(polydata_from_shape(pair.target), tgt)
    return src.name, tgt.name


def label_pair(folder: Path) -> tuple[str, str]:
    """Two one-slice label images (discs of radius 9 and 7 voxels, label 3 with a label 5 nearby)."""
    nib = pytest.importorskip("nibabel")
    names = []
    for name, radius in (("ed.nii.gz", 9.0), ("es.nii.gz", 7.0)):
        yy, xx = np.mgrid[0:32, 0:32]
        lab = np.where((xx - 14.0) ** 2 + (yy - 15.0) ** 2 <= radius ** 2, 3, 0).astype(np.uint8)
        lab[28:30, 28:30] = 5
        nib.save(nib.Nifti1Image(lab.T[:, :, None], np.diag([1.25, 1.25, 8.0, 1.0])), str(folder / name))
        names.append(name)
    return names[0], names[1]


def write_manifest(folder: Path) -> Path:
    """Six rows: four contour pairs (one on bar elements), one label-image pair, one bad row."""
    rows = [("id", "source", "target", "element", "frames", "label", "target_vertices", "scale")]
    for i in range(4):
        rows.append((f"pair{i}", *write_pair(folder, f"p{i}", seed=i), "axial" if i == 1 else "", "8", "", "", ""))
    rows.append(("labels", *label_pair(folder), "", "8", "3", "60", ""))
    rows.append(("broken", "no_such_file.vtp", rows[1][2], "", "8", "", "", ""))
    path = folder / "manifest.csv"
    with path.open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    return path


def summary(out: Path) -> dict:
    with (out / "summary.csv").open(newline="") as fh:
        return {r["id"]: r for r in csv.DictReader(fh)}


def check_outputs(out: Path, ok: int, failed: int) -> dict:
    s = summary(out)
    assert sorted(r["status"] for r in s.values()) == ["failed"] * failed + ["ok"] * ok
    for rid, r in s.items():
        folder = out / rid
        if r["status"] != "ok":
            assert not folder.exists()
            assert r["error"]
            continue
        frames = [d.get("file") for d in ET.parse(folder / "morph.pvd").getroot().iter("DataSet")]
        assert frames and all((folder / f).is_file() for f in frames)
        report = json.loads((folder / "morph.json").read_text())
        assert report["frames"]["count"] == len(frames)
        assert float(r["final_mean_distance"]) == pytest.approx(report["frames"]["mean_distance_to_target"][-1], rel=1e-5)
        assert 0 < float(r["matched_fraction"]) <= 1 and float(r["seconds"]) > 0
        assert float(r["peak_memory_mb"]) > 50 and float(r["estimated_memory_mb"]) > 0
    assert not (out / STAGING).exists()
    return s


def test_manifest_columns_and_errors(tmp_path):
    m = tmp_path / "m.csv"
    m.write_text("id,source,target,element,damping,steps,label,largest_component,frames_x\n")
    with pytest.raises(ModalMorphError, match="unknown column frames_x"):
        read_manifest(m)
    m.write_text("id,source,target,element,damping,steps,label,largest_component\n"
                 "a,s.vtp,/abs/t.vtp,axial,0.5 0.9,12,2,no\n"
                 "b,s.vtp,t.vtp,,,1.5,,\n")
    a, b = read_manifest(m)
    assert a.options == {"element": "axial", "damping": (0.5, 0.9), "steps": 12}
    assert a.labels == {"label": 2, "largest_component": False}
    assert a.source == str(tmp_path / "s.vtp") and a.target == "/abs/t.vtp" and a.error is None
    assert b.error == "column 'steps': '1.5' is not a whole number"
    for text, message in (("id,source\n", "no target column"), ("id,source,target\n", "no rows"),
                          ("id,source,target\nx,a,b\nx,c,d\n", "appears twice"),
                          ("id,source,target\n../up,a,b\n", "cannot name a folder"),
                          ("id,sequence\n", "no rows")):
        m.write_text(text)
        with pytest.raises(ModalMorphError, match=message):
            read_manifest(m)


def test_manifest_sequence_rows(tmp_path):
    m = tmp_path / "m.csv"
    m.write_text("id,source,target,sequence,periodic,frames_per_segment,label\n"
                 "cycle,,,ed.vtp; es.vtp ;mid.vtp,yes,8,\n"
                 "pair,s.vtp,t.vtp,,,,\n"
                 "both,s.vtp,,ed.vtp;es.vtp,,,\n"
                 "one,,,ed.vtp,,,\n"
                 "labels,,,ed.vtp;es.vtp,,,2\n"
                 "stray,s.vtp,t.vtp,,no,,\n")
    cycle, pair, both, one, labels, stray = read_manifest(m)
    assert cycle.sequence == tuple(str(tmp_path / f) for f in ("ed.vtp", "es.vtp", "mid.vtp"))
    assert cycle.sequence_options == {"periodic": True, "frames_per_segment": 8} and cycle.error is None
    assert (cycle.source, cycle.target) == cycle.sequence[:2]
    assert pair.sequence == () and pair.error is None
    assert "both a sequence and a source" in both.error
    assert "at least two keyframes" in one.error
    assert "label-image columns" in labels.error
    assert "apply to keyframe sequences" in stray.error


def test_sequence_row_writes_the_cycle_atomically(tmp_path):
    from modalmorph.frontends.cohort import run_row
    pair = synthetic.contour_pair(40, 36, angle_deg=5.0, seed=1)
    for name, shape in (("ed", pair.source), ("es", pair.target)):
        write_polydata(polydata_from_shape(shape), tmp_path / f"{name}.vtp")
    m = tmp_path / "m.csv"
    m.write_text("id,sequence,periodic,frames_per_segment\ncycle,ed.vtp;es.vtp,true,6\n")
    row, = read_manifest(m)
    out = tmp_path / "out"
    out.mkdir()
    estimate = estimate_bytes(row)
    record = run_row(row, str(out), estimate)
    assert record["status"] == "ok", record["error"]
    report = json.loads((out / "cycle" / "morph.json").read_text())
    assert report["keyframe_times"] == [0.0, 1.0, 2.0]
    frames = ET.parse(out / "cycle" / "morph.pvd").getroot().findall(".//DataSet")
    assert len(frames) == 2 * 6 + 1      # K0, then 6 frames per segment
    assert 0 < record["matched_fraction"] <= 1 and record["final_mean_distance"] < 0.01
    assert json.loads((out / "cycle" / "row.json").read_text())["periodic"] is True
    assert not (out / STAGING).exists() or not any((out / STAGING).iterdir())


def ring(tmp_path, n):
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    shape = modalmorph.Shape(np.column_stack([np.cos(t), np.sin(t)]) * 40.0, lines=(np.append(np.arange(n), 0),))
    write_polydata(polydata_from_shape(shape), tmp_path / f"ring{n}.vtp")
    return f"ring{n}.vtp"


def test_memory_estimate_follows_the_engine_plan(tmp_path):
    small, big = ring(tmp_path, 60), ring(tmp_path, 4000)
    m = tmp_path / "m.csv"
    m.write_text(f"id,source,target,element,scale\nsmall,{small},{small},axial,dense\n"
                 f"dense,{big},{big},axial,dense\nauto,{big},{big},axial,\n")
    small_row, dense_row, auto_row = read_manifest(m)
    # The engine's dense bar model of 4000 2D nodes: 6 matrices of (8000 dof)^2 doubles, 3.1 GB.
    assert estimate_bytes(dense_row) == pytest.approx(256 * 2 ** 20 + 6 * 8 * 8000 ** 2, rel=0.02)
    # Its auto plan takes the sparse reduced path (80 modes): a small fraction of that.
    assert estimate_bytes(auto_row) < 0.2 * estimate_bytes(dense_row)
    assert estimate_bytes(small_row) < 260 * 2 ** 20


def test_local_cluster_batch_rerun_and_retry(tmp_path, capsys):
    manifest = write_manifest(tmp_path)
    out = tmp_path / "out"
    assert main(["batch", str(manifest), "-o", str(out), "--workers", "2", "--quiet"]) == 1
    s = check_outputs(out, ok=5, failed=1)
    assert "no_such_file.vtp: no such file" in s["broken"]["error"]
    labels = json.loads((out / "labels" / "morph.json").read_text())["inputs"]["source_labels"]
    assert labels["label"] == 3 and labels["labels_present"] == [3, 5] and labels["dim"] == 2
    params = json.loads((out / "pair1" / "morph.json").read_text())["parameters"]
    assert params["element"] == "axial" and params["frames"] == 8
    assert (out / "summary.png").stat().st_size > 1000
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("*/row.json")}
    # A rerun does nothing: no cluster, no row touched, the same summary.
    t0 = time.perf_counter()
    assert main(["batch", str(manifest), "-o", str(out), "--workers", "2"]) == 1
    assert time.perf_counter() - t0 < 5.0
    assert "0 run now, 6 skipped" in capsys.readouterr().out
    assert {p: p.stat().st_mtime_ns for p in out.glob("*/row.json")} == stamps
    assert summary(out) == s
    # The bad row is mended: a plain rerun keeps its failure, --retry-failed runs it.
    (tmp_path / "no_such_file.vtp").write_bytes((tmp_path / "p0_src.vtp").read_bytes())
    assert main(["batch", str(manifest), "-o", str(out), "--quiet"]) == 1
    assert summary(out)["broken"]["status"] == "failed"
    assert main(["batch", str(manifest), "-o", str(out), "--workers", "2", "--quiet", "--retry-failed"]) == 0
    check_outputs(out, ok=6, failed=0)
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps


def test_killed_worker_loses_only_its_task(tmp_path):
    manifest = write_manifest(tmp_path)
    out = tmp_path / "out"
    killed = []
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address="127.0.0.1:0") as cluster, distributed.Client(cluster) as client:
        pids = client.run(os.getpid)

        def kill_a_busy_worker(fraction, message):
            deadline = time.monotonic() + 10.0
            while not killed and time.monotonic() < deadline:
                busy = [w for w, tasks in client.processing().items() if tasks]
                if busy:
                    os.kill(pids[busy[0]], signal.SIGKILL)
                    killed.append(busy[0])
                    return
                time.sleep(0.005)

        result = run_batch(manifest, out, client=client, progress=kill_a_busy_worker)
    assert killed, "no worker was busy to be killed"
    assert result.failed == 1
    check_outputs(out, ok=5, failed=1)


def _wait_for(path: Path, process, seconds: float = 60.0) -> None:
    deadline = time.monotonic() + seconds
    while not path.is_file():
        if process.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f"the Dask process did not start (exit code {process.poll()})")
        time.sleep(0.1)


def test_scheduler_address_run(tmp_path):
    """Against a ``dask scheduler`` and one ``dask worker`` (127.0.0.1, free ports) started here; the
    worker declares MEMORY, so tasks are placed by their estimate, and a row estimated beyond the
    worker's memory fails alone instead of waiting forever."""
    manifest = write_manifest(tmp_path)
    big = ring(tmp_path, 4000)
    with manifest.open("a") as fh:
        fh.write(f"huge,{big},{big},axial,8,,,dense\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([PYTHON_DIR, os.environ.get("PYTHONPATH", "")]))
    scheduler_file = tmp_path / "scheduler.json"
    scheduler = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                                  "--port", "0", "--dashboard-address", "127.0.0.1:0", "--scheduler-file", str(scheduler_file)],
                                 env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    worker = None
    try:
        _wait_for(scheduler_file, scheduler)
        address = json.loads(scheduler_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--host",
                                   "127.0.0.1", "--nthreads", "1", "--no-nanny", "--dashboard-address", "127.0.0.1:0",
                                   "--memory-limit", "2GB", "--resources", "MEMORY=2e9"],
                                  env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        with distributed.Client(address, timeout="30s") as client:
            client.wait_for_workers(1, timeout=60)
        out = tmp_path / "out"
        assert main(["batch", str(manifest), "-o", str(out), "--scheduler", address, "--quiet"]) == 1
        s = check_outputs(out, ok=5, failed=2)
        assert "GB of memory, more than the largest worker's 1.9 GB" in s["huge"]["error"]
    finally:
        for process in (worker, scheduler):
            if process is not None and process.poll() is None:
                process.terminate()
                try:
                    process.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait()
