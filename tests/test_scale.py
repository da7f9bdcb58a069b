"""The scalable paths: reduced Sclaroff model with interpolated vertices, candidate matching,
the dense-size guard and the auto choice."""
import numpy as np
import pytest

import modalmorph as mm
from modalmorph import scale
from modalmorph.correspond.candidates import candidate_match
from modalmorph.geometry import frame_of
from modalmorph.correspond.matching import modal_match
from modalmorph.materials import material_from
from modalmorph.fem.modes import gaussian_modes
from modalmorph.fem.reduced import farthest_point_sample, interpolate
from modalmorph.shape import Shape
from modalmorph.synthetic import correspondence_angles, surface_pair
from modalmorph.correspond.unmatched import node_targets

MAT = material_from("polyethylene", None, None, None)

@pytest.fixture(scope="module")
def pair():
    return surface_pair(1200, 1000)


@pytest.fixture(scope="module")
def reduced_morph(pair):
    return mm.morph(pair.source, pair.target, scale="reduced", nodes=150)


def test_farthest_point_sample_is_spread_and_unique():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(2000, 3))
    idx = farthest_point_sample(pts, 100)
    assert len(np.unique(idx)) == 100
    d = np.linalg.norm(pts[idx][:, None] - pts[idx][None], axis=2) + np.eye(100) * 1e9
    rand = rng.choice(2000, 100, replace=False)
    dr = np.linalg.norm(pts[rand][:, None] - pts[rand][None], axis=2) + np.eye(100) * 1e9
    assert d.min() > 2 * dr.min()


def _farthest_point_sample_full(pts, m):
    """Reference: every point's distance to the sample updated at every pick, O(n m); a tie
    (within 1e-9 of the largest) goes to the lowest index."""
    def farthest(d2):
        return int(np.flatnonzero(d2 >= (1.0 - 1e-9) * d2.max())[0])
    picked = [farthest(np.sum((pts - pts.mean(axis=0)) ** 2, axis=1))]
    d2 = np.sum((pts - pts[picked[0]]) ** 2, axis=1)
    for _ in range(1, m):
        picked.append(farthest(d2))
        np.minimum(d2, np.sum((pts - pts[picked[-1]]) ** 2, axis=1), out=d2)
    return np.array(picked)


def test_farthest_point_sample_of_grid_points_does_not_depend_on_their_pose():
    """Points on a pixel grid tie exactly; turned, shifted or scaled, the ties are broken by the
    rounding unless they are taken as ties (without: the first or the fifth pick already differs)."""
    grid = np.column_stack(np.unravel_index(np.arange(900), (30, 30))).astype(np.float64)
    a = np.radians(40.0)
    turn = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    base = farthest_point_sample(grid, 200)
    for moved in (grid @ turn.T + [3.7, -1.2], 1e-3 * grid, grid @ turn.T * 250.0):
        assert np.array_equal(farthest_point_sample(moved, 200), base)


@pytest.mark.parametrize("cloud, m", [("normal-3d", 300), ("uniform-2d", 500), ("grid-2d", 400),
                                      ("surface", 200), ("tiny", 7)])
def test_farthest_point_sample_equals_the_full_update(cloud, m):
    rng = np.random.default_rng(4)
    pts = {"normal-3d": lambda: rng.normal(size=(5000, 3)),
           "uniform-2d": lambda: rng.random((4000, 2)),
           "grid-2d": lambda: np.column_stack(np.unravel_index(np.arange(2500), (50, 50))) * 0.1,
           "surface": lambda: surface_pair(3000, 100, seed=2).source.points,
           "tiny": lambda: rng.random((7, 3))}[cloud]()
    assert np.array_equal(farthest_point_sample(pts, m), _farthest_point_sample_full(pts, m))


def test_interpolation_reproduces_the_modes_at_the_nodes(pair):
    X = frame_of(pair.source.points).apply(pair.source.points)[farthest_point_sample(pair.source.points, 80)]
    sigma = 3.0 * 0.2
    modes = gaussian_modes(X, sigma, MAT)
    U = interpolate(X, X, sigma, modes.coefficients[:, :10], modes.rigid_coefficients[:, :10])
    np.testing.assert_allclose(U, modes.vectors[:, :, :10], atol=1e-8 * np.abs(modes.vectors).max())
    # Off the nodes the rigid modes stay rigid: every point moves with the rigid field of the nodes.
    Y = X[:20] * 1.3 + 0.1
    for j in np.flatnonzero(modes.rigid):
        V = interpolate(Y, X, sigma, modes.coefficients[:, j], modes.rigid_coefficients[:, j])
        shift = V - V.mean(axis=0)
        W = np.linalg.lstsq(Y - Y.mean(axis=0), shift, rcond=None)[0]   # an infinitesimal rotation
        np.testing.assert_allclose(shift, (Y - Y.mean(axis=0)) @ W, atol=1e-12 * np.abs(V).max())
        np.testing.assert_allclose(W + W.T, 0.0, atol=1e-10 * np.abs(W).max() + 1e-14)


def test_reduced_morph_keeps_every_vertex_and_agrees_at_the_nodes(pair, reduced_morph):
    r = reduced_morph
    assert r.frames.shape[1:] == pair.source.points.shape
    assert r.targets.shape == pair.source.points.shape
    np.testing.assert_allclose(r.frames[0], pair.source.points, atol=1e-9)
    assert r.params["scale_used"] == "reduced" and r.params["nodes_used"] == 150
    # Every vertex, model node or not, carries its share of the residual vector, so the last
    # frame is near the target everywhere.
    assert r.metrics["mean_distance"][-1] < 0.02
    assert r.metrics["mean_distance"][-1] < 0.3 * r.metrics["mean_distance"][0]


def test_reduced_source_model_holds_the_lowest_modes_and_the_dynamics_every_mode(pair, reduced_morph):
    """On the reduced path the matching and the refinement read the source's lowest modes (the
    rigid ones, then max(match modes, deformation modes)), computed alone; the dynamics read every
    mode (those of the full solve, bit for bit), computed when they first run."""
    from modalmorph import pipeline
    from modalmorph.correspond.refine import DEFORMATION_MODES
    from modalmorph.options import make_options
    for match_modes in (None, 40):
        opts = make_options(scale="reduced", nodes=150, match_modes=match_modes)
        models = pipeline._build(pair.source, pair.target, opts, None, {})
        assert models.modes1.count == 6 + max(match_modes or 24, DEFORMATION_MODES)
        full = gaussian_modes(models.X1, models.sigma, MAT)
        assert "dynamics_modes" not in vars(models)                # not computed by the build
        for name in ("values", "vectors", "coefficients", "rigid_coefficients"):
            assert np.array_equal(getattr(models.dynamics_modes, name), getattr(full, name)), name
        low = models.modes1
        np.testing.assert_allclose(low.values, full.values[:low.count], rtol=1e-9,
                                   atol=1e-12 * full.values.max())
    assert reduced_morph.params["model_modes"] == full.count
    match = mm.match(pair.source, pair.target, scale="reduced", nodes=150)
    assert match.info["source_modes"]["count"] == 6 + DEFORMATION_MODES
    np.testing.assert_array_equal(match.positions, reduced_morph.match.positions)


def test_reduced_match_indices_refer_to_original_vertices(pair):
    """The paper's rule on the reduced path matches only sampled nodes, to sampled nodes."""
    m = mm.match(pair.source, pair.target, scale="reduced", nodes=150, refine="none")
    nodes = np.asarray(m.info["source_nodes"])
    assert m.target_index.shape == (pair.source.n,)
    assert set(np.flatnonzero(m.target_index >= 0)) <= set(nodes.tolist())
    assert np.all(np.isin(m.target_index[m.target_index >= 0], m.info["target_nodes"]))
    ang = correspondence_angles(pair, m.target_index)
    assert np.nanmedian(ang) < 0.35
    assert np.all(np.isfinite(m.affinity)) and m.affinity.shape == (pair.source.n,)


def test_reduced_refined_match_covers_every_vertex(pair, reduced_morph):
    """Refined (the default) on the reduced path: every vertex of the source matched (not only the
    150 sampled nodes), to any target vertex, more precisely than the paper's rule on the nodes."""
    m = reduced_morph.match
    assert np.all(m.target_index >= 0) and m.target_index.shape == (pair.source.n,)
    assert len(np.unique(m.target_index)) > 0.6 * pair.target.n
    assert m.positions.shape == pair.source.points.shape and np.all(np.isfinite(m.positions))
    ang = correspondence_angles(pair, m.target_index)
    paper = mm.match(pair.source, pair.target, scale="reduced", nodes=150, refine="none")
    assert np.median(ang) < np.nanmedian(correspondence_angles(pair, paper.target_index))


def test_auto_picks_dense_for_small_and_reduced_for_large():
    assert scale.plan(300, 300, 3, "sclaroff", "auto", None).path == "dense"
    assert scale.plan(20000, 20000, 3, "sclaroff", "auto", None).path == "reduced"
    assert scale.plan(20000, 20000, 3, "axial", "auto", None).modes == scale.AXIAL_MODES
    assert scale.plan(300, 300, 3, "axial", "auto", None).modes is None


def test_auto_reports_the_path_used():
    p = surface_pair(120, 100)
    r = mm.match(p.source, p.target)
    assert r.info["scale"]["path"] == "dense" and r.info["scale"]["requested"] == "auto"


def test_guard_names_size_estimate_and_the_option_that_fits():
    with pytest.raises(mm.ModalMorphError, match=r"50000 nodes.*150000 degrees of freedom.*estimated.*"
                                                r"h.*GB.*scale='reduced'"):
        scale.check_dense((50000,), 3, "sclaroff")


def test_dense_request_beyond_the_guard_is_refused():
    with pytest.raises(mm.ModalMorphError, match="scale='reduced'"):
        mm.match(np.random.default_rng(0).normal(size=(4000, 3)),
                 np.random.default_rng(1).normal(size=(4000, 3)), scale="dense")


@pytest.mark.parametrize("bad", [("scale", "huge"), ("nodes", 3), ("nodes", 2.5)])
def test_bad_scale_options(bad):
    with pytest.raises(mm.ModalMorphError, match=bad[0]):
        mm.Options(**{bad[0]: bad[1]})


@pytest.mark.parametrize("rule", ["mutual", "global"])
def test_candidate_matching_equals_dense_matching_on_a_small_problem(rule):
    p = surface_pair(150, 150, seed=3)
    X1 = frame_of(p.source.points).apply(p.source.points)
    X2 = frame_of(p.target.points).apply(p.target.points)
    m1, m2 = gaussian_modes(X1, 0.5, MAT), gaussian_modes(X2, 0.5, MAT)
    dense = modal_match(X1, X2, m1, m2, 24, rule)
    cand = candidate_match(X1, X2, m1, m2, 24, rule, k=150)
    np.testing.assert_array_equal(cand.target_index, dense.target_index)


def test_node_targets_vectorised_matches_the_loop():
    rng = np.random.default_rng(2)
    X1, X2 = rng.normal(size=(300, 3)), rng.normal(size=(280, 3))
    ti = np.where(rng.uniform(size=300) < 0.5, rng.integers(0, 280, 300), -1)
    targets, sim = node_targets(X1, X2, ti, 0.4)
    for i in np.flatnonzero(ti < 0)[:40]:
        p = sim.apply(X1[i:i + 1])[0]
        d = np.linalg.norm(X2 - p, axis=1)
        hood = d <= 0.4
        if hood.any():
            w = 1.0 / (d[hood] + 1e-9 * 0.4)
            expect = w @ X2[hood] / w.sum()
        else:
            expect = X2[np.argmin(d)]
        np.testing.assert_allclose(targets[i], expect, atol=1e-12)


def test_ritz_bar_modes_bound_the_exact_modes_from_above():
    """The Rayleigh-Ritz bar modes on the partition-of-unity basis: rigid modes exact (affine
    fields are in the span), elastic eigenvalues upper bounds within 10 % of shift-invert's,
    M-orthonormal, every vertex a node."""
    from modalmorph.fem.axial import bar_edges, bar_matrices
    from modalmorph.fem.modes import _shift_invert, pu_basis
    p = surface_pair(1500, 1000, seed=1)
    X = frame_of(p.source.points).apply(p.source.points)
    edges = bar_edges(Shape(X, p.source.lines, p.source.polys))
    K, M = bar_matrices(X, edges, MAT)
    exact, _ = _shift_invert(K, M, 30)
    P = pu_basis(X, nodes=150)
    Kr, Mr = P.T @ K @ P, P.T @ M @ P
    ritz, Y = _shift_invert((Kr + Kr.T) / 2, (Mr + Mr.T) / 2, 30)
    ratio = np.sort(ritz)[6:] / np.sort(exact)[6:]
    assert np.all(ratio >= 1 - 1e-8) and np.all(ratio < 1.10)
    assert np.all(np.abs(np.sort(ritz)[:6]) < 1e-8 * np.sort(ritz)[6])
    V = P @ Y
    np.testing.assert_allclose(V.T @ (M @ V), np.eye(30), atol=1e-8)


def test_seeded_candidate_matching_finds_the_correspondences(monkeypatch):
    """Beyond SEED_NODES the starts run on seeds and the full sets are refined on proposals:
    the result must stay close to the dense matcher's precision."""
    from modalmorph.correspond import candidates
    monkeypatch.setattr(candidates, "SEED_NODES", 300)
    p = surface_pair(900, 800, seed=3)
    X1 = frame_of(p.source.points).apply(p.source.points)
    X2 = frame_of(p.target.points).apply(p.target.points)
    m1 = gaussian_modes(X1, 0.25, MAT)
    m2 = gaussian_modes(X2, 0.25, MAT)
    dense = modal_match(X1, X2, m1, m2, 24, "global")
    seeded = candidate_match(X1, X2, m1, m2, 24, "global")
    assert seeded.info["seed_nodes"] == 300
    e_dense = np.nanmedian(correspondence_angles(p, dense.target_index))
    e_seed = np.nanmedian(correspondence_angles(p, seeded.target_index))
    assert np.count_nonzero(seeded.target_index >= 0) > 0.5 * p.target.n
    assert e_seed < 1.5 * e_dense + 0.02


def test_greedy_global_assignment_is_one_to_one_and_cheapest_first():
    from modalmorph.correspond.candidates import sparse_assign
    rows = np.array([0, 0, 1, 1, 2])
    cols = np.array([0, 1, 0, 1, 1])
    z = np.array([0.1, 0.2, 0.05, 0.9, 0.3])
    r, c, rule = sparse_assign(3, 2, rows, cols, z, None, None, "global")
    assert rule.startswith("global")
    np.testing.assert_array_equal(r, [0, 1])
    np.testing.assert_array_equal(c, [1, 0])


@pytest.mark.parametrize("make", ["surface", "contour"])
def test_reduced_bar_morph_reaches_the_target(make):
    """80 low truss modes cannot represent a change of size (a stiff membrane field): without
    the residual vector the morph ended further from the target than it started (3D: 0.073 of
    the diagonal from 0.062).  With it, the last frame is close to the target."""
    from modalmorph.synthetic import contour_pair
    p = surface_pair(600, 540, seed=0) if make == "surface" else contour_pair(600, 540, seed=0)
    # The paper's goals are target vertices, so the vertex-to-vertex distance falls to ~0.
    r = mm.morph(p.source, p.target, element="axial", scale="reduced", refine="none")
    assert r.params["scale_used"] == "reduced" and r.params["residual_share"] > 0.05
    dist = r.metrics["mean_distance"]
    assert dist[-1] < 0.1 * dist[0] and dist[-1] < 0.005
    assert np.all(np.isfinite(r.frames))
    # Refined goals lie on the target's cells, between its vertices: the morph must reach them.
    r = mm.morph(p.source, p.target, element="axial", scale="reduced")
    diag = np.linalg.norm(np.ptp(p.target.points, axis=0))
    assert np.median(np.linalg.norm(r.frames[-1] - r.targets, axis=1)) < 1e-3 * diag
    assert np.all(np.isfinite(r.frames))


@pytest.mark.parametrize("dim", [2, 3])
def test_blockwise_projection_equals_the_full_triple_product(dim):
    """project(W, A) = P^T A P with P = W kron I (pu_basis), for a truss's K and M and for a
    symmetric matrix whose diagonal component blocks differ."""
    import scipy.sparse as sp
    from modalmorph.fem.modes import project, pu_basis, pu_weights
    rng = np.random.default_rng(dim)
    X = rng.normal(size=(400, dim))
    W, P = pu_weights(X, nodes=30), pu_basis(X, nodes=30)
    A = sp.random(400 * dim, 400 * dim, density=0.02, random_state=dim)
    A = (A + A.T + sp.diags(rng.uniform(1, 2, 400 * dim))).tocsr()
    same = sp.kron(sp.random(400, 400, density=0.02, random_state=1) + sp.eye(400), sp.eye(dim))
    for matrix in (A, (same + same.T).tocsr()):
        ref = (P.T @ matrix @ P).toarray()
        np.testing.assert_allclose(project(W, matrix, dim).toarray(), (ref + ref.T) / 2,
                                   atol=1e-12 * np.abs(ref).max())


def test_sparse_bar_modes_are_deterministic_run_to_run():
    """Shift-invert Lanczos from a fixed start vector: the same input gives bit-identical modes
    twice in one process (ARPACK's default start is random)."""
    from modalmorph.fem.axial import bar_edges, bar_matrices
    from modalmorph.fem.modes import truss_modes
    p = surface_pair(1100, 1000, seed=4)
    X = frame_of(p.source.points).apply(p.source.points)
    K, M = bar_matrices(X, bar_edges(Shape(X, p.source.lines, p.source.polys)), MAT)
    first, second = truss_modes(X, K, M, count=40), truss_modes(X, K, M, count=40)
    assert first.info["solver"].startswith("sparse shift-invert")
    np.testing.assert_array_equal(first.values, second.values)
    np.testing.assert_array_equal(first.vectors, second.vectors)
