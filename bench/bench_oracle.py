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
    """The five scores of one case, the kept rotation's angle from the oracle's and the kept
    similarity's offsets from the oracle's (target spacings)."""
    frame2 = frame_of(case.target.points)
    truth = frame2.apply(case.truth)                          # the target's normalised frame
    kept = {}
    register = vertices.register_vertices

    def keeping(*args, **kwargs):
        reg = register(*args, **kwargs)
        kept.setdefault("regs", []).append(reg)
        kept["V1"], kept["lam"] = args[0], args[3]
        return reg

    def held(V1, V2, Phi, lam, start, normals=None, between=None, **kwargs):
        kept["oracle"] = fit_similarity(V1, truth)
        kept["held"] = held_registration(V1, V2, Phi, lam, kept["oracle"], normals)
        return kept["held"]

    def alone(sim):
        def fixed(V1, V2, Phi, lam, start, normals=None, between=None, **kwargs):
            return held_registration(V1, V2, Phi[:, :, :0], lam[:0],
                                     fit_similarity(V1, truth) if sim is None else sim(V1), normals)
        return fixed

    dim = case.source.dim
    runs = (("current", keeping), ("held", held), ("alone", alone(None)),
            ("kept alone", alone(lambda V1: vertices.kept_start(kept["regs"], "")[0].similarity)),
            ("identity alone", alone(lambda V1: Similarity(np.eye(dim), 1.0, np.zeros(dim)))))
    out = {}
    try:
        for label, fn in runs:
            vertices.register_vertices = fn
            m = mm.match(case.source, case.target)
            out[label] = case.score(np.asarray(m.positions, dtype=np.float64))
    finally:
        vertices.register_vertices = register
    # The registration the match kept: of the turned start's and the given orientation's, in 3D
    # after a turned modal start, as refined_vertices keeps it.
    kept["reg"] = vertices.kept_start(kept["regs"], "")[0]
    sim, oracle, V1 = kept["reg"].similarity, kept["oracle"], kept["V1"]
    out["angle"] = angle(sim.rotation, oracle.rotation)
    unit = frame2.scale / case.spacing                        # normalised length -> target spacings
    out["offset"] = float(np.mean(np.linalg.norm(sim.apply(V1) - oracle.apply(V1), axis=1))) * unit
    _, axes = np.linalg.eigh(np.cov(V1.T))
    centre = V1.mean(axis=0)
    out["axial"] = abs(float((sim.apply(centre) - oracle.apply(centre)) @ axes[:, -1])) * unit
    lam = kept["lam"]
    for label in ("reg", "held"):
        reg = kept[label]
        out[f"fit {label}"] = (reg.sigma2, float(reg.weights @ (lam * reg.weights)))
    return out


def own_frame_cases(n1: int, n2: int) -> list[C.Case]:
    """The CAP mean LV's walls ED -> ES and ES -> ED in their own frame (no warp, no pose),
    decimated independently to n1 and n2 vertices, the truth carried through."""
    cases = []
    for wall in ("endo", "epi"):
        ed, tris = C.cap_surface("ED", wall)
        es, _ = C.cap_surface("ES", wall)
        for a, b, label in ((ed, es, "ED -> ES"), (es, ed, "ES -> ED")):
            cases.append(C.surface_case(f"CAP {wall}cardium {label}, own frame", a, b, tris, n1, n2,
                                        C.Warp(), C.Pose(), "", C.CAP_DATA, symmetric=True))
    return cases


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="*", default=None)
    parser.add_argument("--own-frame", type=int, nargs=2, metavar=("N1", "N2"),
                        help="the CAP walls in their own frame, decimated to N1 and N2 vertices")
    args = parser.parse_args()
    if args.own_frame:
        cases, skipped = own_frame_cases(*args.own_frame), {}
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
