"""Shared setup of the Slicer module tests.

``test_slicer_logic.py`` needs the MRML classes of the ``slicer-core`` package and skips without
them (the main suite's venv); ``tests/slicer/run.sh`` runs it in a venv of its own. The other
files here need only the engine and run in both.
"""
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
MODULE_DIR = REPO / "slicer" / "ModalMorph"

for folder in (REPO / "python", MODULE_DIR):
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))
