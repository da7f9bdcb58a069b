"""Scale benchmark: full-resolution 3D surface pairs, match + a 20-frame morph, per path.

    python bench/bench_scale.py [--sizes 2000 10000 100000] [--paths sclaroff axial]
                                [--cpd-python PY] [--cpd-size 10000] [--cpd-iterations 100]
                                [--cpd-seconds 3600]

Every run is a fresh subprocess, so its peak resident memory (ru_maxrss) is its own.  Pairs are
``modalmorph.synthetic.surface_pair(n, 0.9 n)``: two different samplings of one smooth closed
surface, the target warped, scaled and turned 30 degrees, with known correspondences.

Accuracy is the angle (radians, on the underlying sphere) between a source vertex's true and found
partner: "modal" for the modal matches (on the reduced Sclaroff path, the sampled model nodes
only), "morph" for every vertex (its nearest target vertex once the morph has carried it to its
final frame).  "precision" is the share of errors below TOLERANCE_RAD.  "final distance" is the last
frame's mean symmetric distance to the target over its bounding-box diagonal.

The pycpd comparison runs deformable CPD (Myronenko & Song) on the ``--cpd-size`` pair with the
Python given by ``--cpd-python`` (a venv with numpy, scipy and pycpd:
``python3 -m venv /tmp/bench-venv && /tmp/bench-venv/bin/pip install numpy scipy pycpd``); it is
skipped, with a note, when that Python has no pycpd.  Its correspondence is each source point's
nearest target point after registration.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: Angular error below which a correspondence counts as right (about 3 mesh spacings at 10,000).
TOLERANCE_RAD = 0.1


def _errors(pair, target_index):
    import numpy as np
    from modalmorph.synthetic import correspondence_angles
    ang = correspondence_angles(pair, np.asarray(target_index))
    ang = ang[np.isfinite(ang)]
    return {"median_rad": float(np.median(ang)), "precision": float(np.mean(ang <= TOLERANCE_RAD)),
            "count": int(ang.size)}


def _morph_partners(frames_last, target_points):
    from scipy.spatial import cKDTree
    return cKDTree(target_points).query(frames_last)[1]


def worker_modalmorph(n: int, element: str) -> dict:
    """One ModalMorph run (in this process): stage times, memory, accuracy."""
    import resource
    import time

    import modalmorph as mm
    from modalmorph.synthetic import surface_pair
    pair = surface_pair(n, int(0.9 * n), seed=0)
    t0 = time.perf_counter()
    result = mm.morph(pair.source, pair.target, element=element, frames=21)
    total = time.perf_counter() - t0
    return {"n": n, "n_target": pair.target.n, "path": f"{element} ({result.params['scale_used']})",
            "total_s": total, "timings": result.timings, "frames": int(len(result.times)),
            "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "modal": _errors(pair, result.match.target_index),
            "morph": _errors(pair, _morph_partners(result.frames[-1], pair.target.points)),
            "final_mean_distance": float(result.metrics["mean_distance"][-1])}


class _OverBudget(Exception):
    """Raised from pycpd's callback once the time budget is spent."""


def worker_cpd(n: int, iterations: int, seconds: float) -> dict:
    """One pycpd deformable registration (in this process), stopped after ``iterations`` or once
    ``seconds`` have passed (its state at that iteration is scored); progress goes to stderr."""
    import resource
    import time

    from pycpd import DeformableRegistration

    from modalmorph.synthetic import surface_pair
    pair = surface_pair(n, int(0.9 * n), seed=0)
    done = [0]
    t0 = time.perf_counter()

    def progress(iteration, error, X, Y):
        done[0] = iteration
        print(f"cpd iteration {iteration}: {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
        if time.perf_counter() - t0 > seconds:
            raise _OverBudget

    reg = DeformableRegistration(X=pair.target.points, Y=pair.source.points, max_iterations=iterations)
    try:
        reg.register(progress)
        state = "converged" if reg.diff <= reg.tolerance else "iteration limit"
    except _OverBudget:
        state = f"stopped at the {seconds:g} s budget"
    total = time.perf_counter() - t0
    return {"n": n, "n_target": pair.target.n, "path": f"pycpd deformable ({done[0]} iterations, {state})",
            "total_s": total, "timings": {}, "frames": 0,
            "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "modal": None, "morph": _errors(pair, _morph_partners(reg.TY, pair.target.points)),
            "final_mean_distance": float("nan")}


def run(python: str, *args: str) -> dict | None:
    """Run this script's worker in a fresh ``python`` (its stderr shown as it goes); its JSON
    result, or None on failure."""
    env = dict(os.environ, PYTHONPATH=str(REPO / "python"))
    proc = subprocess.run([python, __file__, "--worker", *args], stdout=subprocess.PIPE, text=True, env=env)
    if proc.returncode != 0:
        sys.stderr.write(f"run {' '.join(args)} failed (exit code {proc.returncode}, see above)\n")
        return None
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _fmt(acc) -> str:
    return "–" if acc is None else f"{acc['median_rad']:.3f} / {acc['precision']:.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[2000, 10000, 100000])
    parser.add_argument("--paths", nargs="+", default=["sclaroff", "axial"], choices=["sclaroff", "axial"])
    parser.add_argument("--cpd-python", default="/tmp/bench-venv/bin/python")
    parser.add_argument("--cpd-size", type=int, default=10000)
    parser.add_argument("--cpd-iterations", type=int, default=100)
    parser.add_argument("--cpd-seconds", type=float, default=3600.0,
                        help="time budget of the pycpd run; its state when the budget runs out is scored")
    parser.add_argument("--worker", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        kind, n, extra = args.worker[0], int(args.worker[1]), args.worker[2:]
        out = (worker_cpd(n, int(extra[0]), float(extra[1])) if kind == "cpd"
               else worker_modalmorph(n, extra[0]))
        print(json.dumps(out))
        return
    print("| vertices (src/tgt) | path | model s | modes s | matching s | dynamics s | total s | "
          "peak MB | modal median rad / precision | morph median rad / precision | final distance |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    rows = []
    for element in args.paths:
        for n in args.sizes:
            r = run(sys.executable, "modalmorph", str(n), element)
            if r is None:
                continue
            rows.append(r)
            t = r["timings"]
            print(f"| {r['n']}/{r['n_target']} | {r['path']} | {t['model']:.1f} | {t['modes']:.1f} | "
                  f"{t['matching']:.1f} | {t['dynamics']:.1f} | {r['total_s']:.1f} | {r['peak_mb']:.0f} | "
                  f"{_fmt(r['modal'])} | {_fmt(r['morph'])} | {r['final_mean_distance']:.4f} |", flush=True)
    for element in args.paths:
        mine = sorted((r for r in rows if r["path"].startswith(element)), key=lambda r: r["n"])
        if len(mine) >= 2:
            a, b = mine[-2], mine[-1]
            slope = math.log(b["total_s"] / a["total_s"]) / math.log(b["n"] / a["n"])
            print(f"\n{element}: cost grows as n^{slope:.2f} from {a['n']} to {b['n']} vertices")
    try:
        found = subprocess.run([args.cpd_python, "-c", "import pycpd"], capture_output=True).returncode == 0
    except OSError:
        found = False
    if not found:
        print(f"\npycpd comparison skipped: {args.cpd_python} has no pycpd (see the docstring)")
        return
    cpd = run(args.cpd_python, "cpd", str(args.cpd_size), str(args.cpd_iterations), str(args.cpd_seconds))
    ours = [r for r in rows if r["n"] == args.cpd_size]
    if cpd is None:
        return
    print(f"\n| {args.cpd_size} vertices | total s | peak MB | morph median rad / precision | speed-up |")
    print("|---|---|---|---|---|")
    print(f"| {cpd['path']} | {cpd['total_s']:.1f} | {cpd['peak_mb']:.0f} | {_fmt(cpd['morph'])} | 1 |")
    for r in ours:
        print(f"| ModalMorph {r['path']} | {r['total_s']:.1f} | {r['peak_mb']:.0f} | {_fmt(r['morph'])} | "
              f"{cpd['total_s'] / r['total_s']:.1f} |")


if __name__ == "__main__":
    main()
