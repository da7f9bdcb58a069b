"""The modes stage of paper-size morphs, and the rounding level of the Gaussian basis reduction.

    python bench/bench_modes.py [--repeat N]

For each case and element: the least process time (s, of N runs) of the model and modes stages as
``modalmorph.morph`` runs them (every source mode, the target's lowest; run with
OMP_NUM_THREADS=1).  For Sclaroff's element, the largest relative deviation of the constrained
eigenvalues when the projected stiffness B^T Ks B is formed block by block (as the engine does) and
as the product with the zero-padded B = I_dim kron T, each against B^T Ks B accumulated in long
double (``numpy.longdouble``; 80-bit on x86-64): the two orders are equally far from it, at
about 1e-9, the rounding level of the reduction (T keeps masses down to 1e-10 of the largest).

Cases: the CAP 120 -> 108 endocardium of ``bench/cases.py`` (skipped with a note when its data is
absent) and synthetic pairs.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.linalg import eigh

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python"))
sys.path.insert(0, str(REPO / "bench"))

from modalmorph import pipeline, synthetic  # noqa: E402
from cases import shape_pairs  # noqa: E402
from modalmorph.fem import modes as fem_modes  # noqa: E402
from modalmorph.fem.gaussian import basis_mass, basis_stiffness, gaussian_matrix  # noqa: E402
from modalmorph.fem.rigid import rigid_basis  # noqa: E402
from modalmorph.options import make_options  # noqa: E402


def cases():
    yield from shape_pairs(("cap-endo-paper",))
    for n1, n2 in ((120, 100), (200, 170)):
        s = synthetic.surface_pair(n1, n2, seed=1)
        yield f"synthetic surface {n1}/{n2}", s.source, s.target
    c = synthetic.contour_pair(200, 170, seed=1)
    yield "synthetic contour 200/170", c.source, c.target


def build_seconds(S, T, element: str, repeat: int) -> float:
    """Least process time of ``pipeline._build``: the model stage (under a millisecond here) and
    both models' modes."""
    best = float("inf")
    for _ in range(repeat + 1):                                  # the first run warms up
        t0 = time.process_time()
        pipeline._build(S, T, make_options(element=element), None, {})
        best = min(best, time.process_time() - t0)
    return best


def reduction_deviation(X: np.ndarray, sigma: float) -> tuple[float, float]:
    """Largest relative deviation of the constrained eigenvalues with B^T Ks B formed block by
    block and as the zero-padded product, each against long-double accumulation."""
    m, dim = X.shape
    material = make_options().material_value
    w, V = eigh(basis_mass(X, sigma, material))
    keep = w > fem_modes.MASS_RCOND * w.max()
    T = V[:, keep] / np.sqrt(w[keep])
    B = np.kron(np.eye(dim), T)
    Ks = basis_stiffness(X, sigma, material)
    padded = B.T @ Ks @ B
    Bl = B.astype(np.longdouble)
    exact = Bl.T @ Ks.astype(np.longdouble) @ Bl
    R = rigid_basis(X, X.mean(axis=0))
    R_cm = R.reshape(m, dim, -1).transpose(1, 0, 2).reshape(dim * m, -1)
    GT = gaussian_matrix(X, sigma) @ T
    h, tau, rank = fem_modes._complement(
        np.concatenate([R_cm[a * m:(a + 1) * m].T @ GT for a in range(dim)], axis=1))

    def values(A: np.ndarray) -> np.ndarray:
        A = (A + A.T) / 2.0
        Q_A_Q = fem_modes._reflect(h, tau, fem_modes._reflect(h, tau, A, "T").T, "T")
        return eigh(Q_A_Q[rank:, rank:], eigvals_only=True)

    ref = values(exact.astype(float))
    blocks = values(fem_modes._basis_reduction(X, sigma, material)[1])
    return (float(np.max(np.abs(blocks - ref) / ref)),
            float(np.max(np.abs(values(padded) - ref) / ref)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    print("| case | nodes | sclaroff model + modes s | axial model + modes s | reduction deviation, blocks / "
          "zero-padded (source, target) |")
    print("|---|---|---|---|---|")
    for name, S, T in cases():
        seconds = [build_seconds(S, T, element, args.repeat) for element in ("sclaroff", "axial")]
        models = pipeline._build(S, T, make_options(), None, {})
        dev = [reduction_deviation(X, s) for X, s in ((models.X1, models.sigma),
                                                      (models.X2, models.sigma2))]
        print(f"| {name} | {S.n}/{T.n} | {seconds[0]:.4f} | {seconds[1]:.4f} | "
              + ", ".join(f"{a:.1e} / {b:.1e}" for a, b in dev) + " |", flush=True)


if __name__ == "__main__":
    main()
