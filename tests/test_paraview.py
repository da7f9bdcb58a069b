"""The ModalMorph plugin in a real ParaView (Debian's 5.11): both loading routes, pvpython and pvbatch.

Runs tests/paraview/pv_checks.py and examples/pvpython_morph.py in subprocesses. Skipped when
/usr/bin/pvpython is absent, unless MODALMORPH_REQUIRE_PARAVIEW=1 (then it fails instead). The
.so route needs the plugin built: the module (re)builds it with ``tests/paraview/setup.sh build``
(after ``tests/paraview/setup.sh`` has installed ParaView's development files).
"""
from __future__ import annotations

import json
import os
import select
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
PVPYTHON, PVBATCH = Path("/usr/bin/pvpython"), Path("/usr/bin/pvbatch")
CHECKS = ("loading", "time_steps", "frames", "frame_count", "cache", "match", "bad_input", "sequence",
          "oblique")
REQUIRED = os.environ.get("MODALMORPH_REQUIRE_PARAVIEW") == "1"
TIMEOUT = 120

if not PVPYTHON.exists():
    if REQUIRED:
        raise RuntimeError("MODALMORPH_REQUIRE_PARAVIEW=1 but /usr/bin/pvpython is missing; run "
                           "tests/paraview/setup.sh as root")
    pytest.skip("ParaView (/usr/bin/pvpython) is not installed", allow_module_level=True)


def _unavailable(reason: str) -> None:
    """Fail under MODALMORPH_REQUIRE_PARAVIEW=1, else skip."""
    if REQUIRED:
        pytest.fail(reason)
    pytest.skip(reason)


@pytest.fixture(scope="module")
def plugin_so() -> Path:
    """The plugin built from the current sources (setup.sh build is incremental)."""
    if shutil.which("cmake") is None or not Path("/usr/lib/x86_64-linux-gnu/cmake/paraview-5.11").exists():
        _unavailable("cannot build the plugin: run tests/paraview/setup.sh as root first")
    result = subprocess.run([str(REPO / "tests" / "paraview" / "setup.sh"), "build"], capture_output=True,
                            text=True, timeout=600)
    if result.returncode != 0 or not result.stdout.strip():
        pytest.fail(f"building the plugin failed:\n{result.stderr[-3000:]}")
    return Path(result.stdout.strip().splitlines()[-1])


def _env(route: str, display: str | None = None) -> dict:
    """The .so route runs without PYTHONPATH; the XML route has the package on it."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "DISPLAY")}
    if route == "xml":
        env["PYTHONPATH"] = str(REPO / "python")
    if display is not None:
        env["DISPLAY"] = display
    return env


def _plugin(route: str, plugin_so: Path) -> str:
    return str(plugin_so if route == "so" else REPO / "xml" / "ModalMorph.xml")


def _run(args: list, env: dict, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(a) for a in args], env=env, cwd=cwd, capture_output=True, text=True,
                          timeout=TIMEOUT)


@pytest.fixture(scope="module")
def xvfb():
    """A private X server: -displayfd picks a free display, -noreset avoids the reset race."""
    if shutil.which("Xvfb") is None:
        _unavailable("Xvfb is not installed: run tests/paraview/setup.sh as root")
    read, write = os.pipe()
    server = subprocess.Popen(["Xvfb", "-displayfd", str(write), "-screen", "0", "1280x1024x24",
                               "-nolisten", "tcp", "-noreset"], pass_fds=(write,),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(write)
    ready, _, _ = select.select([read], [], [], 30)
    number = os.read(read, 32).decode().strip() if ready else ""
    if not number:
        server.kill()
        pytest.fail("Xvfb did not start")
    yield f":{number}"
    server.terminate()
    server.wait(timeout=30)
    os.close(read)  # only now: Xvfb writes to it again when it resets, and dies if it cannot


RUNS = [(exe, route) for exe in ("pvpython", "pvbatch") for route in ("so", "xml")]
_results: dict = {}


@pytest.fixture(scope="module")
def run_checks(plugin_so, tmp_path_factory):
    """Results of pv_checks.py per (executable, route), each session run once."""

    def results(exe: str, route: str) -> dict:
        if (exe, route) not in _results:
            work = tmp_path_factory.mktemp(f"{exe}_{route}")
            proc = _run([f"/usr/bin/{exe}", REPO / "tests" / "paraview" / "pv_checks.py",
                         "--plugin", _plugin(route, plugin_so), "--work", work,
                         "--checks", ",".join(CHECKS)], _env(route), work)
            assert proc.returncode == 0, f"{exe} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"
            _results[exe, route] = dict(json.loads(proc.stdout.strip().splitlines()[-1]),
                                        stderr=proc.stderr)
        return _results[exe, route]

    return results


@pytest.mark.parametrize("check", CHECKS)
@pytest.mark.parametrize("exe, route", RUNS)
def test_paraview_check(run_checks, exe, route, check):
    error = run_checks(exe, route)[check]
    assert error is None, error


@pytest.mark.parametrize("exe, route", RUNS)
def test_package_comes_from_the_route(run_checks, exe, route):
    origin = run_checks(exe, route)["modalmorph_origin"]
    if route == "so":
        assert origin is None  # embedded in the plugin: no file, and no PYTHONPATH was set
    else:
        assert Path(origin) == REPO / "python" / "modalmorph" / "__init__.py"


@pytest.mark.parametrize("exe, route", RUNS)
def test_bad_input_errors_reach_the_output_window(run_checks, exe, route):
    stderr = run_checks(exe, route)["stderr"]
    for cls in ("LagrangeMorphFilter", "ModalMatchFilter"):
        assert f"ERROR: {cls}: Target is empty" in stderr
        assert f"ERROR: {cls}: Target: point 5 has a NaN" in stderr
        assert f"ERROR: {cls}: Target has 1 point" in stderr
    assert "Traceback" not in stderr


def _image(path: Path) -> np.ndarray:
    """An RGB image as an (h, w, 3) array, read with VTK (pip VTK in the ordinary test run)."""
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOImage import vtkPNGReader
    reader = vtkPNGReader()
    reader.SetFileName(str(path))
    reader.Update()
    image = reader.GetOutput()
    w, h, _ = image.GetDimensions()
    return vtk_to_numpy(image.GetPointData().GetScalars()).reshape(h, w, -1)[:, :, :3]


def _assert_not_blank(path: Path) -> None:
    pixels = _image(path).reshape(-1, 3)
    background = np.median(pixels, axis=0)
    drawn = np.any(np.abs(pixels.astype(int) - background) > 30, axis=1)
    assert 0.005 < drawn.mean() < 0.9, drawn.mean()
    assert len(np.unique(pixels[drawn], axis=0)) >= 3  # several colours: not one flat shape


def test_screenshot_of_source_target_lines_and_morph(plugin_so, xvfb, tmp_path):
    proc = _run([PVBATCH, REPO / "tests" / "paraview" / "pv_checks.py", "--plugin", plugin_so,
                 "--work", tmp_path, "--checks", "render"], _env("so", xvfb), tmp_path)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert json.loads(proc.stdout.strip().splitlines()[-1])["render"] is None
    _assert_not_blank(tmp_path / "render.png")


def test_screenshot_of_a_mid_cycle_sequence_frame(plugin_so, xvfb, tmp_path):
    proc = _run([PVBATCH, REPO / "tests" / "paraview" / "pv_checks.py", "--plugin", plugin_so,
                 "--work", tmp_path, "--checks", "sequence_render"], _env("so", xvfb), tmp_path)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert json.loads(proc.stdout.strip().splitlines()[-1])["sequence_render"] is None
    _assert_not_blank(tmp_path / "sequence.png")


@pytest.mark.parametrize("route", ["so", "xml"])
def test_pvpython_example(plugin_so, xvfb, tmp_path, route):
    proc = _run([PVPYTHON, REPO / "examples" / "pvpython_morph.py", "--plugin", _plugin(route, plugin_so),
                 "--out", tmp_path / "out"], _env("so", xvfb), tmp_path)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    frames = [line for line in proc.stdout.splitlines() if line.startswith("t = ")]
    assert len(frames) >= 3 and "wrote" in proc.stdout
    _assert_not_blank(tmp_path / "out" / "morph.png")
    assert (tmp_path / "out" / "morph.ogv").stat().st_size > 10000
