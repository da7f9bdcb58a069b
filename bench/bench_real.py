"""Real-data benchmark: the Cardiac Atlas Project mean left ventricle, end-diastole to end-systole.

    python bench/bench_real.py [--data DIR]
    python bench/bench_real.py --decimate 600 520 [--peers]   # from bench/.venv for --peers

DIR holds ``merged_ED_endo.vtp`` / ``merged_ES_endo.vtp`` (and ``_epi``), the CAP mean LV surfaces
with coincident vertices merged (GPL-2, so they are read from where they are, never copied into this
repository; default ``../shared/data/cap-lv-mean`` beside the checkout).  Vertex i of ED and of ES
is the same material point, so the identity is the ground truth.  Printed per surface and element:
matched count, share matched exactly, median correspondence error (mm), time, and the error of a
geometric baseline (each ED vertex's nearest ES vertex once both shapes are centred and scaled).

``--decimate N1 N2``: the same pairs in their own frame (no warp, no pose), ED and ES decimated
independently to N1 and N2 vertices with the truth carried through (``bench/cases.py``'s
``surface_case``, as in the correspondence benchmark), both directions; printed: precision (a vertex
is right within 1.5 median target spacings of its true position), median error in spacings and
CPU seconds for ModalMorph (both elements), nearest point after centring and scaling, and with
``--peers`` the peers of ``bench/peers.py`` (their packages are in the bench's venv,
``sh bench/setup.sh``).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python"))

import modalmorph as mm  # noqa: E402
from modalmorph.geometry import frame_of  # noqa: E402
from modalmorph.io.vtkio import read_polydata, shape_from_polydata  # noqa: E402


def baseline_error(S, T) -> float:
    """Median error (input unit) of nearest-vertex correspondence after centring and scaling."""
    f1, f2 = frame_of(S.points), frame_of(T.points)
    j = cKDTree(f2.apply(T.points)).query(f1.apply(S.points))[1]
    return float(np.median(np.linalg.norm(T.points[j] - T.points, axis=1)))


def decimated(data: Path, n1: int, n2: int, peers: bool) -> None:
    """The ``--decimate`` table (module docstring)."""
    import os

    os.environ["MODALMORPH_CAP_DATA"] = str(data)
    sys.path.insert(0, str(REPO / "bench"))
    import cases as C
    from bench_correspondence import peer_positions
    from peers import PEERS

    names = [n for n in PEERS if peers or n.startswith("nearest point")]
    print("| pair | vertices | method | precision | median error, spacings | CPU s |")
    print("|---|---|---|---|---|---|")
    for case in C.own_frame_cases(n1, n2):
        rows = []
        for element in ("sclaroff", "axial"):
            t0 = time.process_time()
            positions = mm.match(case.source, case.target, element=element).positions
            rows.append((f"ModalMorph ({element})", positions, time.process_time() - t0))
        for name in names:
            t0 = time.process_time()
            positions = peer_positions(case, name)[0]
            rows.append((name, positions, time.process_time() - t0))
        for name, positions, seconds in rows:
            score = case.score(positions)
            print(f"| {case.name} | {case.source.n} -> {case.target.n} | {name} | "
                  f"{score['precision']:.3f} | {score['median_error_spacings']:.2f} | "
                  f"{seconds:.2f} |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data" / "cap-lv-mean")
    parser.add_argument("--decimate", type=int, nargs=2, metavar=("N1", "N2"),
                        help="decimate ED and ES independently to N1 and N2 vertices")
    parser.add_argument("--peers", action="store_true", help="with --decimate: the peers too")
    args = parser.parse_args()
    if not (args.data / "merged_ED_endo.vtp").is_file():
        print(f"no CAP data in {args.data}; give --data")
        return
    if args.decimate:
        decimated(args.data, *args.decimate, args.peers)
        return
    print("| surface | element | matched | exact | median error mm | nearest-vertex baseline mm | "
          "final mean distance | time s |")
    print("|---|---|---|---|---|---|---|---|")
    for wall in ("endo", "epi"):
        S = shape_from_polydata(read_polydata(args.data / f"merged_ED_{wall}.vtp"), name="ED")
        T = shape_from_polydata(read_polydata(args.data / f"merged_ES_{wall}.vtp"), name="ES")
        base = baseline_error(S, T)
        for element in ("sclaroff", "axial"):
            t0 = time.perf_counter()
            result = mm.morph(S, T, element=element)
            seconds = time.perf_counter() - t0
            idx = result.match.target_index
            rows = np.flatnonzero(idx >= 0)
            err = np.linalg.norm(T.points[idx[rows]] - T.points[rows], axis=1)
            print(f"| {wall} ({S.n} vertices) | {element} | {rows.size} | {np.mean(idx[rows] == rows):.2f} | "
                  f"{np.median(err):.2f} | {base:.2f} | {result.metrics['mean_distance'][-1]:.4f} | "
                  f"{seconds:.1f} |", flush=True)


if __name__ == "__main__":
    main()
