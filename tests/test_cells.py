"""Closest points on cells (modalmorph.cells) against brute force, on the surface, under motion."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from modalmorph.cells import CellLocator, cells_of, closest_points
from modalmorph.shape import Shape


def _segment_reference(q, a, b):
    """Closest points of q (p, dim) on every segment (c): (p, c, dim), by the projection formula."""
    ab = b - a
    t = np.einsum("pcd,cd->pc", q[:, None] - a[None], ab) / np.maximum(np.sum(ab * ab, axis=1), 1e-300)
    return a[None] + np.clip(t, 0, 1)[..., None] * ab[None]


def _triangle_reference(q, a, b, c):
    """Closest points (p, c, 3): the plane projection when inside (solved by lstsq), else the
    best of the three sides.  Independent of the locator's region tests."""
    out = np.empty((len(q), len(a), 3))
    sides = np.stack([_segment_reference(q, a, b), _segment_reference(q, b, c), _segment_reference(q, c, a)])
    gaps = np.sum((sides - q[None, :, None]) ** 2, axis=-1)
    edge = np.take_along_axis(sides, np.argmin(gaps, axis=0)[None, ..., None], axis=0)[0]
    for j in range(len(a)):
        basis = np.column_stack([b[j] - a[j], c[j] - a[j]])
        vw = np.linalg.lstsq(basis, (q - a[j]).T, rcond=None)[0]
        inside = (vw[0] >= 0) & (vw[1] >= 0) & (vw.sum(axis=0) <= 1)
        if np.linalg.matrix_rank(basis, tol=1e-9 * np.abs(basis).max()) < 2:
            inside[:] = False
        out[:, j] = np.where(inside[:, None], (a[j][:, None] + basis @ vw).T, edge[:, j])
    return out


def _brute(shape, q):
    cells, kind = cells_of(shape)
    corners = shape.points[cells]
    if kind == "segments":
        pts = _segment_reference(q, corners[:, 0], corners[:, 1])
    elif kind == "triangles":
        pts = _triangle_reference(q, corners[:, 0], corners[:, 1], corners[:, 2])
    else:
        pts = np.broadcast_to(shape.points[None], (len(q),) + shape.points.shape)
    return np.sqrt(np.sum((pts - q[:, None]) ** 2, axis=-1)).min(axis=1)


def _soup(rng, n_tri, spread):
    """Random triangles of random size (some long and thin), sharing some vertices."""
    pts = rng.normal(size=(n_tri + 2, 3))
    tris = np.column_stack([np.arange(n_tri), np.arange(n_tri) + 1, np.arange(n_tri) + 2])
    pts *= np.exp(spread * rng.normal(size=(len(pts), 1)))
    return Shape(pts, polys=tuple(tris))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n_tri=st.integers(1, 60), spread=st.floats(0.0, 1.5))
def test_triangles_match_brute_force(seed, n_tri, spread):
    rng = np.random.default_rng(seed)
    shape = _soup(rng, n_tri, spread)
    q = 2.0 * rng.normal(size=(50, 3))
    got = closest_points(shape, q)
    assert np.allclose(got.distance, _brute(shape, q), rtol=1e-10, atol=1e-12)
    # The returned point lies on the returned cell, at the returned distance.
    assert np.allclose(np.linalg.norm(got.points - q, axis=1), got.distance, atol=1e-12)
    loc = CellLocator(shape)
    w = loc.weights(got.points, got.cell)
    assert np.all(w >= -1e-9) and np.allclose(w.sum(axis=1), 1.0)
    assert np.allclose(np.einsum("pk,pkd->pd", w, shape.points[loc.cells[got.cell]]), got.points, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(2, 80), closed=st.booleans())
def test_polylines_match_brute_force(seed, n, closed):
    rng = np.random.default_rng(seed)
    pts = np.cumsum(rng.normal(size=(n, 2)) * np.exp(rng.normal(size=(n, 1))), axis=0)
    line = np.append(np.arange(n), 0) if closed and n > 2 else np.arange(n)
    shape = Shape(pts, lines=(line,))
    q = pts.mean(axis=0) + 3.0 * rng.normal(size=(60, 2)) * pts.std(axis=0)
    got = closest_points(shape, q)
    assert np.allclose(got.distance, _brute(shape, q), rtol=1e-10, atol=1e-12)
    assert np.allclose(np.linalg.norm(got.points - q, axis=1), got.distance, atol=1e-12)


def test_degenerate_triangles_match_brute_force():
    rng = np.random.default_rng(3)
    a, d = rng.normal(size=(20, 3)), rng.normal(size=(20, 3))
    lam = rng.uniform(-1.0, 2.0, size=(20, 2))
    pts = np.concatenate([a, a + lam[:, :1] * d, a + lam[:, 1:] * d, a[:5]])   # collinear triples
    tris = [np.array([i, 20 + i, 40 + i]) for i in range(20)]
    tris += [np.array([i, 60 + i, 20 + i]) for i in range(5)]                  # two equal corners
    shape = Shape(pts, polys=tuple(tris))
    q = rng.normal(size=(100, 3))
    assert np.allclose(closest_points(shape, q).distance, _brute(shape, q), rtol=1e-9, atol=1e-12)


def test_points_on_the_surface_are_at_distance_zero():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(400, 3))
    x /= np.linalg.norm(x, axis=1)[:, None]
    shape = Shape(x * [30.0, 20.0, 10.0], polys=tuple(ConvexHull(x).simplices))
    loc = CellLocator(shape)
    t = rng.integers(0, len(loc.cells), 2000)
    w = rng.dirichlet([1.0, 1.0, 1.0], size=2000)
    on = np.einsum("pk,pkd->pd", w, shape.points[loc.cells[t]])
    got = loc.query(on)
    assert got.distance.max() <= 1e-12 * 30.0
    assert np.allclose(got.points, on, atol=1e-12 * 30.0)
    # Vertices and edge midpoints too (the region boundaries of the triangle test).
    mids = 0.5 * (shape.points[loc.cells[:, 0]] + shape.points[loc.cells[:, 1]])
    assert loc.query(np.vstack([shape.points, mids])).distance.max() <= 1e-12 * 30.0


def test_contour_points_are_on_their_polyline():
    rng = np.random.default_rng(1)
    th = np.sort(rng.uniform(0, 2 * np.pi, 300))
    pts = np.column_stack([np.cos(th) * (1 + 0.3 * np.cos(5 * th)), np.sin(th)]) * 50.0
    shape = Shape(pts, lines=(np.append(np.arange(300), 0),))
    s = rng.uniform(size=1000)
    i = rng.integers(0, 300, 1000)
    on = (1 - s)[:, None] * pts[i] + s[:, None] * pts[(i + 1) % 300]
    assert closest_points(shape, on).distance.max() <= 1e-12 * 50.0


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), dim=st.sampled_from([2, 3]))
def test_invariant_under_rotation_and_translation(seed, dim):
    rng = np.random.default_rng(seed)
    if dim == 3:
        shape = _soup(rng, 40, 0.5)
        R = Rotation.random(random_state=seed).as_matrix()
    else:
        pts = np.cumsum(rng.normal(size=(40, 2)), axis=0)
        shape = Shape(pts, lines=(np.arange(40),))
        a = rng.uniform(0, 2 * np.pi)
        R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    shift = 100.0 * rng.normal(size=dim)
    q = shape.points.mean(axis=0) + 2.0 * rng.normal(size=(80, dim))
    moved = Shape(shape.points @ R.T + shift, lines=shape.lines, polys=shape.polys)
    a, b = closest_points(shape, q), closest_points(moved, q @ R.T + shift)
    assert np.allclose(a.distance, b.distance, rtol=1e-9, atol=1e-9)
    assert np.allclose(a.points @ R.T + shift, b.points, atol=1e-8)


def test_which_cells():
    sq = np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]])
    assert cells_of(Shape(sq))[1] == "vertices"                      # no closing in point order
    assert cells_of(Shape(sq, lines=(np.array([0, 1, 2, 3, 0]),)))[1] == "segments"
    assert len(cells_of(Shape(sq, polys=(np.array([0, 1, 2, 3]),)))[0]) == 4   # 2D polygon: sides
    cube = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1]])
    tris, kind = cells_of(Shape(cube, polys=(np.array([0, 1, 2, 3]), np.array([0, 1, 4]))))
    assert kind == "triangles" and len(tris) == 3                     # the quad fanned in two
    assert cells_of(Shape(cube, lines=(np.arange(5),)))[1] == "segments"
    # The quad's centre is on the surface; without cells the nearest vertex is 0.5 * sqrt(2) away.
    assert closest_points(Shape(cube, polys=(np.array([0, 1, 2, 3]),)), [[0.5, 0.5, 0]]).distance[0] < 1e-15
    assert np.isclose(closest_points(cube, [[0.5, 0.5, 0]]).distance[0], np.sqrt(0.5))


def test_large_queries_match_a_sample_of_brute_force():
    """Many queries on a mesh of mixed cell sizes, far and near: exact against brute force on a
    sample (covers the candidate growth and the radius groups)."""
    rng = np.random.default_rng(5)
    x = rng.normal(size=(3000, 3))
    x /= np.linalg.norm(x, axis=1)[:, None]
    shape = Shape(x * [3.0, 2.0, 1.0], polys=tuple(ConvexHull(x).simplices))
    q = np.vstack([shape.points * rng.uniform(0.5, 1.5, size=(3000, 1)), 3 * rng.normal(size=(500, 3))])
    got = closest_points(shape, q)
    pick = rng.choice(len(q), 300, replace=False)
    assert np.allclose(got.distance[pick], _brute(shape, q[pick]), rtol=1e-10, atol=1e-12)


def test_bad_query_shape():
    with pytest.raises(ValueError, match=r"\(p, 3\)"):
        closest_points(np.eye(3) + 1, np.zeros((4, 2)))


@pytest.mark.parametrize("offset", [0.0, 1e4])
def test_small_cell_distances_on_flat_and_sliver_cells_far_from_the_origin(offset):
    """Queries on and beside a folded strip of slivers and zero-area triangles, and a planar
    sheet, far from the origin: the plane bound (its slab allows for a normal that rounding
    tilts) and the product's rounding allowance leave the locator's distances exact."""
    from modalmorph.cells import small_cell_distances
    rng = np.random.default_rng(7)
    x = np.linspace(0.0, 1.0, 12)
    strip = np.column_stack([np.repeat(x, 2), np.tile([0.0, 1e-9], 12), np.zeros(24)])
    strip[::4, 2] = 1e-12                                      # a few slivers, the rest flat
    sheet = np.column_stack([rng.uniform(0, 1, (30, 2)), np.zeros(30)])
    for pts, tris in ((strip, np.array([[i, i + 1, i + 2] for i in range(22)])),
                      (sheet, np.array([[i, i + 1, i + 2] for i in range(28)]))):
        pts = pts + offset
        frames = pts[None] + np.array([0.0, 1e-3])[:, None, None]
        query = pts[rng.integers(0, len(pts), 40)] + rng.normal(scale=[1e-3, 1e-3, 1e-10], size=(40, 3))
        query = np.vstack([query, pts + np.array([0.0, 0.0, 0.2])])
        got = small_cell_distances(frames, tris, "triangles", query)
        for f in range(2):
            want = CellLocator.on_cells(frames[f], tris, "triangles").query(query).distance
            assert np.array_equal(got[f], want)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), dim=st.sampled_from([2, 3]), shapes=st.integers(1, 5),
       spread=st.floats(0.0, 1.5), block=st.sampled_from([7, 1_000_000]))
def test_small_cell_distances_equal_the_locator_and_brute_force(seed, dim, shapes, spread, block):
    """Bounded all-pairs distances to several shapes of one topology (random soups and polygons,
    blocks of any size) are the locator's exactly, and brute force's."""
    from modalmorph import cells as C
    rng = np.random.default_rng(seed)
    base = _soup(rng, int(rng.integers(1, 40)), spread)
    if dim == 2:
        n = int(rng.integers(3, 40))
        base = Shape(rng.normal(size=(n, 2)), lines=(np.append(np.arange(n), 0),))
    cells, kind = cells_of(base)
    frames = base.points[None] + rng.normal(scale=0.3, size=(shapes,) + base.points.shape)
    query = rng.normal(scale=2.0, size=(int(rng.integers(1, 80)), dim))
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(C, "PAIR_BLOCK", block)
        patch.setattr(C, "EVAL_BLOCK", min(block, C.EVAL_BLOCK))
        got = C.small_cell_distances(frames, cells, kind, query)
    for f in range(shapes):
        assert np.array_equal(got[f], CellLocator.on_cells(frames[f], cells, kind).query(query).distance)
        shape = Shape(frames[f], base.lines, base.polys)
        assert np.allclose(got[f], _brute(shape, query), rtol=1e-9, atol=1e-12)
