"""Pose invariance on segmentations exported from one image grid.

    python bench/bench_voxel_pose.py [--turn DEG]

A mask's boundary taken voxel face by voxel face (each face square split into two triangles) has
exact ties everywhere: flat patches, right-angle edges between faces of one area, grid-aligned
points; two masks on one grid share that lattice, so many vertices of one land exactly on
vertices of the other.  Two pairs of ellipsoidal masks on one grid (semi-axes 4.4, 5.3, 7.5 and
4.6, 5.2, 7.0 voxels; 3.1, 3.7, 5.2 and 3.2, 3.6, 4.9) are matched with :func:`modalmorph.match`
(default options, each element) in the grid's pose and with both turned by ``--turn`` degrees
about one axis; printed per element: the largest distance between the turned pair's matched
positions (turned back) and the unturned ones, over the target's bounding-box diagonal (a
pose-invariant matcher gives rounding-level figures), the fitted turn of the unturned match,
and the CPU seconds.  Bars refuse such a surface (a vertex inside a flat patch is a mechanism);
the error is printed.

With VTK, the same masks' marching-cubes surfaces (``vtkDiscreteMarchingCubes``, as exported,
and smoothed by the label-image path's ``vtkWindowedSincPolyDataFilter``) and three pairs of elliptical masks on one
pixel grid traced by ``vtkMarchingSquares`` are matched and morphed (:func:`modalmorph.morph`,
default options) in both poses: the matched positions' and the frames' largest move, and whether
both morphs settled at the same time.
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
    try:
        import vtkmodules.vtkFiltersCore  # noqa: F401
    except ImportError:
        print("\nno VTK here: the marching-cubes and marching-squares pairs are left out")
        return
    print("\n| pair | vertices | element | match moved / diagonal | frames moved / diagonal | "
          "same settling time |")
    print("|---|---|---|---|---|---|")
    for smooth in (False, True):
        for axes in PAIRS:
            source, target = (marching_cubes(ellipsoid(a), smooth) for a in axes)
            _morph_rows("marching cubes" + (", smoothed" if smooth else ""), source, target, R)
    a = np.radians(args.turn)
    R2 = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    for axes in CONTOUR_PAIRS:
        source, target = (marching_squares(ellipse(a, c)) for a, c in zip(axes, CONTOUR_CENTRES))
        _morph_rows("marching squares", source, target, R2)


#: Semi-axes (pixels) of the source and target masks of each contour pair, tilted 0.3 rad, on
#: one 40 x 44 pixel grid, about :data:`CONTOUR_CENTRES` (off the pixel centres).
CONTOUR_PAIRS = (((14.0, 9.0), (12.5, 8.2)), ((10.0, 7.0), (9.6, 6.4)), ((15.0, 14.0), (13.0, 13.2)))
CONTOUR_CENTRES = ((19.3, 21.6), (19.7, 21.2))


def ellipse(axes, centre, grid=(40, 44), tilt=0.3) -> np.ndarray:
    """The pixels of a grid of shape ``grid`` inside the ellipse of semi-axes ``axes`` about
    ``centre``, its first axis turned by ``tilt`` radians (pixel (i, j) at the point (i, j))."""
    x, y = (g - c for g, c in zip(np.indices(grid).astype(np.float64), centre))
    u = np.cos(tilt) * x + np.sin(tilt) * y
    v = -np.sin(tilt) * x + np.cos(tilt) * y
    return (u / axes[0]) ** 2 + (v / axes[1]) ** 2 <= 1.0


def _image(mask: np.ndarray):
    """A vtkImageData of a boolean grid indexed (i, j[, k]) (2D grids one slice thick), as the
    label-image path builds its masks' (:mod:`modalmorph.io.labels`)."""
    from modalmorph.io.labels import _mask_image
    return _mask_image(mask.T if mask.ndim == 3 else mask.T[None])


def marching_cubes(mask: np.ndarray, smooth: bool) -> mm.Shape:
    """The boundary of a 3D mask by vtkDiscreteMarchingCubes, optionally smoothed by the
    label-image path's windowed-sinc step (15 iterations, pass band 0.1)."""
    from vtkmodules.vtkFiltersGeneral import vtkDiscreteMarchingCubes
    from modalmorph.io.labels import _smooth
    from modalmorph.io.vtkio import shape_from_polydata
    cubes = vtkDiscreteMarchingCubes()
    cubes.SetInputData(_image(mask))
    cubes.GenerateValues(1, 1, 1)
    cubes.Update()
    surface = _smooth(cubes.GetOutput(), 15, 0.1)[0] if smooth else cubes.GetOutput()
    return shape_from_polydata(surface)


def marching_squares(mask: np.ndarray) -> mm.Shape:
    """The boundary of a 2D mask by vtkMarchingSquares at 0.5, joined into one closed polyline
    (vtkStripper)."""
    from vtkmodules.vtkFiltersCore import vtkMarchingSquares, vtkStripper
    from modalmorph.io.vtkio import shape_from_polydata
    squares = vtkMarchingSquares()
    squares.SetInputData(_image(mask))
    squares.SetValue(0, 0.5)
    strip = vtkStripper()
    strip.SetInputConnection(squares.GetOutputPort())
    strip.JoinContiguousSegmentsOn()
    strip.Update()
    return shape_from_polydata(strip.GetOutput(), dim=2)


def _morph_rows(label: str, source: mm.Shape, target: mm.Shape, R: np.ndarray) -> None:
    """One row per element: the pair matched and morphed in its pose and turned by R."""
    def turned(shape: mm.Shape) -> mm.Shape:
        return mm.Shape(shape.points @ R.T, lines=shape.lines, polys=shape.polys)

    diag = bbox_diagonal(target.points)
    for element in ("sclaroff", "axial"):
        try:
            m0, m1 = mm.morph(source, target, element=element), mm.morph(turned(source), turned(target),
                                                                          element=element)
        except mm.ModalMorphError as why:
            print(f"| {label} | {source.n} → {target.n} | {element} | refused: {str(why)[:70]}… | | |")
            continue
        matched = np.linalg.norm(m1.match.positions @ R - m0.match.positions, axis=1).max()
        frames = np.linalg.norm(np.asarray(m1.frames) @ R - np.asarray(m0.frames), axis=2).max()
        same = bool(np.allclose(m0.times, m1.times, rtol=1e-12, atol=0.0))
        print(f"| {label} | {source.n} → {target.n} | {element} | {matched / diag:.1e} | "
              f"{frames / diag:.1e} | {'yes' if same else 'no'} |", flush=True)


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
