"""Core benchmark: time per stage of `modalmorph.morph` for both elements, 2D and 3D, growing node
counts, against one bare scipy eigensolve of the same model's matrices measured in the same run.

    python bench/bench_core.py [--max-seconds 60] [--sizes 50 100 200 400 800]

Prints a Markdown table.  "ratio" = whole pipeline time / bare eigensolve time; "precision" counts a
match as right within one target node spacing of the truth, "median error" is in those spacings.  The bare solve is
``scipy.linalg.eigh(K, M)`` on the source model's generalized problem as the paper states it
(Sclaroff: the Gaussian-basis Ks, Ms of the same size; axial: the bar K, M made dense).  A size
stops growing for an element once one pipeline run takes longer than --max-seconds.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.linalg import LinAlgError, eigh

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))

import modalmorph as mm  # noqa: E402
from modalmorph import synthetic  # noqa: E402
from modalmorph.fem.axial import bar_edges, bar_matrices  # noqa: E402
from modalmorph.fem.gaussian import basis_mass, basis_stiffness  # noqa: E402
from modalmorph.geometry import frame_of, mean_spacing  # noqa: E402
from modalmorph.options import DEFAULTS  # noqa: E402


def bare_eigensolve(shape, element: str) -> tuple[float, str]:
    """Seconds for one scipy eigh of the source model's (K, M), and 'ok' or why it failed."""
    X = frame_of(shape.points).apply(shape.points)
    material = DEFAULTS.material_value
    if element == "sclaroff":
        sigma = DEFAULTS.sigma_factor * mean_spacing(X)
        K = basis_stiffness(X, sigma, material)
        M = np.kron(np.eye(X.shape[1]), basis_mass(X, sigma, material))
    else:
        K, M = bar_matrices(X, bar_edges(mm.Shape(X, shape.lines, shape.polys)), material, DEFAULTS.mass)
        K, M = K.toarray(), M.toarray()
    t0 = time.perf_counter()
    try:
        eigh(K, M)
        status = "ok"
    except LinAlgError:
        status = "M not positive definite"
    return time.perf_counter() - t0, status


def pair(dim: int, n: int):
    if dim == 2:
        return synthetic.contour_pair(n1=n, n2=int(0.85 * n), seed=0)
    return synthetic.surface_pair(n1=n, n2=int(0.85 * n), seed=0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-seconds", type=float, default=60.0)
    parser.add_argument("--sizes", type=int, nargs="+", default=[50, 100, 200, 400, 800, 1600])
    args = parser.parse_args()
    print("| element | dim | nodes (src/tgt) | model s | modes s | matching s | dynamics s | "
          "pipeline s | bare eigh s | ratio | precision | median error (spacings) | frames |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for element in ("sclaroff", "axial"):
        for dim in (2, 3):
            for n in args.sizes:
                p = pair(dim, n)
                t0 = time.perf_counter()
                m = mm.morph(p.source, p.target, element=element)
                total = time.perf_counter() - t0
                bare, status = bare_eigensolve(p.source, element)
                t = m.timings
                prec, _ = p.precision_recall(m.match.target_index)
                err = float(np.median(p.errors_in_spacings(m.match.target_index)))
                bare_text = f"{bare:.3f}" + ("" if status == "ok" else f" ({status})")
                print(f"| {element} | {dim} | {p.source.n}/{p.target.n} | {t['model']:.3f} | "
                      f"{t['modes']:.3f} | {t['matching']:.3f} | {t['dynamics']:.3f} | {total:.3f} | "
                      f"{bare_text} | {total / bare:.1f} | {prec:.2f} | {err:.2f} | {len(m.times)} |", flush=True)
                if total > args.max_seconds:
                    break


if __name__ == "__main__":
    main()
