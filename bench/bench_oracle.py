"""What the refinement loses by its similarity: the modal EM with the similarity held at the truth's.

    python bench/bench_oracle.py [--cases NAME ...]

For each ground-truth case of ``bench/cases.py`` (default: all that are available): the precision
and median error (over the target's bounding-box diagonal) of ``modalmorph.match`` with the default
options, and of the same pipeline with its registration replaced by an EM in which the similarity
is *held* at the oracle's - the least-squares similarity of the normalised source onto its true
partners (:func:`modalmorph.geometry.fit_similarity`) - and only the modal amplitudes and sigma^2
are fitted (the E-step, normals and modal M-step of :mod:`modalmorph.correspond.refine`, on its
coarse and then fine samples, from CPD's spread variance).  Also the precision of the oracle
similarity alone (its registered source projected on the target's cells), of the kept fit's
similarity alone and of the identity alone (the shapes' own frames: centred and scaled), the angle
between the kept fit's rotation and the oracle's, and how far the kept similarity places the
source from where the oracle's does (mean over the source vertices, and at the source's centroid
along its first principal axis; target spacings), and the final sigma^2 (normalised units^2)
and elastic energy w^T Lambda w of the kept fit and of the oracle-held one (on a contour the kept
fit's sigma^2 is against the whole contour, its vertices and the points between them, the held
one's against the vertices alone: those two are not comparable).  A what-if, not a
method: the oracle needs the truth.  ``docs/correspondence.md`` ("Measured, not changed") reads
it.

    python bench/bench_oracle.py --own-frame 600 520

runs instead the CAP mean LV's ED -> ES and ES -> ED pairs in their own frame, decimated
independently to N1 and N2 vertices (as ``bench/bench_real.py --decimate``).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Callable

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python"))
sys.path.insert(0, str(REPO / "bench"))

import modalmorph as mm  # noqa: E402
import cases as C  # noqa: E402
from modalmorph.correspond import refine, vertices  # noqa: E402
from modalmorph.correspond.matching import rotation_angle  # noqa: E402
from modalmorph.geometry import Similarity, fit_similarity, frame_of  # noqa: E402


def held_registration(V1: np.ndarray, V2: np.ndarray, Phi: np.ndarray, lam: np.ndarray,
                      sim: Similarity, normals) -> refine.Registration:
    """The modal EM with the similarity ``sim`` held: coarse exact posterior, then (large shapes)
    the fine truncated one, as ``refine.register_vertices`` samples them."""
    w = np.zeros(Phi.shape[2])
    sigma2 = None
    plans = [(refine.COARSE_POINTS, None)]
    if max(V1.shape[0], V2.shape[0]) > refine.COARSE_POINTS:
        plans.append((refine.FIT_POINTS, refine.NEIGHBOURS))
    for points, neighbours in plans:
        a, b = refine._samples(V1, points), refine._samples(V2, points)
        X, Z, P = V1[a], V2[b], Phi[a]
        turned = None if normals is None else (normals[0][a] @ sim.rotation.T, normals[1][b])
        zz = refine.squared_lengths(Z)
        if sigma2 is None:
            sigma2 = refine.spread_variance(sim.apply(X), Z)
        for _ in range(refine.MAX_ITERATIONS):
            Y = sim.apply(X + P @ w)
            P1, PZ, pzz, n_p = refine.e_step(Y, Z, sigma2, refine.OUTLIER, neighbours, turned,
                                             refine.NORMAL_CONCENTRATION, zz)
            if w.size:
                w = refine.m_step_modes(X, P, lam, sim, P1, PZ, sigma2, n_p, refine.STIFFNESS)
            Y = sim.apply(X + P @ w)
            residual = pzz - 2.0 * float(np.sum(PZ * Y)) + float(P1 @ refine.squared_lengths(Y))
            new = max(residual / (n_p * X.shape[1]), refine.SIGMA2_FLOOR)
            done = abs(new - sigma2) <= refine.TOLERANCE * sigma2
            sigma2 = new
            if done:
                break
    c = refine.outlier_constant(sigma2, V1.shape[1], V1.shape[0], V2.shape[0], refine.OUTLIER)
    return refine.Registration(sim.apply(V1 + Phi @ w), sim, w, sigma2, c, 0)


def run(case: C.Case) -> dict:
    """The five scores of one case, the kept rotation's angle from the oracle's, the kept
    similarity's offsets from the oracle's (target spacings), and sigma^2 and the elastic energy
    of the kept and of the oracle-held fit."""
    frame2 = frame_of(case.target.points)
    truth = frame2.apply(case.truth)                          # the target's normalised frame
    register = vertices.register_vertices
    regs, held, seen = [], [], {}

    def keeping(V1, V2, Phi, lam, *args, **kwargs):
        seen["V1"], seen["lam"] = V1, lam
        regs.append(register(V1, V2, Phi, lam, *args, **kwargs))
        return regs[-1]

    def holding(similarity: Callable, modes: bool) -> Callable:
        """The registration with the similarity ``similarity(V1)`` held and the modes fitted (or,
        ``modes`` False, none)."""
        def fixed(V1, V2, Phi, lam, start, normals=None, between=None, **kwargs):
            reg = held_registration(V1, V2, Phi if modes else Phi[:, :, :0],
                                    lam if modes else lam[:0], similarity(V1), normals)
            held.append(reg)
            return reg
        return fixed

    def score(fn: Callable) -> dict:
        vertices.register_vertices = fn
        try:
            m = mm.match(case.source, case.target)
        finally:
            vertices.register_vertices = register
        return case.score(np.asarray(m.positions, dtype=np.float64))

    out = {"current": score(keeping)}
    # The registration the match kept: of the turned start's and the given orientation's after a
    # turned modal start, as refined_vertices keeps it.
    kept = vertices.kept_start(regs, "", case.source.dim)[0]
    out["held"] = score(holding(lambda V1: fit_similarity(V1, truth), True))
    oracle_held = held[-1]
    dim = case.source.dim
    for label, similarity in (("alone", lambda V1: fit_similarity(V1, truth)),
                              ("kept alone", lambda V1: kept.similarity),
                              ("identity alone",
                               lambda V1: Similarity(np.eye(dim), 1.0, np.zeros(dim)))):
        out[label] = score(holding(similarity, False))
    V1, lam = seen["V1"], seen["lam"]
    sim, oracle = kept.similarity, oracle_held.similarity
    out["angle"] = rotation_angle(sim.rotation.T @ oracle.rotation)
    unit = frame2.scale / case.spacing                        # normalised length -> target spacings
    out["offset"] = float(np.mean(np.linalg.norm(sim.apply(V1) - oracle.apply(V1), axis=1))) * unit
    _, axes = np.linalg.eigh(np.cov(V1.T))
    centre = V1.mean(axis=0)
    out["axial"] = abs(float((sim.apply(centre) - oracle.apply(centre)) @ axes[:, -1])) * unit
    for label, reg in (("fit reg", kept), ("fit held", oracle_held)):
        out[label] = (reg.sigma2, refine.elastic_energy(reg, lam))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="*", default=None)
    parser.add_argument("--own-frame", type=int, nargs=2, metavar=("N1", "N2"),
                        help="the CAP walls in their own frame, decimated to N1 and N2 vertices")
    args = parser.parse_args()
    if args.own_frame:
        cases, skipped = C.own_frame_cases(*args.own_frame), {}
    else:
        cases, skipped = C.available_cases(args.cases)
    for name, why in skipped.items():
        print(f"skipped {name}: {why}", file=sys.stderr)
    print("| case | nodes | current precision / median error % | similarity held at the oracle's"
          " | oracle similarity alone | kept similarity alone | identity alone"
          " | kept rotation from the oracle's, deg | kept similarity from the oracle's, spacings:"
          " mean / at the centroid along the first axis | sigma^2, kept / oracle-held"
          " | energy w^T Lambda w, kept / oracle-held |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for case in cases:
        r = run(case)
        cell = {k: f"{r[k]['precision']:.3f} / {100 * r[k]['median_error']:.2f}"
                for k in ("current", "held", "alone", "kept alone", "identity alone")}
        print(f"| {case.name} | {case.source.n} → {case.target.n} | {cell['current']} | {cell['held']} | "
              f"{cell['alone']} | {cell['kept alone']} | {cell['identity alone']} | "
              f"{r['angle']:.1f} | {r['offset']:.2f} / {r['axial']:.2f} | "
              f"{r['fit reg'][0]:.3e} / {r['fit held'][0]:.3e} | "
              f"{r['fit reg'][1]:.4f} / {r['fit held'][1]:.4f} |",
              flush=True)


if __name__ == "__main__":
    main()
