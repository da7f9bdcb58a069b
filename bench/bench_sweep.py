"""Correspondence on many unseen variants of the real shapes: ModalMorph against the main peers.

    bench/.venv/bin/python bench/bench_sweep.py [--count N] [--seed S] [--peers NAME ...]
                                                [--element sclaroff|axial] [--kinds KIND ...]

``bench/bench_correspondence.py`` holds 13 fixed cases; a matcher tuned on them can still fail on
the next real pair.  This sweep draws N cases (default 40) from a seeded generator, each a fresh
combination that no test or constant was tuned on:

* a real shape: one of the 32 shipped Sunnybrook endocardial contours (2 patients, 8 slices, ED
  and ES; CC0), the CAP mean LV endocardium or epicardium ED -> ES or ES -> ED (real motion; GPL-2,
  read from ``../shared/data``, skipped when absent), or the LV lofted from a Sunnybrook ED stack;
* a smooth warp (twist up to 12 degrees on surfaces, bend up to 0.08, sinusoids up to 0.06 of
  the half-length), a rotation of 0-30 degrees about a random axis, a scale of 0.85-1.15 and a
  shift up to 0.15 of the half-length;
* independent resamplings of both sides: contours 28-160 points, the other side 0.8-1.2 times
  as many, at random phases; surfaces 100-700 vertices (CAP) or 300-900 (lofted LV).

The truth is carried through the construction exactly as in ``bench/cases.py``.  Every case is
matched by ModalMorph (defaults) and by the peers (default: nearest point after centring and
scaling, pycpd rigid and affine, probreg's rigid GMMReg, open3d's
point-to-plane ICP; ``--peers`` takes their names in ``bench/peers.py``), scored by ``Case.score`` (precision within 1.5
median target spacings).  Printed: one row per case, then a summary: cases where ModalMorph is at
least as precise as the best peer, its losses by more than 0.05, the median and the sum of each
method's precision.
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

import cases as C  # noqa: E402
from bench_correspondence import modalmorph_positions, peer_positions  # noqa: E402
import peers as P  # noqa: E402

DEFAULT_PEERS = ("nearest point (centred, scaled)", "pycpd rigid", "pycpd affine",
                 "probreg GMMReg rigid", "open3d ICP point-to-plane")
SUNNYBROOK_CASES = ("SC-HF-I-07", "SC-N-02")


def _warp(rng: np.random.Generator, dim: int, seed: int) -> C.Warp:
    return C.Warp(twist_deg=float(rng.uniform(0.0, 12.0)) if dim == 3 else 0.0,
                  bend=float(rng.uniform(0.0, 0.08)), amplitude=float(rng.uniform(0.0, 0.06)),
                  seed=seed)


def _pose(rng: np.random.Generator, seed: int) -> C.Pose:
    return C.Pose(angle_deg=float(rng.uniform(0.0, 30.0)), scale=float(rng.uniform(0.85, 1.15)),
                  shift=float(rng.uniform(0.0, 0.15)), seed=seed)


def _kind(rng: np.random.Generator) -> str:
    """A case's kind, the first draw of its generator."""
    return str(rng.choice(["contour", "contour", "cap", "lofted"]))


def case_kind(number: int, seed: int = 2026) -> str:
    """The kind of case ``number`` of the sweep ``seed`` ('contour', 'cap' or 'lofted'), without
    building it (its data are not read)."""
    return _kind(np.random.default_rng([seed, number]))


def draw_case(number: int, seed: int = 2026) -> C.Case:
    """Case ``number`` of the sweep ``seed``: each from its own generator, so a case does not
    depend on the others or on which data are present (raises :class:`cases.CaseUnavailable`
    without its data)."""
    rng = np.random.default_rng([seed, number])
    kind = _kind(rng)
    seed = int(rng.integers(2 ** 31))                  # the warp's waves, the pose's axis
    if kind == "contour":
        who, slice_no = str(rng.choice(SUNNYBROOK_CASES)), int(rng.integers(1, 9))
        phase = str(rng.choice(["ED", "ES"]))
        full = C.sunnybrook_contour(who, slice_no, phase)
        n1 = int(rng.integers(28, 161))
        n2 = max(12, int(round(n1 * rng.uniform(0.8, 1.2))))
        name = f"{number:02d} Sunnybrook {who} s{slice_no} {phase} {n1}->{n2}"
        return C.contour_case(name, full, n1, n2, _warp(rng, 2, seed), _pose(rng, seed),
                              (float(rng.uniform(0, 1)), float(rng.uniform(0, 1))),
                              "Sunnybrook contour", C.SUNNYBROOK_DATA, symmetric=True)
    if kind == "cap":
        wall = str(rng.choice(["endo", "epi"]))
        a, b = ("ED", "ES") if rng.uniform() < 0.5 else ("ES", "ED")
        pa, tris = C.cap_surface(a, wall)
        pb, _ = C.cap_surface(b, wall)
        n1 = int(rng.integers(100, 701))
        n2 = int(round(n1 * rng.uniform(0.8, 1.2)))
        name = f"{number:02d} CAP {wall} {a}->{b} {n1}->{n2}"
        return C.surface_case(name, pa, pb, tris, n1, n2, _warp(rng, 3, seed), _pose(rng, seed),
                              "CAP mean LV", C.CAP_DATA, symmetric=True)
    P3, tris = C.sunnybrook_lv(str(rng.choice(SUNNYBROOK_CASES)))
    n1 = int(rng.integers(300, 901))
    n2 = int(round(n1 * rng.uniform(0.8, 1.2)))
    name = f"{number:02d} lofted LV {n1}->{n2}"
    return C.surface_case(name, P3, P3, tris, n1, n2, _warp(rng, 3, seed), _pose(rng, seed),
                          "Sunnybrook lofted LV", C.SUNNYBROOK_DATA, symmetric=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=40)
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--peers", nargs="*", default=list(DEFAULT_PEERS), choices=sorted(P.PEERS),
                        help="peers to run beside ModalMorph (none: ModalMorph alone)")
    parser.add_argument("--element", choices=("sclaroff", "axial"), default=None,
                        help="ModalMorph's element (default: the engine's)")
    parser.add_argument("--kinds", nargs="*", choices=("contour", "cap", "lofted"),
                        default=["contour", "cap", "lofted"],
                        help="kinds of case drawn that are run (the others are skipped; the draws "
                             "are the same)")
    args = parser.parse_args()
    P.preimport()
    methods = ["modalmorph"] + list(args.peers)
    print("| case | " + " | ".join(methods) + " | ModalMorph s | ModalMorph - best peer |")
    print("|---|" + "---|" * (len(methods) + 2))
    scores: dict[str, list[float]] = {m: [] for m in methods}
    gaps = []
    for number in range(args.count):
        if case_kind(number, args.seed) not in args.kinds:
            continue
        try:
            case = draw_case(number, args.seed)
        except C.CaseUnavailable as why:
            print(f"skipped case {number}: {why}", file=sys.stderr)
            continue
        t0 = time.process_time()
        row = {"modalmorph": case.score(modalmorph_positions(case, None, element=args.element)[0])
               ["precision"]}
        seconds = time.process_time() - t0
        for peer in args.peers:
            row[peer] = case.score(peer_positions(case, peer)[0])["precision"]
        for m in methods:
            scores[m].append(row[m])
        gap = row["modalmorph"] - max([row[p] for p in args.peers], default=0.0)
        gaps.append((gap, case.name))
        print(f"| {case.name} | " + " | ".join(f"{row[m]:.3f}" for m in methods)
              + f" | {seconds:.2f} | {f'{gap:+.3f}' if args.peers else '-'} |", flush=True)
    if not gaps:
        return
    g = np.array([x for x, _ in gaps])
    if args.peers:
        print(f"\nModalMorph at least as precise as the best peer on {np.count_nonzero(g >= 0)} of "
              f"{len(g)} cases; behind it by more than 0.05 on {np.count_nonzero(g < -0.05)}: "
              + (", ".join(f"{n} ({x:+.3f})" for x, n in sorted(gaps) if x < -0.05) or "none"))
    print("median precision: " + ", ".join(f"{m} {np.median(scores[m]):.3f}" for m in methods))
    print("sum of precision: " + ", ".join(f"{m} {np.sum(scores[m]):.3f}" for m in methods))


if __name__ == "__main__":
    main()
