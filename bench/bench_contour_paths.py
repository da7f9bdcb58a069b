"""The registration's third contour path and the rule that keeps it (``refine.CONGRUENT_ENERGY``).

    python bench/bench_contour_paths.py [--seeds GROUP ...] [--no-real] [--no-surfaces]
                                        [--repeats N] [--no-timing]

A contour's registration (:func:`modalmorph.correspond.refine.register_vertices`) runs two EM
paths from its start and keeps the one with the smaller sigma^2 against the whole contour (or a
fourth path, the similarity-first path run against the whole contour from the start, where it
dominates them: :func:`modalmorph.correspond.refine._dominates`; the rules here leave that choice
as shipped); a third path, the similarity without the rotation prior and then the modes
(:func:`modalmorph.correspond.refine._similarity_first` with no prior), replaces it only when
:func:`modalmorph.correspond.refine._kept` says so: its elastic energy w^T Lambda w below
``CONGRUENT_ENERGY`` and its sigma^2 below (1 - ``FREE_SPIN_MARGIN``) of the other's.  This bench
runs every path once per pair through the package's own functions (the models and modal matches of
:func:`modalmorph.pipeline._build` and ``_match`` with ``refine='none'``, then the steps of
:func:`modalmorph.correspond.vertices.refined_vertices`), applies each rule below to the same paths
with ``refine._kept(held, free, lam, margin, energy)``, and finishes each choice as the package does
(the fine stage, the projection onto the target's cells without folding).  The shipped rule's
positions are checked to equal :func:`modalmorph.match`'s bit for bit.

Printed:

1. per rule, the sum of precision (``Case.score``) of the drawn contours of each ``--seeds`` group
   (a group: ``S``, ``A-B``, ``A,B,...``; ``bench+S`` adds the five contour cases of
   ``bench/cases.py``; contours of ``bench/bench_sweep.py``'s draws only) with the number of
   contours more than 0.005 lower than with the third path never kept, and on the real one-frame
   Sunnybrook slices (both patients' 16 ED/ES pairs, ED -> ES and ES -> ED, Sclaroff's element and
   bars: 64 runs; the truth is about no turn) the runs turned more than a degree further than
   without the third path, the largest turn (of ``fit_similarity(source, positions)``) and the
   runs whose turn changed at all;
2. the contours where the energy test with and without the margin differ;
3. the third path's fit: its sigma^2 over the kept one's and its energy, on the drawn contours it
   gains on with a lower sigma^2 (and those it lifts from below 0.5 to 1.00), on every real run,
   and on the three real slices whose turn docs/correspondence.md quotes;
4. the CAP surfaces (``cap-endo-ed-es``, ``cap-endo-paper``, ``cap-epi-ed-es``; CAP data as in
   ``bench/cases.py``), whose registration keeps two paths, against the third path's final fit in
   their place (skipped with ``--no-surfaces``);
5. the CPU seconds (``process_time``, least of ``--repeats``) of :func:`modalmorph.match` as
   shipped and of the same match without the third path, on the first group and on each of its
   five bench contours (skipped with ``--no-timing``).

The default groups, ``bench+2026 bench+7 11-13 21-30`` (283 contours; the table of
docs/correspondence.md, *Contours turned 12-27 degrees*), take about 2 minutes of one core;
``--seeds bench+2026 bench+7`` about 1.  Run with OMP_NUM_THREADS=1.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Optional

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python"))
sys.path.insert(0, str(REPO / "bench"))

import cases as C  # noqa: E402
from bench_sweep import case_kind, draw_case  # noqa: E402
import modalmorph as mm  # noqa: E402
from modalmorph import pipeline  # noqa: E402
from modalmorph.correspond import refine, vertices  # noqa: E402
from modalmorph.correspond.matching import rotation_angle  # noqa: E402
from modalmorph.geometry import fit_similarity  # noqa: E402
from modalmorph.options import make_options  # noqa: E402
from modalmorph.shape import Shape  # noqa: E402

BENCH_CONTOURS = ("synthetic-contour", "sunnybrook-hf-s3-paper", "sunnybrook-hf-s3",
                  "sunnybrook-n-s5", "sunnybrook-hf-s7")
SURFACES = ("cap-endo-ed-es", "cap-endo-paper", "cap-epi-ed-es")
REAL = (("SC-HF-I-07", range(1, 9)), ("SC-N-02", range(2, 10)))
#: The rules: (label, margin, energy) for ``refine._kept``; None: the third path never kept.
RULES = (("never (before)", None, None),
         ("sigma^2 lower at all", 0.0, np.inf),
         ("sigma^2 lower by > 2 %", 0.02, np.inf),
         ("sigma^2 lower by > 5 %", 0.05, np.inf),
         ("sigma^2 lower by > 10 %", 0.10, np.inf),
         ("sigma^2 lower by > 20 %", 0.20, np.inf),
         (f"energy < {refine.CONGRUENT_ENERGY:g} and sigma^2 lower at all", 0.0,
          refine.CONGRUENT_ENERGY),
         (f"**energy < {refine.CONGRUENT_ENERGY:g} and sigma^2 lower by > 0.5 %** (shipped)",
          refine.FREE_SPIN_MARGIN, refine.CONGRUENT_ENERGY),
         ("energy < 0.0015 and sigma^2 lower by > 0.5 % (before)", refine.FREE_SPIN_MARGIN, 0.0015),
         (f"energy < {refine.CONGRUENT_ENERGY:g} and sigma^2 lower by > 2 %", 0.02,
          refine.CONGRUENT_ENERGY),
         ("always", -np.inf, np.inf))
SHIPPED = RULES[7]
NO_MARGIN = RULES[6]


@dataclass
class Pair:
    """A pair's validated shapes and registration inputs (:func:`vertices.registration_inputs`)."""

    source: Shape
    target: Shape
    inputs: vertices.RegistrationInputs


def pair(source: Shape, target: Shape, **options) -> Pair:
    """The models and modal matches of :func:`modalmorph.match` (``refine='none'`` stops it
    before the registration) and the registration's inputs formed from them."""
    opts = make_options(**options)
    S, T = pipeline.prepare_shapes(source, target, opts.dim)
    models = pipeline._build(S, T, opts, None, {})
    match, modal = pipeline._match(models, make_options(**dict(options, refine="none")), None, {})
    start = pipeline.registration_start(models, match, modal, opts)
    inputs = vertices.registration_inputs(
        S, T, models.frame1, models.modes1, start.index,
        models.X1 if models.nodes1 is not None else None, models.sigma,
        start.objective, start.given, start.spin)
    return Pair(S, T, inputs)


def coarse_paths(p: Pair, samples: dict, third: bool) -> list:
    """:func:`refine.coarse_paths` of every start of the pair ``p``."""
    q = p.inputs
    return [refine.coarse_paths(q.V1, q.V2, q.Phi, q.lam, start, q.normals, q.between, samples,
                                third=third) for start in q.starts]


def surface_third(p: Pair, start, samples: dict) -> refine.Registration:
    """The third path of a surface pair from ``start`` (the package runs it on contours only):
    :func:`refine._similarity_first` without a rotation prior on the coarse samples."""
    q = p.inputs
    X, Z, P, coarse, sigma2 = refine.coarse_inputs(q.V1, q.V2, q.Phi, start, q.normals, samples, {})
    return refine._similarity_first(X, Z, P, q.lam, start, sigma2, coarse, 0.0)[1]


def chosen(p: Pair, paths: list, samples: dict, keep: Callable) -> np.ndarray:
    """The positions (target unit) when ``keep(held, free)`` picks each start's coarse
    registration, finished as :func:`vertices.refined_vertices` does."""
    q = p.inputs
    regs = [refine.fine_stage(q.V1, q.V2, q.Phi, q.lam,
                              replace(keep(c.held, c.free), iterations=c.iterations), q.normals,
                              samples) for c in paths]
    kept = vertices.kept_start(regs, q.chosen, q.V1.shape[1])[0]
    return vertices.matched(p.source, p.target, q, kept)[1]


def rule_keep(p: Pair, margin: Optional[float], energy: Optional[float]) -> Callable:
    """``refine._kept`` with this margin and energy (None: the held path)."""
    if margin is None:
        return lambda held, free: held
    return lambda held, free: refine._kept(held, free, p.inputs.lam, margin, energy)


@dataclass
class Outcome:
    """Per rule label, a pair's result; and the third path's sigma^2 ratio and energy."""

    values: dict
    ratio: float
    energy: float


def evaluate(source: Shape, target: Shape, value: Callable, **options) -> Outcome:
    """Every rule's ``value(positions)`` on one contour pair; the shipped rule's positions checked
    against :func:`modalmorph.match`."""
    p = pair(source, target, **options)
    samples: dict = {}
    paths = coarse_paths(p, samples, third=True)
    out = {}
    for label, margin, energy in RULES:
        pos = chosen(p, paths, samples, rule_keep(p, margin, energy))
        if label == SHIPPED[0]:
            shipped = mm.match(source, target, **options).positions
            if not np.array_equal(pos, shipped):
                raise AssertionError("the bench's shipped rule differs from modalmorph.match: "
                                     "bench/bench_contour_paths.py no longer follows the package")
        out[label] = value(pos)
    held, free = paths[0].held, paths[0].free
    return Outcome(out, free.sigma2 / held.sigma2, refine.elastic_energy(free, p.inputs.lam))


def seed_group(spec: str) -> tuple[list[int], bool]:
    """The seeds of a ``--seeds`` group and whether the bench's contour cases are in it."""
    bench = spec.startswith("bench+")
    spec = spec[6:] if bench else spec
    if "-" in spec:
        a, b = map(int, spec.split("-"))
        return list(range(a, b + 1)), bench
    return [int(s) for s in spec.split(",")], bench


def group_cases(spec: str) -> list[C.Case]:
    """The contour cases of a group: the drawn contours of its seeds (40 draws each)."""
    seeds, bench = seed_group(spec)
    out = []
    for seed in seeds:
        for number in range(40):
            if case_kind(number, seed) != "contour":
                continue
            try:
                out.append(draw_case(number, seed))
            except C.CaseUnavailable as why:
                print(f"skipped {seed}:{number}: {why}", file=sys.stderr)
    return out + ([C.case(n) for n in BENCH_CONTOURS] if bench else [])


def real_pairs():
    """The shipped one-frame Sunnybrook slices: (name, source, target, element), 64 runs."""
    from modalmorph.io.vtkio import read_polydata, shape_from_polydata
    for patient, slices in REAL:
        for i in slices:
            shapes = [shape_from_polydata(read_polydata(C.SUNNYBROOK / patient / "2d" /
                                                        f"slice{i:02d}_{phase}.vtp"), dim=2)
                      for phase in ("ED", "ES")]
            for element in ("sclaroff", "axial"):
                for a, b, direction in ((0, 1, "ED->ES"), (1, 0, "ES->ED")):
                    yield f"{patient} s{i} {element} {direction}", shapes[a], shapes[b], element


def _range(values, fmt: str = "{:.4f}") -> str:
    return "-" if not values else (fmt.format(min(values)) + "-" + fmt.format(max(values)))


def contour_tables(groups: list[str], real: bool) -> None:
    results = {}
    for spec in groups:
        cs = group_cases(spec)
        results[spec] = [evaluate(c.source, c.target, lambda x, c=c: c.score(x)["precision"])
                         for c in cs]
        print(f"group {spec}: {len(cs)} contours", file=sys.stderr, flush=True)
    turns = []
    if real:
        for name, s, t, element in real_pairs():
            turn = lambda x, s=s: rotation_angle(fit_similarity(s.points, x).rotation)  # noqa: E731
            turns.append((name, evaluate(s, t, turn, element=element)))
        print("real slices: 64 runs", file=sys.stderr, flush=True)
    never = RULES[0][0]
    head = [f"{g} ({len(results[g])})" for g in groups]
    if real:
        head += ["real runs turned > 1 deg more", "largest turn", "real runs turned at all"]
    print("| third path kept when | " + " | ".join(head) + " |")
    print("|---|" + "---|" * len(head))
    for label, _, _ in RULES:
        row = []
        for g in groups:
            total = sum(o.values[label] for o in results[g])
            lower = sum(o.values[label] < o.values[never] - 0.005 for o in results[g])
            row.append(f"{total:.2f}" + (f" ({lower} lower)" if lower else ""))
        if real:
            more = [o.values[label] - o.values[never] > 1.0 for _, o in turns]
            changed = [o.values[label] != o.values[never] for _, o in turns]
            row += [str(sum(more)), f"{max(o.values[label] for _, o in turns):.0f} deg",
                    str(sum(changed))]
        print(f"| {label} | " + " | ".join(row) + " |")
    print("\nWhere the energy test without the margin differs from the shipped rule "
          "(the third path's sigma^2 over the kept path's: precision without -> with the margin):")
    for g in groups:
        diff = [f"{o.ratio:.4f}: {o.values[NO_MARGIN[0]]:.3f} -> {o.values[SHIPPED[0]]:.3f}"
                for o in results[g] if o.values[NO_MARGIN[0]] != o.values[SHIPPED[0]]]
        print(f"- {g}: " + ("; ".join(diff) or "none"))
    print("\nThe third path's final fit (sigma^2 over the kept path's; energy w^T Lambda w) on the "
          "contours it gains on (always > never + 0.005) with a lower sigma^2, and on those it lifts "
          "from below 0.5 to 1.00:")
    print("| set | gains | with sigma^2 lower | their sigma^2 ratio | their energy | lifts: energy |")
    print("|---|---|---|---|---|---|")
    for g in groups:
        gains = [o for o in results[g] if o.values["always"] > o.values[never] + 0.005]
        wins = [o for o in gains if o.ratio < 1.0]
        lifts = [o for o in wins if o.values[never] < 0.5 and o.values["always"] >= 0.995]
        print(f"| {g} | {len(gains)} | {len(wins)} | {_range([o.ratio for o in wins], '{:.3f}')} | "
              f"{_range([o.energy for o in wins])} | {_range([o.energy for o in lifts])} |")
    if real:
        ratios, energies = [o.ratio for _, o in turns], [o.energy for _, o in turns]
        print(f"| real slices (64 runs, all) | - | - | {_range(ratios, '{:.3f}')} | "
              f"{_range(energies)} | - |")
        print("\nReal slices, Sclaroff's element, ED -> ES, HF slices 1, 2, 4 (turn in degrees):")
        print("| slice | never | always | sigma^2 ratio | energy |")
        print("|---|---|---|---|---|")
        for name, o in turns:
            if "HF" in name and name.split()[1] in ("s1", "s2", "s4") and "sclaroff ED->ES" in name:
                print(f"| {name} | {o.values[never]:.1f} | {o.values['always']:.1f} | "
                      f"{o.ratio:.3f} | {o.energy:.4f} |")


def surface_table() -> None:
    print("\nCAP surfaces: the two paths (as shipped) against the third path's fit in their place")
    print("| case | two paths (shipped) | third path in place | its sigma^2 over the kept | "
          "its energy | the kept one's energy |")
    print("|---|---|---|---|---|---|")
    for name in SURFACES:
        try:
            c = C.case(name)
        except C.CaseUnavailable as why:
            print(f"| {name} | skipped: {why} |||||")
            continue
        p = pair(c.source, c.target)
        samples: dict = {}
        paths = [replace(c, free=surface_third(p, start, samples))
                 for c, start in zip(coarse_paths(p, samples, third=True), p.inputs.starts)]
        two = chosen(p, paths, samples, lambda held, free: held)
        if not np.array_equal(two, mm.match(c.source, c.target).positions):
            raise AssertionError("the bench's two paths differ from modalmorph.match on " + name)
        third = chosen(p, paths, samples, lambda held, free: free)
        held, free = paths[0].held, paths[0].free
        lam = p.inputs.lam
        print(f"| {name} | {c.score(two)['precision']:.3f} | {c.score(third)['precision']:.3f} | "
              f"{free.sigma2 / held.sigma2:.4f} | {refine.elastic_energy(free, lam):.4f} | "
              f"{refine.elastic_energy(held, lam):.4f} |", flush=True)


def _least(run: Callable, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.process_time()
        run()
        best = min(best, time.process_time() - t0)
    return best


def without_third(c: C.Case) -> np.ndarray:
    """:func:`modalmorph.match`'s positions with the two paths only (the code before the third)."""
    p = pair(c.source, c.target)
    samples: dict = {}
    paths = coarse_paths(p, samples, third=False)
    return chosen(p, paths, samples, lambda held, free: held)


def timing_table(group: str, repeats: int) -> None:
    cs = group_cases(group)
    rows = []
    for c in cs:
        rows.append((c.name, _least(lambda: mm.match(c.source, c.target), repeats),
                     _least(lambda: without_third(c), repeats)))
    print(f"\nCPU s per match (process_time, least of {repeats}):")
    print("| case | without the third path | as shipped (modalmorph.match) | ratio |")
    print("|---|---|---|---|")
    for name, shipped, before in rows:
        if name in BENCH_CONTOURS:
            print(f"| {name} | {before:.3f} | {shipped:.3f} | {shipped / before:.2f} |")
    before, shipped = sum(r[2] for r in rows), sum(r[1] for r in rows)
    print(f"| {group}: all {len(rows)} contours | {before:.2f} | {shipped:.2f} | "
          f"{shipped / before:.2f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", nargs="+", default=["bench+2026", "bench+7", "11-13", "21-30"],
                        help="groups of sweep seeds: S, A-B or A,B,...; bench+ adds the bench's "
                             "five contour cases")
    parser.add_argument("--no-real", action="store_true", help="skip the real Sunnybrook slices")
    parser.add_argument("--no-surfaces", action="store_true", help="skip the CAP surfaces")
    parser.add_argument("--no-timing", action="store_true", help="skip the CPU times")
    parser.add_argument("--repeats", type=int, default=5, help="timing runs per case (least kept)")
    args = parser.parse_args()
    contour_tables(args.seeds, not args.no_real)
    if not args.no_surfaces:
        surface_table()
    if not args.no_timing:
        timing_table(args.seeds[0], args.repeats)


if __name__ == "__main__":
    main()
