"""Closest points on cells (modalmorph.cells) at scale, against a bare k-d tree nearest-VERTEX query
of the same points in the same run (the ratio is what to compare across machines).

    python bench/bench_cells.py [--vertices 100000] [--queries 100000] [--repeat 3]

Surfaces: a near-uniform one (Fibonacci points on an ellipsoid, convex hull) and a random one
(uniform random points on it: triangle sizes spread over two decades); a 2D contour with random
spacing.  Queries: "near" (the target's vertices moved by noise of 1/4 of the vertex spacing),
"5 % out" (scaled by 1.05 about the centre: far from the surface compared with the spacing).
Prints a Markdown table of the best of ``--repeat`` runs, in seconds.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull, cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))

from modalmorph.cells import CellLocator  # noqa: E402
from modalmorph.geometry import mean_spacing  # noqa: E402
from modalmorph.shape import Shape  # noqa: E402


def _best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vertices", type=int, default=100_000)
    ap.add_argument("--queries", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    n, p, rng = args.vertices, args.queries, np.random.default_rng(0)
    i = np.arange(n) + 0.5
    phi, th = np.arccos(1 - 2 * i / n), np.pi * (1 + 5 ** 0.5) * i
    fib = np.column_stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)])
    ran = rng.normal(size=(n, 3))
    ran /= np.linalg.norm(ran, axis=1)[:, None]
    axes = np.array([1.0, 0.8, 0.6])
    shapes = {"uniform surface": Shape(fib * axes, polys=ConvexHull(fib).simplices),
              "random surface": Shape(ran * axes, polys=ConvexHull(ran).simplices)}
    t = np.sort(rng.uniform(0, 2 * np.pi, n))
    c = np.column_stack([np.cos(t) * (1 + 0.3 * np.cos(5 * t)), np.sin(t)])
    shapes["random contour"] = Shape(c, lines=(np.append(np.arange(n), 0),))
    print(f"{n} vertices, {p} queries, best of {args.repeat}\n")
    print("| target | cells | build s | queries | cells s | vertex k-d tree s | ratio |")
    print("|---|---|---|---|---|---|---|")
    for name, shape in shapes.items():
        build = _best(lambda: CellLocator(shape), args.repeat)
        loc = CellLocator(shape)
        h = mean_spacing(shape.points)
        pick = rng.integers(0, n, p)
        centre = shape.points.mean(axis=0)
        queries = {"near": shape.points[pick] + 0.25 * h * rng.normal(size=(p, shape.dim)),
                   "5 % out": centre + 1.05 * (shape.points[pick] - centre)}
        for qname, q in queries.items():
            cells = _best(lambda: loc.query(q), args.repeat)
            bare = _best(lambda: cKDTree(shape.points).query(q), args.repeat)
            print(f"| {name} | {len(loc.cells)} {loc.kind} | {build:.2f} | {qname} | {cells:.2f} | "
                  f"{bare:.2f} | {cells / bare:.1f} |")


if __name__ == "__main__":
    main()
