"""How far the registration turns the real one-frame Sunnybrook slices (the guard of the contour rules).

    python bench/bench_real_turns.py [--element sclaroff|axial ...] [--json OUT.json]
                                     [--poses DEG ...]
    python bench/bench_real_turns.py --compare BEFORE.json AFTER.json

Every embedded Sunnybrook slice pair (SC-HF-I-07 and SC-N-02, the ED and ES endocardia of one
slice: one scanner frame, so the truth is about no turn beyond the heart's own twist) is matched
ED -> ES and ES -> ED with :func:`modalmorph.match` (default options, each element); printed per
run: the turn, in degrees, of the similarity fitted to the source and its matched positions
(:func:`modalmorph.geometry.fit_similarity`), and the CPU seconds.  A rule that lets a contour turn
more freely shows here as larger turns.  ``--json`` writes the turns; ``--compare`` prints the runs
of two such files (two commits) whose turns differ by more than a degree, and how many turned more.

``--poses`` also matches every pair with both shapes turned by each of those angles (a slice is
traced on the pixel grid, whose exact ties a turn leaves to the rounding): per run, the largest
distance between a pose's matched positions turned back and the unturned ones, over the target's
bounding-box diagonal.  A pose-invariant matcher gives rounding-level figures.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from importlib import resources
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python"))

import modalmorph as mm  # noqa: E402
from modalmorph.shape import Shape  # noqa: E402
from modalmorph.correspond.matching import rotation_angle  # noqa: E402
from modalmorph.geometry import bbox_diagonal, fit_similarity  # noqa: E402
from modalmorph.io.vtkio import read_polydata, shape_from_polydata  # noqa: E402

PATIENTS = ("SC-HF-I-07", "SC-N-02")


def slice_pairs():
    """(label, ED shape, ES shape) of every embedded Sunnybrook slice with both phases."""
    base = resources.files("modalmorph") / "data" / "sunnybrook"
    for who in PATIENTS:
        for i in range(1, 10):
            shapes = []
            for phase in ("ED", "ES"):
                with resources.as_file(base / who / "2d" / f"slice{i:02d}_{phase}.vtp") as p:
                    if p.is_file():
                        shapes.append(shape_from_polydata(read_polydata(p), dim=2))
            if len(shapes) == 2:
                yield f"{who} slice {i}", shapes[0], shapes[1]


def _moved(source, target, element: str, positions: np.ndarray, degrees: float) -> float:
    """Largest distance, over the target's bounding-box diagonal, between the matched positions
    of the pair turned by ``degrees`` (turned back) and ``positions``, the unturned pair's."""
    a = np.radians(degrees)
    turn = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    m = mm.match(Shape(source.points @ turn.T, source.lines), Shape(target.points @ turn.T, target.lines),
                 element=element)
    moved = np.linalg.norm(np.asarray(m.positions) @ turn - positions, axis=1)
    return float(np.max(moved)) / bbox_diagonal(target.points)


def compare(before: Path, after: Path) -> None:
    a, b = json.loads(before.read_text()), json.loads(after.read_text())
    more = 0
    for key in sorted(set(a) & set(b)):
        if abs(b[key] - a[key]) > 1.0:
            more += b[key] > a[key] + 1.0
            print(f"{key}: {a[key]:.1f} -> {b[key]:.1f} deg")
    print(f"{len(set(a) & set(b))} runs in both; turned more than a degree further: {more}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--element", nargs="*", choices=("sclaroff", "axial"),
                        default=["sclaroff", "axial"])
    parser.add_argument("--json", type=Path, default=None, help="write the turns here")
    parser.add_argument("--compare", type=Path, nargs=2, metavar=("BEFORE", "AFTER"))
    parser.add_argument("--poses", type=float, nargs="*", default=[],
                        help="also match with both shapes turned by these angles (degrees)")
    args = parser.parse_args()
    if args.compare:
        compare(*args.compare)
        return
    print("| slice | direction | element | turn (deg) | CPU s |"
          + "".join(f" moved at {a:g} deg |" for a in args.poses))
    print("|---|---|---|---|---|" + "---|" * len(args.poses))
    turns, moved = {}, []
    for label, ed, es in slice_pairs():
        for source, target, direction in ((ed, es, "ED -> ES"), (es, ed, "ES -> ED")):
            for element in args.element:
                t0 = time.process_time()
                m = mm.match(source, target, element=element)
                seconds = time.process_time() - t0
                key = f"{label} {direction} {element}"
                turns[key] = rotation_angle(fit_similarity(source.points,
                                                           np.asarray(m.positions)).rotation)
                shifts = [_moved(source, target, element, m.positions, a) for a in args.poses]
                moved.append(shifts)
                print(f"| {label} | {direction} | {element} | {turns[key]:.1f} | {seconds:.2f} |"
                      + "".join(f" {d:.1e} |" for d in shifts), flush=True)
    values = np.array(list(turns.values()))
    print(f"\n{values.size} runs: median turn {np.median(values):.1f} deg, largest "
          f"{values.max():.1f} deg")
    if args.poses:
        print(f"largest move of the correspondence with the pair turned: {np.max(moved):.1e} of the "
              f"diagonal; runs moved by more than 1e-6 of it: {int(np.sum(np.max(moved, axis=1) > 1e-6))}")
    if args.json:
        args.json.write_text(json.dumps(turns, indent=1))


if __name__ == "__main__":
    main()
