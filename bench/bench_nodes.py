"""The reduced Sclaroff path's node count on unseen large surfaces: precision and CPU time.

    bench/.venv/bin/python bench/bench_nodes.py [--count N] [--seed S] [--nodes D 600 500 ...]

Shapes of 2,000 vertices or more are modelled on ``nodes`` farthest-point samples per shape
(:data:`modalmorph.scale.DEFAULT_NODES`, 800 in 3D).  Fewer nodes make the modes and the modal
matching cheaper (the eigensolves grow as nodes^3); whether the correspondence survives is measured
here on N drawn cases (default 16), none of which a constant was tuned on: a real surface (the
Sunnybrook LV lofted from either patient's ED stack, fsaverage5 white -> pial or pial -> inflated,
Conte69's midthickness; the data of ``bench/cases.py``), 2,000-5,000 source vertices and 0.8-1.2
times as many on the target, decimated independently, with ``bench/bench_sweep.py``'s smooth warp
(none on pial -> inflated, a real large deformation already) and pose.  Each case is matched by
``modalmorph.match`` at every node count asked for ("D": the default), scored by ``Case.score``
(precision within 1.5 median target spacings).  Printed: one row per case (precision and CPU s per
node count), then per node count the median precision, the losses by more than 0.05 against the
default and the CPU time against the default's (least of the case's one run; the same machine,
one thread).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python"))
sys.path.insert(0, str(REPO / "bench"))

import modalmorph as mm  # noqa: E402
import cases as C  # noqa: E402
from bench_sweep import SUNNYBROOK_CASES, _pose, _warp  # noqa: E402

KINDS = ("lofted", "white-pial", "pial-inflated", "conte69")


def draw_case(number: int, seed: int) -> C.Case:
    """Case ``number`` of the draw ``seed``, from its own generator (raises
    :class:`cases.CaseUnavailable` without its data)."""
    rng = np.random.default_rng([seed, 900 + number])
    kind = str(rng.choice(KINDS))
    wave = int(rng.integers(2 ** 31))
    n1 = int(rng.integers(2000, 5001))
    n2 = int(round(n1 * rng.uniform(0.8, 1.2)))
    warp, pose = _warp(rng, 3, wave), _pose(rng, wave)
    if kind == "lofted":
        who = str(rng.choice(SUNNYBROOK_CASES))
        pa, tris = C.sunnybrook_lv(who)
        pb, notes, data = pa, f"Sunnybrook {who} lofted LV", C.SUNNYBROOK_DATA
    elif kind == "conte69":
        pa, tris = C.conte69()
        pb, notes, data = pa, "Conte69 midthickness", C.CONTE_DATA
    else:
        a, b = ("white", "pial") if kind == "white-pial" else ("pial", "infl")
        pa, tris = C.fsaverage5(a)
        pb, _ = C.fsaverage5(b)
        notes, data = f"fsaverage5 {a} -> {b}", C.FSAVERAGE_DATA
        if kind == "pial-inflated":
            warp = C.Warp()
    return C.surface_case(f"{number:02d} {kind} {n1}->{n2}", pa, pb, tris, n1, n2, warp, pose,
                          notes, data)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=16)
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--nodes", nargs="+", default=["D", "600", "500"],
                        help="node counts to compare ('D': the default)")
    args = parser.parse_args()
    counts = [None if n == "D" else int(n) for n in args.nodes]
    labels = ["default" if n is None else str(n) for n in counts]
    print("| case | " + " | ".join(f"{x} precision | {x} cpu s" for x in labels) + " |")
    print("|---|" + "---|---|" * len(counts))
    rows = []
    for number in range(args.count):
        try:
            case = draw_case(number, args.seed)
        except C.CaseUnavailable as why:
            print(f"| {number:02d} | skipped: {why} |", flush=True)
            continue
        row = []
        for n in counts:
            t0 = time.process_time()
            m = mm.match(case.source, case.target, **({} if n is None else {"nodes": n}))
            seconds = time.process_time() - t0
            row.append((case.score(np.asarray(m.positions, dtype=np.float64))["precision"], seconds))
        rows.append(row)
        print(f"| {case.name} | " + " | ".join(f"{p:.4f} | {s:.2f}" for p, s in row) + " |", flush=True)
    if not rows:
        return
    table = np.array(rows)                                # (cases, counts, 2)
    print("\n| nodes | median precision | losses > 0.05 against the first | CPU time against the first |")
    print("|---|---|---|---|")
    for k, label in enumerate(labels):
        losses = int(np.count_nonzero(table[:, k, 0] < table[:, 0, 0] - 0.05))
        ratio = float(np.sum(table[:, k, 1]) / np.sum(table[:, 0, 1]))
        print(f"| {label} | {np.median(table[:, k, 0]):.4f} | {losses} | {ratio:.2f} |")


if __name__ == "__main__":
    main()
