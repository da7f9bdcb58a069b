"""Rigid-body modes of Sclaroff's element: the element as published against exact rigid modes.

    python bench/bench_rigid.py [--data DIR]

Runs every case twice in one process: ``literal`` is the Gaussian element as published (its
"rigid" modes read from the spectrum, :func:`modalmorph.fem.modes.literal_gaussian_modes`, patched
into the pipeline for this comparison only), ``exact`` the engine's element with exact rigid modes
(:func:`modalmorph.fem.modes.gaussian_modes`).  Tables (Markdown):

1. modes: the lowest "rigid" eigenvalues over omega_1^2 (the first mode classed elastic, which sets
   the time unit and k), the smallest rigid share among the rigid modes, the largest among the
   first 20 elastic modes, and the critical-damping ratio the damping gives the first elastic
   mode (asked: the low end of ``damping``, 0.7 by default; the Rayleigh line is fitted over the
   modes classed elastic);
2. the paper's modal matching (``refine='none'``: the stage the element's modes feed directly; the
   refinement matches every vertex) against ground truth: synthetic pairs (3 seeds x 0/30
   degrees), Sunnybrook contours (CC0, shipped: each contour against its own resampling, every
   4th point against every 3rd, turned 10 degrees and scaled 0.9; a match is right within one
   target spacing along the contour) and the CAP mean LV, ED -> ES (GPL-2, read from DIR,
   default ``../shared/data/cap-lv-mean``; skipped when absent; vertex i is the same point in
   both);
3. transients, with the default and the paper's damping: a morph onto a translated copy of the
   shape itself (every frame should be the source translated: the largest non-rigid deformation,
   RMS residual of a frame after removing its mean shift, over the target's diagonal), the
   synthetic pairs and the Sunnybrook demo pair; excursion and overshoot of the vertices' paths
   (``tests/transition_quality.py``), settling time, final mean distance.
"""
from __future__ import annotations

import argparse
import sys
from contextlib import contextmanager
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python"))

import modalmorph as mm  # noqa: E402
from modalmorph import pipeline, synthetic  # noqa: E402
from modalmorph.dynamics.superposition import damping  # noqa: E402
from modalmorph.fem import modes as fem_modes  # noqa: E402
from modalmorph.geometry import bbox_diagonal, frame_of, mean_spacing  # noqa: E402
from modalmorph.io.vtkio import read_polydata, shape_from_polydata  # noqa: E402
from modalmorph.options import DEFAULTS  # noqa: E402
from modalmorph.shape import Shape  # noqa: E402

sys.path.insert(0, str(REPO / "tests"))
from transition_quality import quality  # noqa: E402

SUNNYBROOK = REPO / "python" / "modalmorph" / "data" / "sunnybrook"
VARIANTS = ("literal", "exact")


def _literal_modes(points, sigma, material, count=None, coefficients=True, problem=None):
    """:func:`modalmorph.fem.modes.literal_gaussian_modes` called as the pipeline calls
    ``gaussian_modes``: it reduces its own basis (``problem``, the exact element's eigenproblem,
    is not read) and always returns its coefficients."""
    return fem_modes.literal_gaussian_modes(points, sigma, material, count)


@contextmanager
def element(variant: str):
    """The pipeline with the literal or the exact-rigid Gaussian element."""
    original = pipeline.gaussian_modes
    pipeline.gaussian_modes = _literal_modes if variant == "literal" else fem_modes.gaussian_modes
    try:
        yield
    finally:
        pipeline.gaussian_modes = original


def sunnybrook_contour(case: str, sl: int, phase: str) -> np.ndarray:
    path = SUNNYBROOK / case / "2d" / f"slice{sl:02d}_{phase}.vtp"
    return shape_from_polydata(read_polydata(path), name=phase).points


def rotation2(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


def resampled_pair(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Source every 4th point, target every 3rd turned 10 degrees and scaled 0.9, and the target
    index of every source node's true partner (its nearest target sample along the contour)."""
    n = len(points)
    src, tgt = np.arange(0, n, 4), np.arange(0, n, 3)
    c = points.mean(axis=0)
    T = (points[tgt] - c) @ rotation2(10.0).T * 0.9 + c
    gap = np.abs(src[:, None] - tgt[None, :])
    truth = np.argmin(np.minimum(gap, n - gap), axis=1)
    return points[src], T, truth


def contour_precision(index: np.ndarray, truth: np.ndarray, n_target: int) -> float:
    """Share of source nodes matched within one target spacing (one index, cyclic) of the truth."""
    ok = index >= 0
    gap = np.abs(index[ok] - truth[ok])
    return float(np.mean(np.minimum(gap, n_target - gap) <= 1)) if ok.any() else 0.0


def mode_row(name: str, X: np.ndarray) -> list[str]:
    out = []
    for variant in VARIANTS:
        solve = fem_modes.literal_gaussian_modes if variant == "literal" else fem_modes.gaussian_modes
        m = solve(X, DEFAULTS.sigma_factor * mean_spacing(X), DEFAULTS.material_value)
        w1 = m.values[m.elastic[0]]
        rigid_vals = m.values[m.rigid] / w1
        r = int(np.ceil(DEFAULTS.modes_fraction * m.count))
        lam = np.maximum(m.values[:r], 0.0) / w1
        band = lam[m.elastic[m.elastic < r]]
        c1 = damping(lam, band, DEFAULTS.k, DEFAULTS.damping)[m.elastic[0]]
        zeta1 = c1 / (2.0 * np.sqrt(1.0 + DEFAULTS.k))
        out.append(f"| {name} | {variant} | {rigid_vals.min():.2f}-{rigid_vals.max():.2f} | "
                   f"{m.rigid_fraction[m.rigid].min():.2f} | "
                   f"{m.rigid_fraction[m.elastic[:20]].max():.2f} | {zeta1:.2f} |")
    return out


def rigid_residual(frames: np.ndarray, source: np.ndarray, diag: float) -> float:
    """Largest RMS deviation of a frame from the source translated by the frame's mean shift."""
    worst = 0.0
    for f in frames:
        dev = (f - source) - (f - source).mean(axis=0)
        worst = max(worst, float(np.sqrt(np.mean(np.sum(dev ** 2, axis=1)))))
    return worst / diag


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data" / "cap-lv-mean")
    args = parser.parse_args()

    contour = synthetic.contour_pair(seed=1).source
    surface = synthetic.surface_pair(seed=1).source
    lv = sunnybrook_contour("SC-HF-I-07", 3, "ED")[::4]
    print("| shape | element | rigid eigenvalues / omega_1^2 | min rigid share (rigid modes) | "
          "max rigid share (first 20 elastic) | zeta of first elastic mode |")
    print("|---|---|---|---|---|---|")
    for name, pts in (("synthetic contour (60)", contour.points), ("synthetic surface (150)", surface.points),
                      (f"Sunnybrook ED contour ({len(lv)})", lv)):
        for line in mode_row(name, frame_of(pts).apply(pts)):
            print(line, flush=True)

    print("\n| pairs | element | precision | recall |")
    print("|---|---|---|---|")
    for dim in (2, 3):
        for variant in VARIANTS:
            results = []
            with element(variant):
                for seed in range(3):
                    for angle in (0.0, 30.0):
                        pair = (synthetic.contour_pair(seed=seed, angle_deg=angle) if dim == 2
                                else synthetic.surface_pair(seed=seed, angle_deg=angle))
                        results.append(pair.precision_recall(mm.match(pair.source, pair.target, refine="none").target_index))
            p, r = np.mean(results, axis=0)
            print(f"| synthetic {dim}D (6 pairs) | {variant} | {p:.3f} | {r:.3f} |", flush=True)
    for case, sl in (("SC-HF-I-07", 3), ("SC-N-02", 3)):
        for phase in ("ED", "ES"):
            S, T, truth = resampled_pair(sunnybrook_contour(case, sl, phase))
            for variant in VARIANTS:
                with element(variant):
                    idx = mm.match(S, T, refine="none").target_index
                print(f"| Sunnybrook {case} slice {sl} {phase} ({len(S)} -> {len(T)}) | {variant} | "
                      f"{contour_precision(idx, truth, len(T)):.3f} | {np.mean(idx >= 0):.3f} |", flush=True)
    if (args.data / "merged_ED_endo.vtp").is_file():
        for wall in ("endo", "epi"):
            S = shape_from_polydata(read_polydata(args.data / f"merged_ED_{wall}.vtp"), name="ED")
            T = shape_from_polydata(read_polydata(args.data / f"merged_ES_{wall}.vtp"), name="ES")
            for variant in VARIANTS:
                with element(variant):
                    idx = mm.match(S, T, refine="none").target_index
                rows = np.flatnonzero(idx >= 0)
                err = np.linalg.norm(T.points[idx[rows]] - T.points[rows], axis=1)
                print(f"| CAP mean LV {wall} ED -> ES ({S.n}) | {variant} | exact {np.mean(idx[rows] == rows):.3f}, "
                      f"median error {np.median(err):.2f} mm | {rows.size / S.n:.3f} |", flush=True)
    else:
        print(f"| CAP mean LV | skipped: no data in {args.data} | | |")

    print("\n| morph | damping | element | largest non-rigid deformation / diagonal | excursion | "
          "overshoot | settling time (1/omega_1) | converged | final mean distance |")
    print("|---|---|---|---|---|---|---|---|---|")
    ed = sunnybrook_contour("SC-HF-I-07", 3, "ED")[::4]
    es = sunnybrook_contour("SC-HF-I-07", 3, "ES")[::4]
    cases = [(f"{name} onto itself translated 10 % of its diagonal", S,
              Shape(S.points + 0.1 * bbox_diagonal(S.points) * np.eye(S.dim)[0], S.lines, S.polys))
             for name, S in (("synthetic contour", contour), ("synthetic surface", surface))]
    cases += [("synthetic contour pair (60 -> 48, turned 30 deg)", contour,
               synthetic.contour_pair(seed=1).target),
              ("synthetic surface pair (150 -> 120)", surface, synthetic.surface_pair(seed=1).target),
              (f"Sunnybrook demo pair ED -> ES ({len(ed)} -> {len(es)})", Shape(ed), Shape(es))]
    for name, S, T in cases:
        for damping in (DEFAULTS.damping, (0.005, 0.03)):
            for variant in VARIANTS:
                with element(variant):
                    m = mm.morph(S, T, damping=damping, steps=400)
                q = quality(m, S, T)
                dev = rigid_residual(m.frames, S.points, bbox_diagonal(T.points)) if "itself" in name else float("nan")
                print(f"| {name} | {damping[0]:g}-{damping[1]:g} | {variant} | {dev:.1e} | "
                      f"{q['excursion']:.4f} | {q['overshoot']:.4f} | {m.params['settling_time']:.1f} | "
                      f"{m.metrics['converged']} | {m.metrics['mean_distance'][-1]:.4f} |", flush=True)


if __name__ == "__main__":
    main()
