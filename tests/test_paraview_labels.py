"""The label-image example pipeline in Debian's ParaView 5.11 (VTK 9.2: discrete flying edges):
XML image reader -> Programmable Filter (surface_from_labels) -> ModalMorph filters, XML route.
Skipped when /usr/bin/pvpython is absent, unless MODALMORPH_REQUIRE_PARAVIEW=1."""
import os
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
PVPYTHON = Path("/usr/bin/pvpython")

if not PVPYTHON.exists():
    if os.environ.get("MODALMORPH_REQUIRE_PARAVIEW") == "1":
        raise RuntimeError("MODALMORPH_REQUIRE_PARAVIEW=1 but /usr/bin/pvpython is missing; run "
                           "tests/paraview/setup.sh as root")
    pytest.skip("ParaView (/usr/bin/pvpython) is not installed", allow_module_level=True)


def test_label_images_to_morph_in_paraview(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "DISPLAY")}
    proc = subprocess.run([str(PVPYTHON), str(REPO / "examples" / "pvpython_labels.py"), "--out", str(tmp_path),
                           "--steps", "200"], env=env, cwd=tmp_path, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    surfaces = re.findall(r"surface with (\d+) vertices, centred at \(([-\d.]+), ([-\d.]+), ([-\d.]+)\)", proc.stdout)
    assert len(surfaces) == 2
    # The example's volumes: centre of a 40 x 40 x 20 grid of 1.5 x 1.5 x 4 mm voxels turned by 25
    # degrees about z, origin (-30, -25, 10) mm: ParaView's pipeline keeps the direction.
    turn = np.radians(25.0)
    direction = np.array([[np.cos(turn), -np.sin(turn), 0], [np.sin(turn), np.cos(turn), 0], [0, 0, 1.0]])
    centre = direction @ ((np.array([40, 40, 20]) / 2 - 0.5) * [1.5, 1.5, 4.0]) + [-30.0, -25.0, 10.0]
    for count, *xyz in surfaces:
        assert 380 <= int(count) <= 420
        assert np.linalg.norm(np.array(xyz, dtype=float) - centre) < 0.5
    means = [float(m) for m in re.findall(r"mean distance ([\d.]+)", proc.stdout)]
    assert len(means) >= 3 and means[-1] < 0.4 * means[0]
