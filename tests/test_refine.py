"""The modal-CPD refinement (correspond/refine.py, correspond/vertices.py) and the given-orientation
rule (correspond/matching.py): EM steps against their closed forms, exact recovery of a motion in
the model's own span, every vertex matched, invariances, and precision on real shapes against
rigid CPD."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.spatial.transform import Rotation

import modalmorph as mm
from modalmorph.correspond import matching, refine, vertices
from modalmorph.fem.modes import gaussian_modes
from modalmorph.geometry import Similarity, bbox_diagonal, fit_similarity, frame_of
from modalmorph.materials import material_from
from modalmorph.shape import Shape
from modalmorph import synthetic

MAT = material_from("polyethylene", None, None, None)


def _ellipse(n, a=1.3, b=1.0, phase=0.0):
    t = 2 * np.pi * (np.arange(n) + phase) / n
    return np.column_stack([a * np.cos(t), b * np.sin(t) + 0.2 * np.cos(3 * t)])


# ----------------------------------------------------------------------------- EM steps

def test_truncated_posterior_equals_the_exact_one_with_every_neighbour():
    rng = np.random.default_rng(0)
    Y, Z = rng.normal(size=(40, 3)), rng.normal(size=(35, 3))
    exact = refine.e_step(Y, Z, 0.3, 0.1, None)
    full = refine.e_step(Y, Z, 0.3, 0.1, 39)                 # k = n1 - 1: one term truncated
    every = refine.e_step(Y, Z, 0.3, 0.1, 40)
    for a, b in zip(exact, every):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)
    assert not np.allclose(exact[0], full[0], rtol=1e-12)
    # Against the CPD posterior written out: P_ij = g_ij / (sum_i g_ij + c).
    g = np.exp(-np.sum((Z[:, None] - Y[None]) ** 2, axis=2) / (2 * 0.3))
    c = (2 * np.pi * 0.3) ** 1.5 * 0.1 / 0.9 * 40 / 35
    P = g / (g.sum(axis=1, keepdims=True) + c)
    np.testing.assert_allclose(exact[0], P.sum(axis=0), rtol=1e-12)
    np.testing.assert_allclose(exact[1], P.T @ Z, rtol=1e-12)


def test_normals_weight_the_posterior_by_the_watson_factor():
    """P_ij = g_ij f_ij / (sum_i g_ij f_ij + c), f_ij = exp(kappa (|ny_i . nz_j| - 1)): written out,
    exact and with every neighbour; kappa = 0 is the positions-only posterior."""
    rng = np.random.default_rng(1)
    Y, Z = rng.normal(size=(30, 2)), rng.normal(size=(25, 2))
    NY, NZ = (v / np.linalg.norm(v, axis=1, keepdims=True) for v in (rng.normal(size=(30, 2)),
                                                                      rng.normal(size=(25, 2))))
    g = np.exp(-np.sum((Z[:, None] - Y[None]) ** 2, axis=2) / (2 * 0.4))
    f = np.exp(2.0 * (np.abs(NZ @ NY.T) - 1.0))
    c = (2 * np.pi * 0.4) * 0.1 / 0.9 * 30 / 25
    P = g * f / ((g * f).sum(axis=1, keepdims=True) + c)
    for k in (None, 30):
        P1, PZ, _, n_p = refine.e_step(Y, Z, 0.4, 0.1, k, (NY, NZ), 2.0)
        np.testing.assert_allclose(P1, P.sum(axis=0), rtol=1e-12)
        np.testing.assert_allclose(PZ, P.T @ Z, rtol=1e-12)
    plain = refine.e_step(Y, Z, 0.4, 0.1, None)
    for a, b in zip(refine.e_step(Y, Z, 0.4, 0.1, None, (NY, NZ), 0.0), plain):
        np.testing.assert_allclose(a, b, rtol=1e-12)
    assert not np.allclose(plain[0], P.sum(axis=0), rtol=1e-6)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("block", [1, 37, 600, 10 ** 9])
def test_exact_posterior_by_blocks_is_the_whole_array_computation(monkeypatch, dim, block):
    """The exact posterior formed by blocks of target rows (refine.POSTERIOR_BLOCK entries: two
    rows and a last one joined to them, 15 rows and a remainder, one block) is the whole-array
    computation written out with the same operations, bit for bit, with and without normals."""
    rng = np.random.default_rng(dim)
    Y, Z = rng.normal(size=(40, dim)), rng.normal(size=(33, dim))
    Z[0] += 30.0                                         # a row the outlier term explains
    NY, NZ = (v / np.linalg.norm(v, axis=1, keepdims=True) for v in (rng.normal(size=(40, dim)),
                                                                      rng.normal(size=(33, dim))))
    from scipy.spatial.distance import cdist
    monkeypatch.setattr(refine, "POSTERIOR_BLOCK", block)
    for normals, kappa in ((None, 0.0), ((NY, NZ), 2.0)):
        e = cdist(Z, Y, "sqeuclidean")
        e *= -0.5 / 0.05
        if normals is not None:
            cos = NZ @ (kappa * NY).T
            np.abs(cos, out=cos)
            e += cos
        top = np.maximum.reduce(e, axis=1)
        e -= top[:, None]
        g = np.zeros(e.shape)
        np.exp(e, out=g, where=e >= refine.EXP_CUTOFF)
        c = refine.outlier_constant(0.05, dim, 40, 33, 0.1)
        r = 1.0 / (np.add.reduce(g, axis=1) + np.exp(np.minimum(np.log(c) + kappa - top, 700.0)))
        sums = g.T @ np.column_stack([r, Z * r[:, None]])
        P1, PZ, _, _ = refine.e_step(Y, Z, 0.05, 0.1, None, normals, kappa)
        assert np.array_equal(P1, sums[:, 0]) and np.array_equal(PZ, sums[:, 1:])


def test_vertex_normals_are_unsigned_and_normal_to_the_shape():
    """A circle's normals are radial and a sphere's too (up to sign), whichever way each cell is
    oriented; a point list without cells has none."""
    from modalmorph.correspond.normals import vertex_normals
    t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    P = np.column_stack([np.cos(t), np.sin(t)])
    loop = list(range(40)) + [0]
    n = vertex_normals(Shape(P, lines=[loop]))
    np.testing.assert_allclose(np.abs(np.sum(n * P, axis=1)), 1.0, atol=2e-3)
    pytest.importorskip("vtkmodules")
    from vtkmodules.vtkFiltersSources import vtkSphereSource
    from modalmorph.io.vtkio import shape_from_polydata
    src = vtkSphereSource()
    src.SetThetaResolution(24)
    src.SetPhiResolution(16)
    src.Update()
    S = shape_from_polydata(src.GetOutput())
    tris = np.asarray(S.triangles())
    flipped = tris.copy()
    flipped[::2] = flipped[::2, ::-1]
    a = vertex_normals(S)
    b = vertex_normals(Shape(S.points, polys=[list(r) for r in flipped]))
    radial = S.points / np.linalg.norm(S.points, axis=1, keepdims=True)
    np.testing.assert_allclose(np.abs(np.sum(a * radial, axis=1)), 1.0, atol=0.02)
    np.testing.assert_allclose(np.abs(np.sum(a * b, axis=1)), 1.0, atol=1e-9)
    assert vertex_normals(Shape(P)) is None


def test_contour_normals_turn_with_a_traced_contour():
    """A staircase traced on the pixel grid: its corners join two unit segments at a right angle,
    where the segments' tensor is isotropic (its eigenvector followed the rounding, up to 88
    degrees off on a real slice).  There the normal is the chord's between the two neighbours (the
    corner's diagonal), on a straight run the run's: the same normals, turned, for the contour
    turned."""
    from modalmorph.correspond.normals import vertex_normals
    steps = [(0, 0), (1, 0), (1, 1), (2, 1), (2, 2), (3, 2), (4, 2), (4, 3), (4, 4), (3, 4), (2, 4),
             (1, 4), (0, 4), (0, 3), (0, 2), (0, 1)]
    P = np.array(steps, dtype=np.float64)
    loop = list(range(len(P))) + [0]
    n = vertex_normals(Shape(P, lines=[loop]))
    np.testing.assert_allclose(np.abs(n[1]), [np.sqrt(0.5), np.sqrt(0.5)], atol=1e-12)
    np.testing.assert_allclose(np.abs(n[10]), [0.0, 1.0], atol=1e-12)
    for degrees in (40.0, 123.0):
        turn = rotation2(degrees)
        turned = vertex_normals(Shape(3.0 * P @ turn.T + 5.0, lines=[loop]))
        np.testing.assert_allclose(np.abs(np.sum(turned * (n @ turn.T), axis=1)), 1.0, atol=1e-12)


def test_surface_normals_turn_with_a_voxel_face_surface():
    """A voxel block's surface (two triangles per face square): along its edges and at its
    corners planar fans of one area meet at right angles, where the triangles' tensor has no
    single principal direction (its eigenvector followed the rounding: on a voxel ellipsoid 420
    of 610 normals came out up to 90 degrees from the turned ones).  There the normal is the area
    vector within the tied eigenvectors' span (the fans' bisector, a corner's diagonal): the same
    normals, turned, for the surface turned."""
    from scipy.spatial.transform import Rotation
    from modalmorph.correspond.normals import vertex_normals
    from test_fuzz_api import _voxel_block
    block = _voxel_block(2)
    n = vertex_normals(block)
    diagonal = np.sort(np.abs(n), axis=1)
    bisectors = np.all(np.abs(diagonal - [0.0, np.sqrt(0.5), np.sqrt(0.5)]) < 1e-12, axis=1)
    corners = np.all(np.abs(diagonal - np.sqrt(1.0 / 3.0)) < 1e-12, axis=1)
    assert bisectors.any() and corners.any(), (bisectors.sum(), corners.sum())
    for rotvec in ([0.3, -0.5, 0.4], [1.2, 0.1, -2.0]):
        R = Rotation.from_rotvec(rotvec).as_matrix()
        turned = vertex_normals(Shape(2.5 * block.points @ R.T + 7.0, polys=block.polys))
        np.testing.assert_allclose(np.abs(np.sum(turned * (n @ R.T), axis=1)), 1.0, atol=1e-12)


def test_voxel_masks_on_one_grid_match_alike_in_any_pose():
    """Two ellipsoidal masks on one voxel grid, exported face by face (bench/bench_voxel_pose.py's
    smaller pair, 288 -> 282 vertices): many source vertices land exactly on one target vertex, so
    goal triangles collapse to a point or a line.  Such a triangle counts as folded in every pose;
    when the test was the sign of its rounding, 29 or 32 of them were, by pose, and Debian's
    numpy 1.24 moved the matched positions by 4.8e-3 of the diagonal when both shapes turned 40
    degrees (now 1.4e-11 on both stacks)."""
    from bench_voxel_pose import PAIRS, ellipsoid, voxel_surface
    source, target = (voxel_surface(ellipsoid(axes)) for axes in PAIRS[1])
    R = Rotation.from_rotvec(np.radians(40.0) * np.array([0.3, -0.5, 0.4]) / np.sqrt(0.5)).as_matrix()
    base = mm.match(source, target)
    turned = mm.match(Shape(source.points @ R.T, polys=source.polys),
                      Shape(target.points @ R.T, polys=target.polys))
    moved = np.linalg.norm(turned.positions @ R - base.positions, axis=1)
    assert moved.max() < 1e-8 * bbox_diagonal(target.points), moved.max()


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), corners=st.integers(2, 3), cells=st.integers(1, 40))
def test_vertex_normal_tensor_sums_are_add_at_bit_for_bit(seed, corners, cells):
    """The per-vertex sums of the cells' tensors (one bincount) equal np.add.at once per corner,
    bit for bit, with vertices repeated within and across cells and some in no cell."""
    from modalmorph.correspond.normals import _corner_sums
    rng = np.random.default_rng(seed)
    c = rng.integers(0, 12, size=(cells, corners))
    values = rng.normal(size=(cells, corners * corners)) * rng.exponential(size=(cells, 1))
    want = np.zeros((15, corners * corners))
    for corner in range(corners):
        np.add.at(want, c[:, corner], values)
    assert np.array_equal(_corner_sums(c, values, 15), want)


@pytest.mark.parametrize("dim", [2, 3])
def test_rotation_prior_moves_the_fit_from_the_data_towards_the_prior(dim):
    """fit_similarity(prior=(R0, k)): k = 0 is the plain fit, a huge k returns R0, and between
    them the angle to R0 falls as k grows; centroids and scale stay those of the pairs."""
    rng = np.random.default_rng(3)
    x = rng.normal(size=(50, dim))
    axis = np.array([0.0, 0.0, 1.0]) if dim == 2 else np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    turn = Rotation.from_rotvec(np.deg2rad(30) * axis).as_matrix()[:dim, :dim]
    y = 1.7 * x @ turn.T + 0.4
    plain = fit_similarity(x, y)
    np.testing.assert_allclose(fit_similarity(x, y, prior=(np.eye(dim), 0.0)).rotation, plain.rotation)
    np.testing.assert_allclose(plain.rotation, turn, atol=1e-9)
    angles = [matching.rotation_angle(fit_similarity(x, y, prior=(np.eye(dim), k)).rotation)
              for k in (1.0, 30.0, 300.0, 1e9)]
    assert 30.0 > angles[0] > angles[1] > angles[2] > angles[3] and angles[3] < 1e-3


@pytest.mark.parametrize("element", ["sclaroff", "axial"])
def test_real_slices_keep_their_scanner_orientation(element):
    """Sunnybrook HF (CC0, embedded) ED -> ES slices 1 and 4 at full resolution, one scanner
    frame: the matched positions' rotation stays small, in the image's own pose and turned with
    it, where the correspondence is the same.  Sclaroff's element: the similarity-first path alone
    turned them by 40 and 29 degrees
    before its rotation prior (now 5-6 and 13 in every pose).  Bars: their uninformative modal
    matches (objective 0.98) turned them by 48 and 19 degrees as the registration's start; from
    the given orientation 18 and 7; now from Sclaroff's element's modal matches (objectives 0.26
    and 0.28) 21-25 and 13 in twelve poses 30 degrees apart (with qhull's own triangulation, whose
    ties on the pixel grid fell with the pose, 20-26 and 7-15).  The third contour path (no
    rotation prior), kept by sigma^2 alone, turned them by 41 and 30 (Sclaroff) and 39 and 28
    degrees (bars); its fit needs too much deformation here to be kept (CONGRUENT_ENERGY).  The
    bars' bound is the EM's own fit: run plain to convergence (5,000 iterations, no
    extrapolation) it turns slice 1 by 28.3 degrees; its 20-26 before were slides that
    MAX_ITERATIONS cut short, and the extrapolated EM now reaches 28.4 (slice 4: 23.2)."""
    from importlib import resources
    pytest.importorskip("vtkmodules")
    from modalmorph.io.vtkio import read_polydata, shape_from_polydata
    base = resources.files("modalmorph") / "data" / "sunnybrook" / "SC-HF-I-07" / "2d"
    bound = 20.0 if element == "sclaroff" else 30.0
    turn = rotation2(40.0)
    for i in (1, 4):
        shapes = []
        for phase in ("ED", "ES"):
            with resources.as_file(base / f"slice{i:02d}_{phase}.vtp") as p:
                shapes.append(shape_from_polydata(read_polydata(p), dim=2))
        positions = []
        for pose in (np.eye(2), turn):
            posed = [Shape(s.points @ pose.T, s.lines) for s in shapes]
            m = mm.match(*posed, element=element)
            turned = matching.rotation_angle(fit_similarity(posed[0].points, m.positions).rotation)
            assert turned < bound, (i, turned)
            assert m.info["refine"]["start"] == ("modal matches" if element == "sclaroff" else
                                                 "modal matches, of Sclaroff's element (the bars' "
                                                 "are uninformative)")
            positions.append(m.positions @ pose)
        # The same correspondence in both poses (the traced contours' normals and bars turned with
        # them: before, slice 1's matches moved by 2 % of the diagonal).
        diagonal = bbox_diagonal(shapes[1].points)
        np.testing.assert_allclose(positions[1], positions[0], atol=1e-6 * diagonal)


def test_segment_points_lie_on_the_segments_with_their_normals():
    """Three points inside each segment of a square, at its quarter marks, each with the
    segment's unit normal (perpendicular to it)."""
    from modalmorph.correspond.normals import SEGMENT_POINTS, segment_points
    P = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    segments = np.array([[0, 1], [1, 2], [2, 3], [3, 0]])
    points, normals = segment_points(P, segments)
    assert SEGMENT_POINTS == 3 and points.shape == normals.shape == (12, 2)
    on_first = points[np.isclose(points[:, 1], 0.0)]
    np.testing.assert_allclose(np.sort(on_first[:, 0]), [0.5, 1.0, 1.5])
    assert np.all(np.isclose(np.abs(normals[np.isclose(points[:, 1], 0.0)][:, 1]), 1.0))
    edge = P[segments[:, 1]] - P[segments[:, 0]]
    np.testing.assert_allclose(np.einsum("ij,ij->i", normals, np.tile(edge, (3, 1))), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0)


def test_registration_keeps_the_better_fitting_of_its_two_paths(monkeypatch):
    """register_vertices runs the free-mode path, the similarity-first path and the similarity
    without a rotation prior then the modes from the start, continues each against the whole
    contour (its vertices and the points between them) from its own sigma^2, and keeps the
    continuation of the first two with the smaller sigma^2 there, unless the fourth path (the
    similarity-first path run against the whole contour from the start) fits better with no more
    elastic energy (each run recorded; the third, measured at a sigma^2 1.000001 times theirs on
    this contour, is not kept)."""
    from modalmorph.correspond.normals import SEGMENT_POINTS
    pair = synthetic.contour_pair(seed=0)
    runs = []
    original = refine.register

    def recording(X, Z, Phi, lam, start, sigma2, *args, **kwargs):
        reg = original(X, Z, Phi, lam, start, sigma2, *args, **kwargs)
        energy = refine.elastic_energy(reg, lam) if lam.size else 0.0
        runs.append((Phi.shape[2], kwargs.get("neighbours", "fine"), sigma2, reg.sigma2, len(Z),
                     energy))
        return reg

    monkeypatch.setattr(refine, "register", recording)
    m = mm.match(pair.source, pair.target)
    coarse = [r for r in runs if r[1] is None]
    assert [r[0] > 0 for r in coarse] == [True, False, True, False, True, True, True, True,
                                          False, True]
    n2 = pair.target.n
    assert [r[4] for r in coarse] == [n2] * 5 + [n2 * (1 + SEGMENT_POINTS)] * 5
    assert (coarse[5][2], coarse[6][2], coarse[7][2]) == (coarse[0][3], coarse[2][3], coarse[4][3])
    assert coarse[3][2] == coarse[0][2] and coarse[4][2] == coarse[3][3]
    assert coarse[9][2] == coarse[8][3]
    held = min(coarse[5], coarse[6], key=lambda r: r[3])
    whole = coarse[9]
    kept = whole if whole[3] < held[3] and whole[5] <= held[5] else held
    assert m.info["refine"]["sigma"] == pytest.approx(np.sqrt(kept[3]) * frame_of(pair.target.points).scale)


def test_posterior_survives_a_tiny_variance():
    """sigma^2 = 1e-9: a target point on a source point is explained by it (posterior 1), one 0.2
    away by the outlier component (posterior 0), without overflow or NaN."""
    Y = np.array([[0.0, 0.0], [1.0, 0.0]])
    Z = np.array([[0.0, 0.0], [1.0, 0.2]])
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        P1, PZ, _, n_p = refine.e_step(Y, Z, 1e-9, 0.1, None)
    assert np.all(np.isfinite(P1)) and np.all(np.isfinite(PZ))
    np.testing.assert_allclose(P1, [1.0, 0.0], atol=1e-12)


def test_modal_m_step_solves_the_regularised_normal_equations():
    rng = np.random.default_rng(1)
    n, dim, r = 30, 3, 5
    X, Phi, lam = rng.normal(size=(n, dim)), rng.normal(size=(n, dim, r)), np.linspace(1, 9, r)
    P1, PZ = rng.uniform(0.2, 1.0, n), rng.normal(size=(n, dim))
    sim = Similarity(Rotation.from_rotvec([0.2, -0.1, 0.3]).as_matrix(), 1.3, np.array([0.1, 0.0, -0.2]))
    sigma2, n_p, alpha = 0.05, float(P1.sum()), 2.0
    w = refine.m_step_modes(X, Phi, lam, sim, P1, PZ, sigma2, n_p, alpha)
    # Minimiser of sum_i P1_i |zhat_i - s R (x_i + Phi_i w) - t|^2 / (2 sigma^2) + alpha N_P/2 w' L w.
    zhat = PZ / P1[:, None]
    A = np.sqrt(P1)[:, None, None] * sim.scale * np.einsum("ab,nbr->nar", sim.rotation, Phi)
    b = np.sqrt(P1)[:, None] * (zhat - sim.apply(X))
    lhs = np.vstack([A.reshape(-1, r) / np.sqrt(sigma2), np.sqrt(alpha * n_p) * np.diag(np.sqrt(lam))])
    rhs = np.concatenate([b.ravel() / np.sqrt(sigma2), np.zeros(r)])
    np.testing.assert_allclose(w, np.linalg.lstsq(lhs, rhs, rcond=None)[0], rtol=1e-9)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("spin", [0.0, 5.0])
def test_similarity_m_step_is_the_weighted_fit_to_the_virtual_targets(dim, spin):
    """m_step_similarity, written from the posterior sums, is geometry.fit_similarity of the
    deformed source onto zhat = PZ / P1 with weights P1 (and the same rotation prior), to
    rounding; a point of zero mass changes nothing."""
    rng = np.random.default_rng(dim)
    U, P1 = rng.normal(size=(25, dim)), rng.uniform(0.1, 1.0, 25)
    P1[3] = 0.0
    zhat = U @ rng.normal(size=(dim, dim)) + 0.1 * rng.normal(size=(25, dim))
    PZ = P1[:, None] * zhat
    R0 = Rotation.from_rotvec([0.0, 0.0, 0.4]).as_matrix()[:dim, :dim]
    prior = (R0, spin) if spin else None
    got = refine.m_step_similarity(U, P1, PZ, prior)
    live = P1 > 0
    want = fit_similarity(U[live], zhat[live], weights=P1[live], prior=prior)
    np.testing.assert_allclose(got.rotation, want.rotation, atol=1e-12)
    assert got.scale == pytest.approx(want.scale, rel=1e-12)
    np.testing.assert_allclose(got.translation, want.translation, atol=1e-12)


def test_weighted_similarity_ignores_zero_weights_and_equals_unweighted_for_equal_weights():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(20, 3))
    truth = Similarity(Rotation.from_rotvec([0.3, 0.2, -0.4]).as_matrix(), 0.7, np.array([1.0, 2.0, 3.0]))
    y = truth.apply(x)
    y[:5] += rng.normal(size=(5, 3))                     # five wrong pairs, weighted 0
    w = np.r_[np.zeros(5), np.ones(15)]
    fit = fit_similarity(x, y, weights=w)
    np.testing.assert_allclose(fit.rotation, truth.rotation, atol=1e-12)
    assert fit.scale == pytest.approx(0.7, rel=1e-12)
    same = fit_similarity(x, y, weights=np.full(20, 3.0))
    plain = fit_similarity(x, y)
    np.testing.assert_allclose(same.rotation, plain.rotation, atol=1e-12)
    assert same.scale == pytest.approx(plain.scale, rel=1e-12)


@pytest.mark.parametrize("neighbours", [None, 8])
def test_register_recovers_a_modal_displacement_exactly(neighbours):
    """The target is the source (same sampling) moved by a similarity and three of its own modes:
    from that similarity and w = 0, the EM ends on the target, with w the modal amplitudes."""
    pts = synthetic.surface_pair(200, 10, seed=1).source.points
    X = frame_of(pts).apply(pts)
    Phi, lam = refine.vertex_basis(gaussian_modes(X, 0.4, MAT), 10, X)
    w_true = np.r_[0.04, -0.03, 0.02, np.zeros(7)]
    truth = Similarity(Rotation.from_rotvec([0.2, -0.3, 0.1]).as_matrix(), 0.9, np.array([0.1, -0.05, 0.0]))
    Z = truth.apply(X + Phi @ w_true)
    reg = refine.register(X, Z, Phi, lam, truth, 0.01, neighbours=neighbours, stiffness=1e-4,
                          iterations=500, tolerance=1e-12)
    assert np.max(np.linalg.norm(reg.positions - Z, axis=1)) < 1e-4
    np.testing.assert_allclose(reg.weights, w_true, atol=1e-3)


def _scaled_turn(a: float, b: float) -> np.ndarray:
    """The 2D scaled rotation [[a, -b], [b, a]] (scaled rotations are a linear space in 2D)."""
    return np.array([[a, -b], [b, a]])


@settings(max_examples=40, deadline=None)
@given(rho=st.floats(0.3, 0.995), seed=st.integers(0, 2**16))
def test_extrapolation_lands_on_the_limit_of_a_geometric_tail(rho, seed):
    """Iterates theta_k = theta* + rho^k d (the linear tail of an EM) are extrapolated onto theta*
    (SQUAREM is exact there) when the factor is free, and only part of the way when it is limited
    below 1 / (1 - rho)."""
    rng = np.random.default_rng(seed)
    X, Phi = rng.standard_normal((5, 2)), rng.standard_normal((5, 2, 3))
    star, d = rng.standard_normal(2 + 2 + 3 + 1), rng.standard_normal(2 + 2 + 3 + 1)
    star[0] = 1.0 + abs(star[0])                                     # a positive scale at the limit

    def state(theta):
        A = _scaled_turn(theta[0], theta[1])
        scale = float(np.hypot(theta[0], theta[1]))
        sim = Similarity(A / scale, scale, theta[2:4])
        U = refine.displaced(X, Phi, theta[4:7])
        return refine._State(sim, theta[4:7], U, sim.apply(U), float(np.exp(theta[7])))

    history = [state(star + 0.01 * rho ** k * d) for k in range(3)]
    jumped = refine._extrapolated(history, X, Phi, np.inf)
    want = state(star)
    assert jumped.similarity.scale == pytest.approx(want.similarity.scale, rel=1e-7)
    np.testing.assert_allclose(jumped.similarity.rotation, want.similarity.rotation, atol=1e-7)
    np.testing.assert_allclose(jumped.weights, want.weights, atol=1e-7)
    np.testing.assert_allclose(jumped.positions, want.positions, atol=1e-6)
    assert jumped.sigma2 == pytest.approx(want.sigma2, rel=1e-7)
    if 1.0 / (1.0 - rho) > 2.0:
        limited = refine._extrapolated(history, X, Phi, 2.0)
        # theta_0 - 2 a r + a^2 v at a = -2: 8 plain steps' worth of the way to the limit.
        np.testing.assert_allclose(refine._parameters(limited), refine._parameters(state(
            star + 0.01 * d * (1 + 4 * (rho - 1) + 4 * (rho - 1) ** 2))), atol=1e-9)


@pytest.mark.parametrize("element", ["sclaroff", "axial"])
def test_accelerated_em_reaches_the_plain_ems_fit_in_fewer_iterations(element):
    """A real contour (Sunnybrook HF slice 3 ED -> ES at paper size, embedded CC0 data) and its EM
    paths from the modal start, run to a tight tolerance: the extrapolated EM ends where the plain
    one does (sigma^2 within 1e-4, positions within 1e-3 of a node spacing) in half the
    iterations or fewer."""
    c = _case("sunnybrook-hf-s3-paper")
    S, T = (frame_of(s.points).apply(s.points) for s in (c.source, c.target))
    model = mm.match(c.source, c.target, element=element, refine="none")
    m = model.target_index >= 0
    start = fit_similarity(S[m], T[model.target_index[m]])
    Phi, lam = refine.vertex_basis(gaussian_modes(S, 0.4, MAT), refine.DEFORMATION_MODES, S)
    sigma2 = refine.spread_variance(start.apply(S), T)
    plain = refine.register(S, T, Phi, lam, start, sigma2, neighbours=None, accelerate=0.0,
                            iterations=2000, tolerance=1e-7)
    fast = refine.register(S, T, Phi, lam, start, sigma2, neighbours=None, iterations=2000,
                           tolerance=1e-7)
    spacing = np.median(np.linalg.norm(np.diff(T, axis=0), axis=1))
    assert fast.sigma2 == pytest.approx(plain.sigma2, rel=1e-4)
    assert np.max(np.linalg.norm(fast.positions - plain.positions, axis=1)) < 1e-3 * spacing
    # Measured: 105 against 305 iterations (Sclaroff's start), 95 against 232 (bars').
    assert fast.iterations < 0.5 * plain.iterations, (fast.iterations, plain.iterations)


@pytest.mark.parametrize("element", ["sclaroff", "axial"])
def test_a_real_slide_runs_to_convergence_not_to_the_cap(element, monkeypatch):
    """Sunnybrook SC-N-02 slice 8 ED -> ES (CC0, embedded, full resolution): a contour sliding
    along its target gathers speed, so a jump down the slide takes a longer step than the plain
    iteration before it.  Kept on the step alone, its third path (the similarity without a
    rotation prior) stopped at MAX_ITERATIONS with both elements; kept also on sigma^2, every EM
    run of the match converges."""
    from importlib import resources
    pytest.importorskip("vtkmodules")
    from modalmorph.io.vtkio import read_polydata, shape_from_polydata
    base = resources.files("modalmorph") / "data" / "sunnybrook" / "SC-N-02" / "2d"
    shapes = []
    for phase in ("ED", "ES"):
        with resources.as_file(base / f"slice08_{phase}.vtp") as p:
            shapes.append(shape_from_polydata(read_polydata(p), dim=2))
    runs = []
    register = refine.register

    def recorded(*args, **kwargs):
        runs.append(register(*args, **kwargs))
        return runs[-1]

    monkeypatch.setattr(refine, "register", recorded)
    mm.match(*shapes, element=element)
    assert len(runs) == 10
    assert all(r.converged and r.iterations < refine.MAX_ITERATIONS for r in runs), \
        [r.iterations for r in runs]


def test_registration_reports_whether_its_em_converged():
    """``converged`` is true only when sigma^2 settled before the iteration limit (with or
    without the extrapolated tail), and ``mm.match`` reports the kept fit's."""
    c = _case("sunnybrook-hf-s3-paper")
    S, T = (frame_of(s.points).apply(s.points) for s in (c.source, c.target))
    model = mm.match(c.source, c.target, refine="none")
    m = model.target_index >= 0
    start = fit_similarity(S[m], T[model.target_index[m]])
    Phi, lam = refine.vertex_basis(gaussian_modes(S, 0.4, MAT), refine.DEFORMATION_MODES, S)
    sigma2 = refine.spread_variance(start.apply(S), T)
    for accelerate in (0.0, refine.ACCELERATION_ONSET):
        short = refine.register(S, T, Phi, lam, start, sigma2, neighbours=None, iterations=3,
                                accelerate=accelerate)
        full = refine.register(S, T, Phi, lam, start, sigma2, neighbours=None, accelerate=accelerate)
        assert short.iterations == 3 and not short.converged
        assert full.iterations < refine.MAX_ITERATIONS and full.converged
    assert mm.match(c.source, c.target).info["refine"]["converged"] is True


# ----------------------------------------------------------------------------- orientation rule

def test_near_symmetric_axes_are_found_from_the_principal_variances():
    rng = np.random.default_rng(3)
    u = rng.normal(size=(2000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    spheroid = u * [2.0, 1.0, 1.03]                       # symmetric about x
    axes = matching.near_symmetric_axes(spheroid)
    assert len(axes) == 1 and abs(axes[0][0]) > 0.99
    assert matching.near_symmetric_axes(u * [2.0, 1.0, 0.5]) == []
    assert len(matching.start_rotations(spheroid)) == 9 and len(matching.start_rotations(u * [2, 1, .5])) == 7


def test_spin_starts_are_the_turns_about_an_axis_of_near_symmetry():
    """The spheroid is near-symmetric about x, its largest-variance (last) principal axis: of the
    starts of start_rotations, the two turns of 25 degrees about x (starts 5 and 6) and the two of
    50 degrees about it (7 and 8) are spins, and each start is a spin exactly when it turns about
    x; a contour's turns are spins exactly when it is near-circular."""
    rng = np.random.default_rng(3)
    u = rng.normal(size=(2000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    spheroid = u * [2.0, 1.0, 1.03]
    spins = matching.spin_starts(spheroid)
    starts = matching.start_rotations(spheroid)
    assert spins.tolist() == [False] * 5 + [True] * 4
    axis = matching.near_symmetric_axes(spheroid)[0]
    for R, spin in zip(starts[1:], spins[1:]):
        turned_axis = Rotation.from_matrix(R).as_rotvec()
        assert (abs(turned_axis @ axis) / np.linalg.norm(turned_axis) > 0.999) == spin
    assert not matching.spin_starts(u * [2.0, 1.0, 0.5]).any()
    circle = np.column_stack([np.cos(np.linspace(0, 6, 40)), np.sin(np.linspace(0, 6, 40))])
    assert matching.spin_starts(circle).tolist() == [False] + [True] * 4
    assert not matching.spin_starts(circle * [2.0, 1.0]).any()


@pytest.mark.parametrize("turned, wins", [(0.95, 0), (0.89, 1)])
def test_given_orientation_wins_unless_a_turned_start_is_clearly_better(monkeypatch, turned, wins):
    """Objectives 1.0 (given orientation) and ``turned`` (the first turned start): the turned run
    replaces the given one only below (1 - ORIENTATION_MARGIN) of its objective."""
    X = _ellipse(30)
    calls = []

    def fake(X1, X2, F1, F2, runs, rotation, rule, max_affinity, iterations, resume=None, **options):
        score = 1.0 if not calls else (turned if len(calls) == 1 else 5.0)
        calls.append(rotation)
        return (np.full((3, 3), score), None, None, rotation, 1, None)

    monkeypatch.setattr(matching, "alternate", fake)
    run = matching.best_alternation(X, X, None, None, None, "global", 4.0)
    assert run[-1]["start"] == wins
    np.testing.assert_allclose(run[3], calls[wins])


@pytest.mark.parametrize("dim, ratio, kept, spin", [(3, 0.90, "turned", False), (3, 0.97, "given", False),
                                                   (2, 1.03, "turned", False), (2, 1.08, "given", False),
                                                   (3, 0.5, "given", True), (2, 1.08, "given", True),
                                                   (2, 0.5, "turned", True)])
def test_sigma2_decides_between_a_turned_start_and_the_given_orientation(
        monkeypatch, dim, ratio, kept, spin):
    """With the given orientation's matches beside a turned start's, the refinement registers from
    both (the turned start's sigma^2 ``ratio`` times the other's).  A surface keeps the turned
    start's only when its sigma^2 is below (1 - TURNED_MARGIN) of the other's.  A 3D turned start
    that spun the source about an axis of near-symmetry (``spin``) is not registered at all, however
    well it would fit: the given orientation's matches are the start.  A contour (spun or not)
    keeps the turned start's unless the given orientation's sigma^2 is below (1 - TURNED_MARGIN)
    of its own."""
    from modalmorph.correspond import vertices
    from modalmorph.options import make_options
    from modalmorph.pipeline import _build
    p = synthetic.surface_pair(60, 50, seed=1) if dim == 3 else synthetic.contour_pair(seed=1)
    models = _build(p.source, p.target, make_options(), None, {})
    n1, n2 = p.source.n, p.target.n
    turned_index, given_index = np.arange(n1) % n2, (np.arange(n1) + 3) % n2
    starts = []

    def fake(V1, V2, Phi, lam, start, normals=None, between=None, **options):
        starts.append(start)
        return refine.Registration(positions=start.apply(V1), similarity=start,
                                   weights=np.zeros(lam.size), sigma2=1.0 if len(starts) == 2 else ratio,
                                   outlier_constant=0.1, iterations=10 * len(starts))

    monkeypatch.setattr(vertices, "register_vertices", fake)
    vm = vertices.refined_vertices(p.source, p.target, models.frame1, models.modes1, turned_index,
                                   modal_objective=0.1, given_index=given_index, spin=spin)
    V1 = models.frame1.apply(p.source.points)
    V2 = frame_of(p.target.points).apply(p.target.points)
    if dim == 3 and spin:
        assert len(starts) == 1 and vm.info["iterations"] == 10
        np.testing.assert_allclose(starts[0].rotation, fit_similarity(V1, V2[given_index]).rotation)
        assert "spun the source about an axis of near-symmetry" in vm.info["start"]
        return
    np.testing.assert_allclose(starts[0].rotation, fit_similarity(V1, V2[turned_index]).rotation)
    np.testing.assert_allclose(starts[1].rotation, fit_similarity(V1, V2[given_index]).rotation)
    assert len(starts) == 2 and vm.info["iterations"] == 30
    assert vm.info["start"].startswith("modal matches from the given") == (kept == "given")
    # The cases straddle the margin: 1 - m in 3D, 1 / (1 - m) on a contour.
    m = vertices.TURNED_MARGIN
    assert abs(ratio - ((1.0 - m) if dim == 3 else 1.0 / (1.0 - m))) > 0.01


def test_contour_turned_far_is_recovered_by_a_turned_start():
    """A real failure of the given orientation (a contour turned 45 degrees) is overruled."""
    pair = synthetic.contour_pair(angle_deg=45.0, seed=0)
    m = mm.match(pair.source, pair.target, refine="none")
    assert m.info["orientation"]["start"] != 0
    assert pair.precision_recall(m.target_index)[0] >= 0.9


# ----------------------------------------------------------------------------- real shapes

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))


def _case(name):
    pytest.importorskip("vtkmodules")
    import cases
    try:
        return cases.case(name)
    except cases.CaseUnavailable as exc:
        pytest.skip(str(exc))


def _drawn(number, seed):
    """Case ``number`` of ``bench/bench_sweep.py --seed`` ``seed`` (skipped without its data)."""
    pytest.importorskip("vtkmodules")
    import cases
    from bench_sweep import draw_case
    try:
        return draw_case(number, seed)
    except cases.CaseUnavailable as exc:
        pytest.skip(str(exc))


def _rigid_cpd(c):
    pycpd = pytest.importorskip("pycpd")
    f1, f2 = frame_of(c.source.points), frame_of(c.target.points)
    moved, _ = pycpd.RigidRegistration(X=f2.apply(c.target.points), Y=f1.apply(c.source.points),
                                       max_iterations=150, tolerance=1e-5).register()
    return c.score(c.project(f2.undo(moved)))


@pytest.mark.parametrize("name", ["sunnybrook-hf-s3-paper", "cap-endo-paper", "cap-epi-ed-es"])
def test_refined_is_at_least_as_precise_as_rigid_cpd_on_real_shapes(name):
    """Sunnybrook contour 32 -> 28 (warped, turned 10 deg) and the CAP LV (120 -> 108, turned 20 deg,
    near-symmetric; 700 -> 640 epicardium ED -> ES, turned 30 deg): every vertex matched, at least as
    precise as rigid CPD after centring and scaling (measured: 1.00 / 0.95 / 1.00 against
    1.00 / 0.93 / 1.00), and more precise than the paper's method alone."""
    c = _case(name)
    m = mm.match(c.source, c.target)
    refined = c.score(m.positions)
    assert refined["matched"] == 1.0 and np.all(m.target_index >= 0)
    assert refined["precision"] >= _rigid_cpd(c)["precision"]
    paper = mm.match(c.source, c.target, refine="none")
    ok = paper.target_index >= 0
    paper_positions = np.where(ok[:, None], c.target.points[np.maximum(paper.target_index, 0)], np.nan)
    assert refined["correct"] > c.score(paper_positions)["correct"]


def test_near_circular_contour_turned_20_degrees_does_not_slide():
    """Sunnybrook HF slice 3 (CC0, embedded), 96 -> 80 points, bent, warped, turned 20 deg, scale
    0.85: with the modes free from the start the contour slid round (precision 0.67, open3d's
    point-to-plane ICP 1.00); the similarity-first path and the normals hold it (measured 0.98)."""
    c = _case("sunnybrook-hf-s3")
    score = c.score(mm.match(c.source, c.target).positions)
    assert score["matched"] == 1.0 and score["precision"] >= 0.95


def test_congruent_contour_turned_20_degrees_is_not_held_at_its_start():
    """Sunnybrook HF slice 8 ED (CC0, embedded), 76 -> 63 points, slightly warped, turned 20 deg
    (drawn as case 8 of ``bench/bench_sweep.py --seed 22``, parameters rounded): the registration
    starts from the given orientation, and the rotation prior of the similarity-first path held it
    there (precision 0.00); the third path, without that prior, fits nearly undeformed and better,
    and is kept (measured 1.00)."""
    pytest.importorskip("vtkmodules")
    import cases
    full = cases.sunnybrook_contour("SC-HF-I-07", 8, "ED")
    c = cases.contour_case("turned", full, 76, 63, cases.Warp(bend=0.011, amplitude=0.056, seed=2108352602),
                           cases.Pose(angle_deg=20.0, scale=1.04, shift=0.1, seed=2108352602), (0.53, 0.05),
                           "Sunnybrook contour", cases.SUNNYBROOK_DATA, symmetric=True)
    m = mm.match(c.source, c.target)
    score = c.score(m.positions)
    assert score["matched"] == 1.0 and score["precision"] >= 0.95


@pytest.mark.parametrize("element", ["sclaroff", "axial"])
def test_bar_contour_turned_26_degrees_starts_from_the_gaussian_modal_matches(element):
    """Sunnybrook N slice 2 ED (CC0, embedded), 74 -> 78 points, warped, turned 26 deg, scale 0.88
    (drawn as case 15 of ``bench/bench_sweep.py --seed 23``, parameters rounded).  The bar truss's
    own modal matches are uninformative on a contour, so its registration started from the given
    orientation and kept it (precision 0.00); it now starts from Sclaroff's element's modal
    matches, as Sclaroff's element does (measured 1.00 with either element)."""
    pytest.importorskip("vtkmodules")
    import cases
    full = cases.sunnybrook_contour("SC-N-02", 2, "ED")
    c = cases.contour_case("turned bars", full, 74, 78, cases.Warp(bend=0.0018, amplitude=0.044, seed=115914087),
                           cases.Pose(angle_deg=26.4, scale=0.876, shift=0.136, seed=115914087), (0.28, 0.80),
                           "Sunnybrook contour", cases.SUNNYBROOK_DATA, symmetric=True)
    m = mm.match(c.source, c.target, element=element)
    score = c.score(m.positions)
    assert score["matched"] == 1.0 and score["precision"] >= 0.95
    assert m.info["refine"]["start"].startswith("modal matches")
    assert ("Sclaroff's element" in m.info["refine"]["start"]) == (element == "axial")
    if element == "axial":
        assert m.info["modal_objective"] > vertices.INFORMATIVE_OBJECTIVE
        assert m.info["refine"]["start_objective"] <= vertices.INFORMATIVE_OBJECTIVE


def test_bar_contour_without_a_gaussian_model_starts_from_the_given_orientation(monkeypatch):
    """When Sclaroff's model of the bars' contours fails (a ModalMorphError), the bars'
    registration starts from the given orientation, as it did before that start existed."""
    from modalmorph import pipeline
    from modalmorph.errors import ModalMorphError

    def refuse(models, opts):
        raise ModalMorphError("no Gaussian model here")

    monkeypatch.setattr(pipeline, "_gaussian_start", refuse)
    c = synthetic.contour_pair(40, 36, angle_deg=5.0, seed=2)
    m = mm.match(c.source, c.target, element="axial")
    assert m.info["modal_objective"] > vertices.INFORMATIVE_OBJECTIVE
    assert m.info["refine"]["start"] == "given orientation (modal matches uninformative)"
    assert np.all(m.target_index >= 0)


def test_bar_surfaces_keep_the_given_orientation_start():
    """In 3D the bars' uninformative modal matches still leave the given orientation as the start
    (the Gaussian element's start traded gains for spun CAP epicardia there)."""
    s = synthetic.surface_pair(60, 50, angle_deg=10.0, seed=0)
    m = mm.match(s.source, s.target, element="axial")
    if m.info["modal_objective"] > vertices.INFORMATIVE_OBJECTIVE:
        assert m.info["refine"]["start"] == "given orientation (modal matches uninformative)"
    assert "start_objective" not in m.info["refine"]


@pytest.mark.parametrize("energy, ratio, kept", [(0.001, 0.99, "free"), (0.001, 0.999, "held"),
                                                 (0.0016, 0.9, "free"), (0.002, 0.5, "held")])
def test_third_contour_path_is_kept_only_when_congruent_and_clearly_better(energy, ratio, kept):
    """_kept returns the path without a rotation prior only when its elastic energy w^T Lambda w
    is below CONGRUENT_ENERGY and its sigma^2 below (1 - FREE_SPIN_MARGIN) of the other's."""
    lam = np.array([1.0, 4.0])
    sim = Similarity(np.eye(2), 1.0, np.zeros(2))
    make = lambda w, s2: refine.Registration(np.zeros((3, 2)), sim, np.asarray(w), s2, 0.1, 1)  # noqa: E731
    held = make([0.0, 0.0], 1e-3)
    free = make([np.sqrt(energy / 2), np.sqrt(energy / 8)], ratio * 1e-3)   # w^T Lambda w = energy
    assert refine.CONGRUENT_ENERGY == 0.0018 and refine.FREE_SPIN_MARGIN == 0.005
    got = refine._kept(held, free, lam, refine.FREE_SPIN_MARGIN, refine.CONGRUENT_ENERGY)
    assert got is (free if kept == "free" else held)


def test_near_symmetric_ventricle_keeps_the_given_orientation():
    """The CAP mean LV endocardium, ED -> ES in its own scanner frame (vertex i the same material
    point; near-symmetric about its long axis, and twisted by the data itself): the given
    orientation wins, the paper's method matches every vertex exactly, and the refinement keeps
    most vertices within 1.5 spacings of their true partners (measured 0.76: the registration's
    prior is stiffer than this contraction, a known loss against the exact modal matches)."""
    pytest.importorskip("vtkmodules")
    from modalmorph.io.vtkio import read_polydata, shape_from_polydata
    import cases
    folder = cases.cap_dir()
    if not (folder / "merged_ED_endo.vtp").is_file():
        pytest.skip(f"no CAP data in {folder}")
    S = shape_from_polydata(read_polydata(folder / "merged_ED_endo.vtp"))
    T = shape_from_polydata(read_polydata(folder / "merged_ES_endo.vtp"))
    assert len(matching.near_symmetric_axes(frame_of(S.points).apply(S.points))) >= 1
    paper = mm.match(S, T, refine="none")
    assert paper.info["orientation"]["start"] == 0
    np.testing.assert_array_equal(paper.target_index, np.arange(S.n))
    m = mm.match(S, T)
    spacing = np.median(np.sort(np.linalg.norm(T.points[:, None] - T.points[None], axis=2), axis=1)[:, 1])
    err = np.linalg.norm(m.positions - T.points, axis=1)
    assert np.mean(err <= 1.5 * spacing) >= 0.7


def test_a_spun_epicardium_registers_from_the_given_orientation():
    """Drawn case 01 of ``bench/bench_sweep.py --seed 41`` (CAP epicardium ES -> ED, 519 -> 423
    vertices, turned 9.6 degrees): a start spun 21 degrees about the long axis wins the modal
    objective by 14 %, and its registration would fit 44 % better in sigma^2 while being wrong
    (precision 0.76); the refinement registers from the given orientation's matches alone (0.94;
    rigid CPD 1.00)."""
    case = _drawn(1, 41)
    m = mm.match(case.source, case.target)
    assert m.info["orientation"]["start"] != 0 and m.info["orientation"]["spin"]
    assert m.info["refine"]["start"].startswith("modal matches from the given orientation")
    assert case.score(np.asarray(m.positions))["precision"] >= 0.9


@pytest.mark.parametrize("element", ["sclaroff", "axial"])
def test_a_contour_whose_given_orientation_fits_clearly_better_registers_from_it(element):
    """Drawn case 00 of ``bench/bench_sweep.py --seed 303`` (Sunnybrook SC-N-02 slice 4 ED,
    135 -> 123 points, turned 13 degrees; CC0 data shipped with the package): a start turned 24
    degrees wins the modal objective (a spin: the contour is near-circular), and its registration
    is wrong (precision 0.00 with Sclaroff's element, 0.16 with bars); the given orientation's
    fits 21-27 % better in sigma^2 and is right (1.00; rigid CPD 1.00), so the contour keeps it."""
    case = _drawn(0, 303)
    m = mm.match(case.source, case.target, element=element)
    assert m.info["refine"]["start"].startswith("modal matches from the given orientation")
    assert case.score(np.asarray(m.positions))["precision"] >= 0.95


def test_a_contour_turned_15_degrees_keeps_its_third_path():
    """Drawn case 22 of ``bench/bench_sweep.py --seed 303`` (Sunnybrook SC-N-02 slice 3 ES,
    108 -> 109 points, turned 15 degrees; CC0 data shipped with the package): the paths under the
    rotation prior stop 7 degrees short (precision 0.19); the third contour path, the similarity
    without the prior, is right (1.00) at a sigma^2 19 % lower and an elastic energy of 0.0015,
    below CONGRUENT_ENERGY (0.0018; it was 0.0015, which lost this pair; rigid CPD 1.00)."""
    case = _drawn(22, 303)
    m = mm.match(case.source, case.target)
    assert case.score(np.asarray(m.positions))["precision"] >= 0.95


def test_a_contour_registers_from_the_given_orientation_by_its_third_path():
    """Drawn case 13 of ``bench/bench_sweep.py --seed 41`` (Sunnybrook SC-N-02 slice 6 ES,
    54 -> 55 points): a start turned 25 degrees wins the modal objective and registers to 0.50
    (rigid CPD 1.00; the truth is 12 degrees).  From the given orientation's matches the third
    contour path fits with a sigma^2 fifty times lower at an elastic energy of 0.0016: kept since
    CONGRUENT_ENERGY is 0.0018, and then preferred to the turned start's registration by sigma^2
    (TURNED_MARGIN) - both rules are needed (1.00)."""
    case = _drawn(13, 41)
    m = mm.match(case.source, case.target)
    assert m.info["refine"]["start"].startswith("modal matches from the given orientation")
    assert case.score(np.asarray(m.positions))["precision"] >= 0.95


def test_a_contour_tie_keeps_the_turned_start():
    """Drawn case 02 of ``bench/bench_sweep.py --seed 303`` with bars (Sunnybrook SC-N-02 slice 3
    ED, 95 -> 105 points): the turned start's registration is right (precision 1.00) at a sigma^2
    0.8 % above the given orientation's, which is wrong (0.00): on a contour a tie keeps the
    turned start (:data:`modalmorph.correspond.vertices.TURNED_MARGIN`)."""
    case = _drawn(2, 303)
    m = mm.match(case.source, case.target, element="axial")
    assert m.info["refine"]["start"].startswith("modal matches")
    assert not m.info["refine"]["start"].startswith("modal matches from the given")
    assert case.score(np.asarray(m.positions))["precision"] >= 0.95


@pytest.mark.parametrize("seed, number, element", [(12, 6, "sclaroff"), (12, 6, "axial"),
                                                   (88, 34, "sclaroff")])
def test_a_contour_fitted_against_the_whole_contour_from_its_start(seed, number, element):
    """Drawn cases of ``bench/bench_sweep.py`` (CC0 data shipped with the package) whose vertex
    paths, continued against the whole contour, stay in the basin their slide chose: seed 12 case
    06 (Sunnybrook SC-HF-I-07 slice 8 ED, 63 -> 57 points; 0.11 with Sclaroff's element, 0.00
    with bars) and seed 88 case 34 (SC-N-02 slice 7 ED, 129 -> 129; 0.00; drawn after the rule
    was chosen).  The fourth contour path, the similarity-first path run against the whole
    contour from the start, fits better with less deformation and is right (1.00)."""
    case = _drawn(number, seed)
    m = mm.match(case.source, case.target, element=element)
    assert case.score(np.asarray(m.positions))["precision"] >= 0.95


def test_the_whole_contour_path_must_not_deform_more():
    """Drawn case 16 of ``bench/bench_sweep.py --seed 2026`` (Sunnybrook SC-HF-I-07 slice 1 ED,
    31 -> 25 points, turned 21 degrees): the fourth contour path fits 1.4 % better in sigma^2 but
    with more elastic energy (0.0044 against 0.0040), 15 degrees short of the turn (precision
    0.19); the kept path is right (1.00).  Kept by sigma^2 alone it would lose the pair."""
    case = _drawn(16, 2026)
    m = mm.match(case.source, case.target)
    assert case.score(np.asarray(m.positions))["precision"] >= 0.95


@pytest.mark.parametrize("ratio, energy, dominates", [(0.99, 0.5, True), (0.99, 1.0, True),
                                                      (0.99, 1.01, False), (1.0, 0.5, False),
                                                      (1.01, 0.0, False)])
def test_the_whole_contour_path_is_kept_when_better_on_both_terms(ratio, energy, dominates):
    """_dominates: a strictly smaller sigma^2 and no more elastic energy w^T Lambda w (energy and
    sigma^2 relative to the other registration's)."""
    lam = np.array([1.0, 4.0])
    sim = Similarity(np.eye(2), 1.0, np.zeros(2))
    make = lambda e, s2: refine.Registration(np.zeros((3, 2)), sim,  # noqa: E731
                                             np.sqrt(np.array([e / 2, e / 8])), s2, 0.1, 1)
    held = make(0.002, 1e-3)
    whole = make(energy * 0.002, ratio * 1e-3)
    assert refine._dominates(whole, held, lam) is dominates


# ----------------------------------------------------------------------------- every vertex, invariances

def test_every_vertex_matched_and_confidence_threshold():
    pair = synthetic.contour_pair(seed=0)
    m = mm.match(pair.source, pair.target)
    assert np.all(m.target_index >= 0) and m.positions.shape == pair.source.points.shape
    assert np.all((m.confidence >= 0) & (m.confidence <= 1)) and np.all(np.isfinite(m.positions))
    cut = float(np.median(m.confidence))
    strict = mm.match(pair.source, pair.target, min_confidence=cut)
    np.testing.assert_array_equal(strict.target_index < 0, m.confidence < cut)
    np.testing.assert_allclose(strict.positions, m.positions)


@pytest.mark.parametrize("element", ["sclaroff", "axial"])
def test_reduced_path_matches_every_vertex(element):
    """Modes on sampled nodes (Sclaroff) or the sparse truss's lowest modes (bars): the
    correspondence still covers every vertex, not only the nodes."""
    pair = synthetic.surface_pair(700, 600, seed=2)
    m = mm.match(pair.source, pair.target, element=element, scale="reduced", nodes=120)
    assert np.all(m.target_index >= 0) and m.positions.shape == (700, 3)
    assert np.count_nonzero(np.isin(np.arange(700), m.info.get("source_nodes", []))) < 700
    ang = synthetic.correspondence_angles(pair, m.target_index)
    assert np.median(ang) < 0.3


def rotation2(deg):
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


@settings(max_examples=5, deadline=None)
@given(angle=st.floats(-180, 180), shift=st.tuples(st.floats(-500, 500), st.floats(-500, 500)),
       unit=st.sampled_from([1e-3, 1.0, 25.4]))
def test_refined_matching_invariant_to_moving_both_shapes_and_to_the_unit(contour_pair, angle, shift, unit):
    base = mm.match(contour_pair.source, contour_pair.target)

    def move(points):
        return points @ rotation2(angle).T * unit + np.array(shift) * unit

    again = mm.match(Shape(move(contour_pair.source.points), contour_pair.source.lines),
                     Shape(move(contour_pair.target.points), contour_pair.target.lines))
    assert np.mean(again.target_index == base.target_index) >= 0.98
    size = np.linalg.norm(np.ptp(contour_pair.target.points, axis=0)) * unit
    assert np.median(np.linalg.norm(again.positions - move(base.positions), axis=1)) < 1e-6 * size


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), spread=st.sampled_from([1.0, 30.0, 700.0, 3000.0, 1e5]))
def test_posterior_exp_is_numpys_exp_above_the_cutoff(seed, spread):
    """The E-step's exponential is np.exp, bit for bit, from EXP_CUTOFF up and 0 below it; a row
    holding its largest term (exp(0) = 1, as after the E-step's shift) sums to the same to
    rounding."""
    from modalmorph.correspond.refine import EXP_CUTOFF, _exp
    x = -np.random.default_rng(seed).exponential(spread, size=(40, 50))
    x[0, :3] = [EXP_CUTOFF, np.nextafter(EXP_CUTOFF, -np.inf), -745.1332]
    x[:, 3] = 0.0
    g, live = _exp(x), x >= EXP_CUTOFF
    assert np.array_equal(g[live], np.exp(x[live])) and np.all(g[~live] == 0.0)
    np.testing.assert_allclose(g.sum(axis=1), np.exp(x).sum(axis=1), rtol=1e-15, atol=0.0)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), weighted=st.booleans())
def test_kabsch_equals_scipy_align_vectors(seed, weighted):
    """geometry.rotation_of of the weighted cross-covariance (Kabsch) against
    Rotation.align_vectors on random weighted 3D point pairs."""
    from modalmorph.geometry import rotation_of
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(20, 3))
    b = a @ Rotation.random(random_state=seed).as_matrix().T + 0.1 * rng.normal(size=(20, 3))
    w = rng.uniform(0.1, 2.0, size=20) if weighted else None
    R = rotation_of((b if w is None else w[:, None] * b).T @ a)
    np.testing.assert_allclose(R, Rotation.align_vectors(b, a, weights=w)[0].as_matrix(), atol=1e-9)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) > 0


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), kind=st.sampled_from(["plain", "reflected", "singular"]))
def test_rotation_of_is_the_stacked_kabsch_of_proper_rotations(seed, kind):
    """geometry.rotation_of in 3D (LAPACK's gesdd called directly, the sign from det(U) det(V^T))
    is proper_rotations of the one-matrix stack, bit for bit: on cross-covariances of either
    handedness and on singular ones, whose best proper rotation needs the last axis turned."""
    from modalmorph.geometry import proper_rotations, rotation_of
    rng = np.random.default_rng(seed)
    B = rng.normal(size=(3, 3)) * 10.0 ** rng.uniform(-4, 4)
    if kind == "reflected":
        B[:, 0] = -B[:, 0] if np.linalg.det(B) > 0 else B[:, 0]
    elif kind == "singular":
        B[2] = B[0] - 2.0 * B[1]
    R = rotation_of(B)
    assert np.array_equal(R, proper_rotations(B[None])[0])
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) > 0
    if kind == "reflected":
        U, _, Vt = np.linalg.svd(B)
        assert not np.allclose(R, U @ Vt)          # the reflection U V^T is not what it returns
