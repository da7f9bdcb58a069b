"""Outputs survive anything: an existing result is replaced whole or not at all, under signals,
concurrent writers, full disks and unwritable places (issue 12, classes 2, 3, 6, 8, 9).

The signal, concurrency and disk cases run the real command in subprocesses."""
import json
import os
import resource
import signal
import stat
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

pytest.importorskip("vtkmodules")

import modalmorph as mm  # noqa: E402
from modalmorph import synthetic  # noqa: E402
from modalmorph.frontends import commands  # noqa: E402
from modalmorph.frontends.cli import main  # noqa: E402
from modalmorph.io.vtkio import polydata_from_shape, read_polydata, write_polydata  # noqa: E402

CONTOUR = synthetic.contour_pair(seed=1)
ENV = dict(os.environ, PYTHONPATH=str(Path(mm.__file__).parents[1]))
#: Many frames, so that writing takes long enough to be interrupted in the middle.
LONG = ("--frames", "400", "--quiet")


def command(*args):
    return [sys.executable, "-m", "modalmorph.frontends.cli", *map(str, args)]


@pytest.fixture()
def inputs(tmp_path):
    src, tgt = tmp_path / "src.vtp", tmp_path / "tgt.vtp"
    write_polydata(polydata_from_shape(CONTOUR.source), src)
    write_polydata(polydata_from_shape(CONTOUR.target), tgt)
    return src, tgt


def collection(pvd: Path) -> dict:
    """Check that a collection is whole (every frame it names is there and readable, its report
    agrees, its folder holds nothing else) and return its identity: frame count and file sizes."""
    sets = ET.parse(pvd).getroot().findall("./Collection/DataSet")
    files = [pvd.parent / s.get("file") for s in sets]
    for f in files:
        assert read_polydata(f).GetNumberOfPoints() == CONTOUR.source.n
    folder = pvd.parent / f"{pvd.stem}_frames"
    assert sorted(folder.iterdir()) == sorted(files)
    report = json.loads(pvd.with_suffix(".json").read_text())
    assert report["frames"]["count"] == len(files)
    return {"count": len(files), "sizes": [f.stat().st_size for f in files]}


def staging_left(folder: Path) -> list:
    return [p.name for p in folder.iterdir() if ".staging-" in p.name]


def wait_for_frames(folder: Path, at_least: int, proc, timeout: float = 120) -> bool:
    """Wait until a staged collection in ``folder`` holds ``at_least`` frames (writing has begun)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and proc.poll() is None:
        for stage in folder.glob(".*.staging-*"):
            frames = stage / "out_frames"
            if frames.is_dir() and len(os.listdir(frames)) >= at_least:
                return True
        time.sleep(0.005)
    return False


@pytest.fixture()
def old_set(tmp_path, inputs):
    """A collection written before, with a different frame count from the LONG one."""
    out = tmp_path / "out.pvd"
    assert main(["morph", *map(str, inputs), "-o", str(out), "--quiet", "--frames", "30"]) == 0
    return out, collection(out)


# --- signals ------------------------------------------------------------------------------------

@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_writing_leaves_the_old_set_whole(tmp_path, inputs, old_set, sig):
    out, before = old_set
    # A shell without job control starts background commands (a CI runner's, say) with SIGINT
    # ignored, and Python then keeps it ignored, as any program should: the child gets the
    # default disposition back, as from an interactive terminal.
    proc = subprocess.Popen(command("morph", *inputs, "-o", out, *LONG), env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert wait_for_frames(tmp_path, 50, proc), proc.communicate()
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, err
    assert len(err.strip().splitlines()) == 1 and "interrupted" in err
    assert collection(out) == before
    assert staging_left(tmp_path) == []


def test_a_killed_writer_leaves_the_old_set_and_its_staging_is_removed_next_time(tmp_path, inputs, old_set):
    out, before = old_set
    proc = subprocess.Popen(command("morph", *inputs, "-o", out, *LONG), env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert wait_for_frames(tmp_path, 50, proc)
    proc.kill()
    proc.communicate(timeout=60)
    assert collection(out) == before
    assert len(staging_left(tmp_path)) == 1  # SIGKILL: nothing can clean up ...
    assert main(["morph", *map(str, inputs), "-o", str(out), "--quiet", "--frames", "12"]) == 0
    assert staging_left(tmp_path) == []      # ... until the next run writing there
    assert collection(out)["count"] != before["count"]


# --- concurrency ----------------------------------------------------------------------------------

def test_concurrent_writers_of_one_output_all_succeed_and_leave_one_whole_set(tmp_path, inputs):
    """Four writers of one output, started together and switching in at about the same moment,
    over an old set of as many frames (each writer removes it in turn)."""
    out = tmp_path / "out.pvd"
    frames = ("--frames", "200", "--quiet")
    assert main(["morph", *map(str, inputs), "-o", str(out), *frames]) == 0
    procs = [subprocess.Popen(command("morph", *inputs, "-o", out, *frames), env=ENV,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(4)]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    assert collection(out)["count"] == 200
    assert staging_left(tmp_path) == []


# --- full disk --------------------------------------------------------------------------------------

def _limit_file_size():
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a too-large write then fails with EFBIG
    resource.setrlimit(resource.RLIMIT_FSIZE, (4000, 4000))


def test_a_full_disk_is_one_line_and_keeps_the_old_set(tmp_path, inputs, old_set):
    out, before = old_set
    proc = subprocess.run(command("morph", *inputs, "-o", out, "--quiet"), env=ENV, capture_output=True,
                          text=True, timeout=300, preexec_fn=_limit_file_size)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "out.pvd" in lines[0] and ".staging" not in lines[0] and "\x1b[" not in proc.stderr
    assert collection(out) == before
    assert staging_left(tmp_path) == []


# --- the output place, checked before the work ------------------------------------------------

@pytest.fixture()
def no_computation(monkeypatch):
    """Make the engine fail loudly: a test using this shows the command stopped before it."""
    def computed(*args, **kwargs):
        raise AssertionError("the engine ran")
    monkeypatch.setattr(commands, "morph", computed)
    monkeypatch.setattr(commands, "match", computed)


def _stderr_line(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_output_folder_is_refused_before_the_work(tmp_path, inputs, no_computation, capsys):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        assert main(["morph", *map(str, inputs), "-o", str(folder / "m.pvd"), "--quiet"]) == 2
    finally:
        folder.chmod(0o755)
    assert "not writable" in _stderr_line(capsys)


def test_output_under_a_file_is_refused_before_the_work(tmp_path, inputs, no_computation, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("mine")
    assert main(["morph", *map(str, inputs), "-o", str(blocker / "sub" / "m.pvd"), "--quiet"]) == 2
    assert "m.pvd" in _stderr_line(capsys)
    assert blocker.read_text() == "mine"


def test_unwritable_place_as_a_user_is_refused_before_the_work(tmp_path, inputs):
    """A real read-only place for any user (root included): /proc."""
    proc = subprocess.run(command("morph", *inputs, "-o", "/proc/modalmorph/m.pvd", *LONG), env=ENV,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "choose another output place" in proc.stderr


@pytest.mark.parametrize("blocker", ["out.pvd", "out.json"])
def test_a_folder_where_an_output_file_goes_is_refused_and_nothing_is_lost(tmp_path, inputs, old_set,
                                                                           no_computation, capsys, blocker):
    out, before = old_set
    path = tmp_path / blocker
    path.unlink()
    path.mkdir()
    (path / "keep.txt").write_text("mine")
    assert main(["morph", *map(str, inputs), "-o", str(out), "--quiet"]) == 2
    assert "is a folder" in _stderr_line(capsys)
    assert (path / "keep.txt").read_text() == "mine"
    assert len(list((tmp_path / "out_frames").iterdir())) == before["count"]


def test_a_users_file_in_the_frames_folder_is_refused_and_kept(tmp_path, inputs, old_set,
                                                               no_computation, capsys):
    out, before = old_set
    mine = tmp_path / "out_frames" / "notes.txt"
    mine.write_text("mine")
    assert main(["morph", *map(str, inputs), "-o", str(out), "--quiet"]) == 2
    assert "notes.txt" in _stderr_line(capsys)
    assert mine.read_text() == "mine"
    assert len(list(mine.parent.glob("frame_*.vtp"))) == before["count"]


@pytest.mark.parametrize("which", ["source", "target"])
def test_an_output_that_is_an_input_is_refused(tmp_path, inputs, no_computation, capsys, which):
    path = inputs[0] if which == "source" else inputs[1]
    content = path.read_bytes()
    assert main(["match", *map(str, inputs), "-o", str(path), "--quiet"]) == 2
    assert "is the input" in _stderr_line(capsys)
    assert path.read_bytes() == content


def test_an_input_inside_the_replaced_frames_folder_is_refused(tmp_path, inputs, old_set,
                                                               no_computation, capsys):
    out, _ = old_set
    frame = tmp_path / "out_frames" / "frame_0003.vtp"
    assert main(["morph", str(frame), str(inputs[1]), "-o", str(out), "--quiet"]) == 2
    assert "inside the output folder" in _stderr_line(capsys)


# --- demo ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("args", [["--k", "-1"], ["--steps", "0"], ["--nodes", "5"]])
def test_demo_with_a_bad_option_leaves_nothing(tmp_path, capsys, args):
    out = tmp_path / "demo"
    assert main(["demo", "-o", str(out), "--quiet", *args]) == 2
    _stderr_line(capsys)
    assert list(tmp_path.iterdir()) == []


def test_demo_failing_in_the_engine_leaves_nothing(tmp_path, capsys):
    out = tmp_path / "nested" / "demo"
    assert main(["demo", "-o", str(out), "--quiet", "--modes-fraction", "0.01"]) == 2
    _stderr_line(capsys)
    assert list(tmp_path.iterdir()) == []


def test_demo_onto_a_file_is_one_line(tmp_path, capsys):
    out = tmp_path / "demo"
    out.write_text("mine")
    assert main(["demo", "-o", str(out), "--quiet"]) == 2
    assert "is a file" in _stderr_line(capsys)
    assert out.read_text() == "mine"


# --- permissions --------------------------------------------------------------------------------

@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_outputs_follow_the_umask(tmp_path, inputs, umask):
    out = tmp_path / "out.pvd"
    proc = subprocess.run(command("morph", *inputs, "-o", out, "--quiet", "--steps", "5"), env=ENV,
                          capture_output=True, text=True, timeout=300,
                          preexec_fn=lambda: os.umask(umask))
    assert proc.returncode == 0, proc.stderr
    files = [out, out.with_suffix(".json"), *sorted((tmp_path / "out_frames").iterdir())]
    for f in files:
        assert stat.S_IMODE(f.stat().st_mode) == 0o666 & ~umask, f
    assert stat.S_IMODE((tmp_path / "out_frames").stat().st_mode) == 0o777 & ~umask
    proc = subprocess.run(command("match", *inputs, "-o", tmp_path / "m.vtp", "--quiet"), env=ENV,
                          capture_output=True, text=True, timeout=300, preexec_fn=lambda: os.umask(umask))
    assert proc.returncode == 0, proc.stderr
    assert stat.S_IMODE((tmp_path / "m.vtp").stat().st_mode) == 0o666 & ~umask


# --- determinism ----------------------------------------------------------------------------------

def test_reruns_are_byte_identical(tmp_path, inputs):
    outs = []
    for k in range(2):
        out = tmp_path / f"run{k}" / "out.pvd"
        assert main(["morph", *map(str, inputs), "-o", str(out), "--quiet", "--steps", "20"]) == 0
        frames = sorted((out.parent / "out_frames").iterdir())
        outs.append([f.read_bytes() for f in [out, *frames]])
        report = json.loads(out.with_suffix(".json").read_text())
        outs[-1].append(json.dumps({k: v for k, v in report.items() if k not in ("timings_s", "inputs")}))
    assert outs[0] == outs[1]
