"""Interactive speed of paper-size morphs (issue 10.5: <= 200 nodes in under 0.1 s after import).

    python bench/bench_interactive.py [--repeat N]

For each case and element: the whole in-process ``modalmorph.morph`` (default options) and its
stages (``Morph.timings``), against one bare ``scipy.linalg.eigh(K, M)`` of the source model's
matrices (``bench_core.bare_eigensolve``), each the minimum of N runs (the machine is shared: the
minimum is the least disturbed).  "ratio" = morph / bare solve; "cpu s" the least process time of
a morph (single-threaded BLAS: near the idle wall time even on a loaded machine).  "drag s": a
re-solve by a ``modalmorph.Morpher`` after a dynamics option changed (the damping, as when its
slider is dragged in ParaView): the models and the correspondence are reused.

Cases: synthetic pairs, and issue 9's paper-size real ones from ``bench/cases.py``: the Sunnybrook
32 -> 28 contour and the CAP 120 -> 108 endocardium (CAP's data is read from ``../shared/data``,
never copied here; the case is skipped, with a note, when it is absent; building it needs VTK).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python"))
sys.path.insert(0, str(REPO / "tests"))
sys.path.insert(0, str(REPO / "bench"))

import modalmorph as mm  # noqa: E402
from modalmorph import synthetic  # noqa: E402
from bench_core import bare_eigensolve  # noqa: E402
from test_transitions import dimpled_pair  # noqa: E402
from cases import shape_pairs  # noqa: E402

STAGES = ("model", "modes", "matching", "dynamics", "metrics")


#: Real paper-size cases of bench/cases.py (issue 9).
REAL_CASES = ("sunnybrook-hf-s3-paper", "cap-endo-paper")


def cases():
    yield "dimpled limacon", *dimpled_pair()
    yield from shape_pairs(REAL_CASES)
    c = synthetic.contour_pair(60, 48, seed=1)
    yield "synthetic contour", c.source, c.target
    c = synthetic.contour_pair(200, 170, seed=1)
    yield "synthetic contour", c.source, c.target
    s = synthetic.surface_pair(120, 100, seed=1)
    yield "synthetic surface", s.source, s.target
    s = synthetic.surface_pair(200, 170, seed=1)
    yield "synthetic surface", s.source, s.target


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    print("| case | nodes | element | " + " | ".join(f"{s} s" for s in STAGES)
          + " | morph s | cpu s | bare eigh s | ratio | frames | < 0.1 s | drag s |")
    print("|---|---|---|" + "---|" * (len(STAGES) + 7))
    for name, S, T in cases():
        for element in ("sclaroff", "axial"):
            mm.morph(S, T, element=element)                      # warm caches and imports
            best, cpu, stages = float("inf"), float("inf"), {}
            for _ in range(args.repeat):
                t0, c0 = time.perf_counter(), time.process_time()
                m = mm.morph(S, T, element=element)
                seconds = time.perf_counter() - t0
                cpu = min(cpu, time.process_time() - c0)
                if seconds < best:
                    best, stages = seconds, m.timings
            bare = min(bare_eigensolve(S, element)[0] for _ in range(args.repeat))
            drag = _drag(S, T, element, args.repeat)
            print(f"| {name} | {S.n}/{T.n} | {element} | "
                  + " | ".join(f"{stages.get(s, 0.0):.4f}" for s in STAGES)
                  + f" | {best:.4f} | {cpu:.4f} | {bare:.4f} | {best / bare:.1f} | {len(m.times)} | "
                  f"{'yes' if best < 0.1 else 'no'} | {drag:.4f} |", flush=True)


def _drag(S, T, element: str, repeat: int) -> float:
    """Least wall time of a Morpher's re-solve after the damping changed (models and
    correspondence reused)."""
    morpher = mm.Morpher()
    morpher.morph(S, T, element=element)
    best = float("inf")
    for i in range(repeat):
        t0 = time.perf_counter()
        morpher.morph(S, T, element=element, damping=(0.5 + 0.01 * i, 1.0))
        best = min(best, time.perf_counter() - t0)
    return best


if __name__ == "__main__":
    main()
