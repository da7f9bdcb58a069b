"""Flipped triangles of the true correspondence beside those of ModalMorph's (a table).

    python bench/bench_truth_folds.py [--only TEXT]

For every 3D ground-truth case of ``bench/cases.py`` (run ``sh bench/setup.sh`` first for the
cortical ones): the source triangles that the true positions of the source's vertices turn over
(the test of the morph's metrics, :func:`modalmorph.dynamics.quality.frame_flipped_mask`: a
triangle's normal against the source's turned by the Kabsch rotation onto the positions), those
that ``modalmorph.match``'s positions (the fold-free goals the morph drives to) turn over, the
flips both share, and the most elongated flipped triangle of each, as its longest edge over its
height on that edge, beside the median source triangle's.  A flip that the truth has as well
comes from the anatomy and the resampling (a sliver of the decimated source, a fold of the
target), not from the matching: the fold warning of such a morph reports the shapes.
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
from modalmorph.dynamics.quality import frame_flipped_mask  # noqa: E402
from cases import CaseUnavailable, case, case_names  # noqa: E402


def flipped_set(positions: np.ndarray, source: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Indices of the triangles (t, 3) of ``source`` (n, 3) that ``positions`` (n, 3) turn over."""
    return np.flatnonzero(frame_flipped_mask(positions[None], source, triangles)[0])


def elongation(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Longest edge over the height on it of each triangle (t,): 2/sqrt(3) for an equilateral
    one, inf for a degenerate one."""
    p = points[triangles]
    edges = np.linalg.norm(p - np.roll(p, 1, axis=1), axis=2).max(axis=1)
    twice_area = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    return np.divide(edges ** 2, twice_area, out=np.full(len(p), np.inf), where=twice_area > 0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default="", help="run the cases whose name holds this text")
    args = parser.parse_args()
    print("| case | triangles | truth flips | ModalMorph flips | shared | most elongated flip "
          "(truth / ModalMorph) | median triangle |")
    print("|---|---|---|---|---|---|---|")
    for name in case_names():
        if args.only not in name:
            continue
        try:
            c = case(name)
        except CaseUnavailable as why:
            print(f"skipped {name}: {why}", file=sys.stderr)
            continue
        if c.dim != 3:
            continue
        S = c.source
        tri = S.triangles()
        truth = flipped_set(c.truth, S.points, tri)
        ours = flipped_set(mm.match(S, c.target).positions, S.points, tri)
        ratio = elongation(S.points, tri)
        worst = ["-" if not len(f) else f"{ratio[f].max():.1f}" for f in (truth, ours)]
        print(f"| {name} | {len(tri)} | {len(truth)} | {len(ours)} | "
              f"{np.intersect1d(truth, ours).size} | {worst[0]} / {worst[1]} | "
              f"{np.median(ratio):.1f} |", flush=True)


if __name__ == "__main__":
    main()
