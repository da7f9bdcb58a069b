"""Pose invariance on voxel-face surfaces: a segmentation exported without smoothing.

    python bench/bench_voxel_pose.py [--turn DEG]

A mask's boundary taken voxel face by voxel face (each face square split into two triangles) has
exact ties everywhere: flat patches, right-angle edges between faces of one area, grid-aligned
points.  Two ellipsoidal masks on one grid (semi-axes 4.4, 5.3, 7.5 and 4.6, 5.2, 7.0 voxels) are
(and a smaller pair, 3.1, 3.7, 5.2 and 3.2, 3.6, 4.9 voxels) are
matched with :func:`modalmorph.match` (default options, each element) in the grid's pose and with
both turned by ``--turn`` degrees about one axis; printed per element: the largest distance between
the turned pair's matched positions (turned back) and the unturned ones, over the target's
bounding-box diagonal (a pose-invariant matcher gives rounding-level figures), the fitted turn
of the unturned match, and the CPU seconds.  Bars refuse such a surface (a vertex inside a flat
patch is a mechanism); the error is printed.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))

import modalmorph as mm  # noqa: E402
from modalmorph.correspond.matching import rotation_angle  # noqa: E402
from modalmorph.geometry import bbox_diagonal, fit_similarity  # noqa: E402

GRID = (14, 14, 18)
#: Off the voxel centres: a mask centred on one is mirror-symmetric about three planes, so turns by
#: 180 degrees map it onto itself and several correspondences fit exactly as well.
CENTRE = np.array([6.3, 6.8, 8.4])


def voxel_surface(mask: np.ndarray) -> mm.Shape:
    """The boundary faces of a boolean voxel grid's set voxels, two triangles per face, on the
    grid's corner points (voxel units), each face wound outwards."""
    pad = np.pad(mask, 1)
    shape = np.array(pad.shape) + 1                     # corner points of the padded grid
    quads = []
    for axis in range(3):
        u, v = (np.eye(3, dtype=np.int64)[a] for a in range(3) if a != axis)
        for sign in (-1, 1):
            faces = np.argwhere(pad & ~np.roll(pad, -sign, axis=axis))
            c = faces + (sign > 0) * np.eye(3, dtype=np.int64)[axis]
            corners = np.stack([c, c + u, c + u + v, c + v], axis=1)
            quads.append(corners[:, ::-1] if sign < 0 else corners)
    corners = np.concatenate(quads)                     # (faces, 4, 3)
    flat = np.ravel_multi_index(corners.reshape(-1, 3).T, shape)
    used, index = np.unique(flat, return_inverse=True)
    q = index.reshape(-1, 4)
    tris = np.vstack([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
    points = np.column_stack(np.unravel_index(used, shape)).astype(np.float64)
    return mm.Shape(points, polys=tuple(tris))


def ellipsoid(axes, grid=GRID, centre=CENTRE) -> np.ndarray:
    """The voxels of a grid of shape ``grid`` inside the ellipsoid of semi-axes ``axes`` about
    ``centre`` (voxel units; voxel (i, j, k) at the point (i, j, k))."""
    g = np.indices(grid).astype(np.float64)
    c = np.asarray(centre, dtype=np.float64)[:, None, None, None]
    r = (g - c) / np.asarray(axes, dtype=np.float64)[:, None, None, None]
    return np.sum(r * r, axis=0) <= 1.0


#: Semi-axes (voxels) of the source and target masks of each pair.
PAIRS = (((4.4, 5.3, 7.5), (4.6, 5.2, 7.0)), ((3.1, 3.7, 5.2), (3.2, 3.6, 4.9)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--turn", type=float, default=40.0, help="degrees, about (0.3, -0.5, 0.4)")
    args = parser.parse_args()
    axis = np.array([0.3, -0.5, 0.4])
    R = Rotation.from_rotvec(np.radians(args.turn) * axis / np.linalg.norm(axis)).as_matrix()
    print(f"pairs turned by {args.turn:g} deg\n")
    print("| vertices | element | moved / diagonal | turn of the unturned match (deg) | CPU s |")
    print("|---|---|---|---|---|")
    for axes in PAIRS:
        _pair_rows(*(voxel_surface(ellipsoid(a)) for a in axes), R)


def _pair_rows(source: mm.Shape, target: mm.Shape, R: np.ndarray) -> None:
    """One row per element: the pair matched in its pose and turned by R."""
    for element in ("sclaroff", "axial"):
        t0 = time.process_time()
        try:
            m0 = mm.match(source, target, element=element)
            m1 = mm.match(mm.Shape(source.points @ R.T, polys=source.polys),
                          mm.Shape(target.points @ R.T, polys=target.polys), element=element)
        except mm.ModalMorphError as why:
            print(f"| {source.n} → {target.n} | {element} | refused: {why} | | |")
            continue
        moved = np.linalg.norm(np.asarray(m1.positions) @ R - np.asarray(m0.positions), axis=1)
        turn = rotation_angle(fit_similarity(source.points, np.asarray(m0.positions)).rotation)
        print(f"| {source.n} → {target.n} | {element} | "
              f"{moved.max() / bbox_diagonal(target.points):.1e} | {turn:.2f} | "
              f"{time.process_time() - t0:.2f} |", flush=True)


if __name__ == "__main__":
    main()
