"""Transition quality on every acceptance case of issue 10 (a table).

    python bench/bench_transitions.py [--data DIR] [--only TEXT]
    bench/.venv/bin/python bench/bench_transitions.py --sweep SEED [--count N] [--only TEXT]

Cases: issue 10's dimpled limacon (32 -> 28 nodes, bent, contracted, turned 12 degrees), the
synthetic contour and surface pairs, every embedded Sunnybrook slice pair at full resolution (16
pairs, 118-288 points) and, when DIR holds them, the CAP mean LV surfaces ED -> ES (GPL-2, read from
where they are: DIR, default ``$MODALMORPH_CAP_DATA`` or ``../shared/data/cap-lv-mean``; a note on
stderr says when they are absent).  Each with both elements, the dense and the reduced path
(Sclaroff's element on a third of the vertices; the bar truss's lowest modes), the default damping
and the paper's (0.005, 0.03).  Columns: largest excursion from the straight path and overshoot past
the end, final frame's mean and Hausdorff vertex-to-cell distance to the target (all over the
target's bounding-box diagonal; tests/transition_quality.py), 2D self-intersections / 3D flipped
triangles (largest over the frames), goals moved by the robust weights, settling time (1/omega_1)
and whether the stop test held, seconds, and the bounds failed (excursion 10 %, overshoot 5 %, final
mean 1 %, Hausdorff 3 %, no self-intersection, no flipped triangle).

``--sweep SEED`` runs, instead of those cases, the first N (``--count``, default 40) draws of
``bench/bench_sweep.py``'s generator with that seed: real shapes no test or constant was tuned on
(Sunnybrook contours and CAP / lofted LV surfaces, warped, turned, scaled and resampled
independently on both sides; it needs the bench's venv for VTK, and CAP's data as there).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path


REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python"))
sys.path.insert(0, str(REPO / "tests"))

import modalmorph as mm  # noqa: E402
from modalmorph import synthetic  # noqa: E402
from modalmorph.io.vtkio import read_polydata, shape_from_polydata  # noqa: E402
from modalmorph.shape import Shape  # noqa: E402
from bench_real_turns import slice_pairs  # noqa: E402
from test_transitions import dimpled_pair  # noqa: E402
from transition_quality import BOUNDS, failures, quality  # noqa: E402

PAPER = (0.005, 0.03)


def cases(data: Path):
    S, T = dimpled_pair()
    yield "dimpled limacon", S, T
    c, s = synthetic.contour_pair(seed=1), synthetic.surface_pair(seed=1)
    yield "synthetic contour", c.source, c.target
    yield "synthetic surface", s.source, s.target
    yield from slice_pairs()
    for wall in ("endo", "epi"):
        ed, es = data / f"merged_ED_{wall}.vtp", data / f"merged_ES_{wall}.vtp"
        if ed.is_file() and es.is_file():
            yield f"CAP LV {wall}", shape_from_polydata(read_polydata(ed)), shape_from_polydata(read_polydata(es))
        else:
            print(f"note: CAP LV {wall} skipped: {ed} or {es} is absent (--data DIR)", file=sys.stderr)


def swept(seed: int, count: int):
    """The drawn cases of ``bench/bench_sweep.py`` (seed, first ``count``): name, source, target."""
    sys.path.insert(0, str(REPO / "bench"))
    import cases as C
    from bench_sweep import draw_case
    for number in range(count):
        try:
            case = draw_case(number, seed)
        except C.CaseUnavailable as why:
            print(f"note: case {number} skipped: {why}", file=sys.stderr)
            continue
        yield case.name, case.source, case.target


def options(element: str, path: str, S: Shape) -> dict:
    opts = dict(element=element, scale=path)
    if path == "reduced" and element == "sclaroff":
        opts["nodes"] = max(10, S.n // 3)
    return opts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path(os.environ.get(
        "MODALMORPH_CAP_DATA", REPO.parent / "shared" / "data" / "cap-lv-mean")))
    parser.add_argument("--only", default="", help="run the cases whose name contains this text")
    parser.add_argument("--sweep", type=int, default=None, metavar="SEED",
                        help="run bench/bench_sweep.py's drawn cases of this seed instead")
    parser.add_argument("--count", type=int, default=40, help="drawn cases of --sweep")
    args = parser.parse_args()
    print("| case | nodes | element | path | damping | excursion | overshoot | final mean | final Hausdorff "
          "| crossings / flipped | goals moved | settled at | converged | s | fails |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    total = bad = folded = 0
    pairs = cases(args.data) if args.sweep is None else swept(args.sweep, args.count)
    for name, S, T in pairs:
        if args.only not in name:
            continue
        for element in ("sclaroff", "axial"):
            for path in ("dense", "reduced"):
                for label, zeta in (("default", mm.DEFAULTS.damping), ("paper", PAPER)):
                    t0 = time.perf_counter()
                    m = mm.morph(S, T, damping=zeta, **options(element, path, S))
                    seconds = time.perf_counter() - t0
                    q = quality(m, S, T)
                    fails = failures(q)
                    total += 1
                    bad += bool(fails)
                    folded += bool({"crossings", "flipped"} & set(fails))
                    folds = q.get("crossings", q.get("flipped", 0))
                    print(f"| {name} | {S.n}/{T.n} | {element} | {path} | {label} | {q['excursion']:.4f} | "
                          f"{q['overshoot']:.4f} | {q['final_mean']:.4f} | {q['final_hausdorff']:.4f} | "
                          f"{folds} | {m.params['goals_moved']} | {m.params['settling_time']:.0f} | "
                          f"{m.metrics['converged']} | {seconds:.2f} | {', '.join(fails)} |", flush=True)
    print(f"\n{total - bad} of {total} runs within every bound (excursion, overshoot, final distances, "
          f"no fold); {folded} runs fold")


if __name__ == "__main__":
    main()
