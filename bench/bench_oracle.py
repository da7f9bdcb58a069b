"""What the refinement loses by its similarity: the modal EM with the similarity held at the truth's.

    python bench/bench_oracle.py [--cases NAME ...]

For each ground-truth case of ``bench/cases.py`` (default: all that are available): the precision
and median error (over the target's bounding-box diagonal) of ``modalmorph.match`` with the default
options, and of the same pipeline with its registration replaced by an EM in which the similarity
is *held* at the oracle's - the least-squares similarity of the normalised source onto its true
partners (:func:`modalmorph.geometry.fit_similarity`) - and only the modal amplitudes and sigma^2
are fitted (the E-step, normals and modal M-step of :mod:`modalmorph.correspond.refine`, on its
coarse and then fine samples, from CPD's spread variance).  Also the precision of the oracle
similarity alone (its registered source projected on the target's cells) and the angle between
the kept fit's rotation and the oracle's.  A what-if, not a method: the oracle needs the truth.
``docs/correspondence.md`` ("Measured, not changed") reads it.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python"))
sys.path.insert(0, str(REPO / "bench"))

import modalmorph as mm  # noqa: E402
import cases as C  # noqa: E402
from modalmorph.correspond import refine, vertices  # noqa: E402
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


def angle(R1: np.ndarray, R2: np.ndarray) -> float:
    """The angle of R1^T R2, degrees."""
    M = R1.T @ R2
    if M.shape[0] == 2:
        return float(np.degrees(abs(np.arctan2(M[1, 0], M[0, 0]))))
    return float(np.degrees(np.arccos(np.clip((np.trace(M) - 1.0) / 2.0, -1.0, 1.0))))


def run(case: C.Case) -> dict:
    """The three scores of one case, and the kept rotation's angle from the oracle's."""
    truth = frame_of(case.target.points).apply(case.truth)    # the target's normalised frame
    kept = {}
    register = vertices.register_vertices

    def keeping(*args, **kwargs):
        kept["reg"] = register(*args, **kwargs)
        return kept["reg"]

    def held(V1, V2, Phi, lam, start, normals=None, between=None, **kwargs):
        kept["oracle"] = fit_similarity(V1, truth)
        return held_registration(V1, V2, Phi, lam, kept["oracle"], normals)

    def alone(V1, V2, Phi, lam, start, normals=None, between=None, **kwargs):
        return held_registration(V1, V2, Phi[:, :, :0], lam[:0], fit_similarity(V1, truth), normals)

    out = {}
    try:
        for label, fn in (("current", keeping), ("held", held), ("alone", alone)):
            vertices.register_vertices = fn
            m = mm.match(case.source, case.target)
            out[label] = case.score(np.asarray(m.positions, dtype=np.float64))
    finally:
        vertices.register_vertices = register
    out["angle"] = angle(kept["reg"].similarity.rotation, kept["oracle"].rotation)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="*", default=None)
    args = parser.parse_args()
    cases, skipped = C.available_cases(args.cases)
    for name, why in skipped.items():
        print(f"skipped {name}: {why}", file=sys.stderr)
    print("| case | nodes | current precision / median error % | similarity held at the oracle's"
          " | oracle similarity alone | kept rotation from the oracle's, deg |")
    print("|---|---|---|---|---|---|")
    for case in cases:
        r = run(case)
        cell = {k: f"{r[k]['precision']:.3f} / {100 * r[k]['median_error']:.2f}"
                for k in ("current", "held", "alone")}
        print(f"| {case.name} | {case.source.n} → {case.target.n} | {cell['current']} | {cell['held']} | "
              f"{cell['alone']} | {r['angle']:.1f} |", flush=True)


if __name__ == "__main__":
    main()
