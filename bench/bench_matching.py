"""The matching stage's two measured rules: the turned starts' screen and the E-step's cut-off.

    python bench/bench_matching.py [--repeat N]

Per case and element (the paper-size cases of bench/bench_interactive.py, CAP endocardium ED -> ES
and the synthetic pairs):
Hungarian assignments per modal match with the screen (``matching.SCREEN_ITERATIONS`` alternations
per turned start, the best resumed) and with every start run to convergence, and whether both pick
the same start with the same matches (``docs/correspondence.md`` section 1); and the objective of
the best turned start after the screen, and of that start run to convergence, over the given
orientation's (a screened start resumes only when already below the given one).  Then one E-step's
exponential on the coarse posterior at the end of the registration's first path (CAP endocardium
120 -> 107, the exponents of a late EM): numpy's exp of every entry against ``refine._exp`` (only the
entries above ``EXP_CUTOFF``), the least process time of N runs (section 2, E-step).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.distance import cdist

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python"))
sys.path.insert(0, str(REPO / "bench"))

from modalmorph import synthetic  # noqa: E402
from cases import shape_pairs  # noqa: E402
from modalmorph.correspond import matching, refine  # noqa: E402
from modalmorph.options import make_options  # noqa: E402
from modalmorph.pipeline import _build, _match, default_match_modes  # noqa: E402


def pairs():
    """(name, source, target): the real paper-size cases when their data is here, synthetic pairs."""
    yield from shape_pairs(("sunnybrook-hf-s3-paper", "cap-endo-paper", "cap-endo-ed-es"))
    c = synthetic.contour_pair(60, 48, seed=1)
    yield "synthetic contour 60/48", c.source, c.target
    s = synthetic.surface_pair(120, 100, seed=1)
    yield "synthetic surface 120/100", s.source, s.target


def counted(run):
    """run() and the number of assignments it solved."""
    calls = [0]
    assign = matching.assign

    def counting(Z, rule):
        calls[0] += 1
        return assign(Z, rule)

    matching.assign = counting
    try:
        out = run()
    finally:
        matching.assign = assign
    return out, calls[0]


def screen_row(name, S, T, element):
    """One table row: assignments screened / every start, same start and matches."""
    models = _build(S, T, make_options(element=element), None, {})
    count = default_match_modes(models.modes1, models.modes2, models.X1.shape[1], element)
    F1, l1 = matching.features(models.modes1, count)
    F2, l2 = matching.features(models.modes2, count)
    runs = matching.blocks(l1, l2)
    args = (models.X1, models.X2, F1, F2, runs)
    got, screened = counted(lambda: matching.best_alternation(*args, "global", 4.0))

    def every():
        return [matching.alternate(*args, start, "global", 4.0, matching.MAX_ITERATIONS)
                for start in matching.start_rotations(models.X1)]

    full, unscreened = counted(every)
    scores = [matching._objective(r[0]) for r in full]
    turned = 1 + int(np.argmin(scores[1:]))
    want = turned if scores[turned] < (1.0 - matching.ORIENTATION_MARGIN) * scores[0] else 0
    same = (got[-1]["start"] == want and np.array_equal(got[1], full[want][1])
            and np.array_equal(got[2], full[want][2]))
    # The turned starts' objectives after the screen's alternations, and the best one's when run
    # to convergence (where its resume would end), each over the given orientation's.
    cut = [matching._objective(matching.alternate(*args, start, "global", 4.0,
                                                  matching.SCREEN_ITERATIONS, assign_last=False)[0])
           for start in matching.start_rotations(models.X1)[1:]]
    best = 1 + int(np.argmin(cut))
    return (f"| {name} | {element} | {len(scores)} | {screened} | {unscreened} | {got[-1]['start']} | "
            f"{'yes' if same else '**no**'} | {cut[best - 1] / scores[0]:.3f} | "
            f"{scores[best] / scores[0]:.3f} |")


def late_exponents(S, T) -> np.ndarray:
    """The shifted exponents (n2, n1) of a coarse E-step at the end of the registration's first
    path (modes free from the start), at its final positions and sigma^2."""
    ends = []
    register = refine.register

    def keeping(*a, **k):
        reg = register(*a, **k)
        ends.append((reg.positions, a[1], reg.sigma2))
        return reg

    refine.register = keeping
    try:
        models = _build(S, T, make_options(), None, {})
        _match(models, make_options(), None, {})
    finally:
        refine.register = register
    Y, Z, sigma2 = ends[0]
    e = cdist(Z, Y, "sqeuclidean") * (-0.5 / sigma2)
    return e - e.max(axis=1, keepdims=True)


def least(run, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.process_time()
        for _ in range(20):
            run()
        best = min(best, (time.process_time() - t0) / 20)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    print("| pair | element | starts | assignments, screened | every start to convergence | "
          "start kept | same start and matches | best screened start / given | it converged / "
          "given |")
    print("|---|---|---|---|---|---|---|---|---|")
    real = {}
    for name, S, T in pairs():
        real[name] = (S, T)
        for element in ("sclaroff", "axial"):
            print(screen_row(name, S, T, element), flush=True)
    if "cap-endo-paper" in real:
        x = late_exponents(*real["cap-endo-paper"])
        live = np.count_nonzero(x >= refine.EXP_CUTOFF)
        full = least(lambda: np.exp(x), args.repeat)
        cut = least(lambda: refine._exp(x), args.repeat)
        print(f"\nE-step exponential, CAP endocardium, end of the first path: {x.size} entries, {live} above "
              f"EXP_CUTOFF; np.exp of all {full * 1e3:.3f} ms, refine._exp {cut * 1e3:.3f} ms")


if __name__ == "__main__":
    main()
