"""Per-frame quality (modalmorph.dynamics.quality): paths, overshoot, folds, vertex-to-cell distances."""
import warnings

import numpy as np
from scipy.spatial.transform import Rotation
import pytest
from hypothesis import given, settings, strategies as st

import modalmorph as mm
from modalmorph.dynamics.quality import (cell_distances, flipped_triangles, frame_metrics,
                                         path_deviation, self_intersections, warn_folds)
from modalmorph.cells import CellLocator
from modalmorph.errors import ModalMorphWarning
from modalmorph.shape import Shape


def _ring(n, r=1.0, wobble=0.0, k=5):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    rad = r * (1 + wobble * np.cos(k * t))
    return np.column_stack([rad * np.cos(t), rad * np.sin(t)])


def _closed(n):
    return np.column_stack([np.arange(n), (np.arange(n) + 1) % n])


def test_straight_paths_have_no_excursion_and_no_overshoot():
    src, dst = np.random.default_rng(0).normal(size=(2, 30, 3))
    s = np.linspace(0, 1, 7)[:, None, None]
    ex, over = path_deviation(src + s * (dst - src), src, diagonal=2.0)
    assert np.all(ex < 1e-12) and np.all(over < 1e-12)


def test_excursion_and_overshoot_are_measured_along_the_path():
    src = np.zeros((2, 2))
    dst = np.array([[2.0, 0.0], [0.0, 1.0]])
    frames = np.stack([src, [[1.0, 0.5], [0.0, 0.5]], [[3.0, 0.0], [0.0, 1.25]], dst])
    ex, over = path_deviation(frames, src, diagonal=0.5)
    assert ex == pytest.approx([0, 1.0, 0, 0])                # 0.5 off the path, / 0.5
    assert over == pytest.approx([0, 0, 2.0, 0])              # 1 past the end of vertex 0, / 0.5
    # Going backwards from the start is excursion, not overshoot; a vertex at rest: its distance.
    ex, over = path_deviation(np.stack([src, [[-1.0, 0], [0.3, 0]], dst * [1, 0]]), src)
    assert ex == pytest.approx([0, 1.0, 0]) and over == pytest.approx([0, 0, 0])


def _brute_crossings(points, segments):
    from modalmorph.dynamics.quality import _segments_meet
    m = len(segments)
    i, j = np.triu_indices(m, 1)
    keep = ~np.any(segments[i][:, :, None] == segments[j][:, None, :], axis=(1, 2))
    i, j = i[keep], j[keep]
    a, b = points[segments[:, 0]], points[segments[:, 1]]
    return int(np.count_nonzero(_segments_meet(a[i], b[i], a[j], b[j])))


def test_self_intersections_of_known_contours():
    assert self_intersections(_ring(200, wobble=0.3), _closed(200)) == 0
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False) + 0.003     # no vertex on the crossing
    eight = np.column_stack([np.sin(t), np.sin(t) * np.cos(t)])   # a figure of eight: one crossing
    assert self_intersections(eight, _closed(400)) == 1
    # A regular star polygon {p/q} has p (q - 1) crossings; each side cut into 40 segments.
    for p, q in ((7, 2), (7, 3), (101, 2)):
        corners = _ring(p)[(np.arange(p) * q) % p]
        s = np.linspace(0, 1, 40, endpoint=False)[None, :, None]
        pts = (corners[:, None] + s * (np.roll(corners, -1, axis=0) - corners)[:, None]).reshape(-1, 2)
        assert self_intersections(pts, _closed(len(pts))) == p * (q - 1)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(3, 60))
def test_self_intersections_match_all_pairs(seed, n):
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(n, 2)) * np.exp(rng.normal(size=(n, 1)))
    segs = _closed(n)
    assert self_intersections(pts, segs) == _brute_crossings(pts, segs)


def test_self_intersections_scale():
    """20,000 segments of a wiggly contour with 2 crossings put in: counted exactly."""
    pts = _ring(20_000, wobble=0.2, k=40)
    pts[5000:5050] = pts[5000:5050][::-1] * 1.0                 # reversed run: its ends cross
    count = self_intersections(pts, _closed(20_000))
    assert count == _brute_crossings(pts[4990:5060], np.column_stack([np.arange(69), np.arange(1, 70)]))
    assert count > 0


def test_flipped_triangles(surface_pair):
    S = surface_pair.source
    tris, x = S.triangles(), S.points
    assert len(tris)
    assert flipped_triangles(x, x, tris) == 0
    turn = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    assert flipped_triangles(3 * x @ turn.T + 1, x, tris) == 0           # a similarity: none
    # A turn past 90 degrees is not a fold either (against unturned normals 166 of 236
    # triangles of the 120-node synthetic surface counted as flipped).
    far = Rotation.from_rotvec(np.deg2rad(150.0) * np.array([1.0, 2.0, 2.0]) / 3.0).as_matrix()
    assert flipped_triangles(x @ far.T, x, tris) == 0
    # Fold one triangle's third vertex across its first side, within its plane: exactly it
    # flips, turned or not.
    t = tris[0]
    side, rel = x[t[1]] - x[t[0]], x[t[2]] - x[t[0]]
    along = np.dot(rel, side) / np.dot(side, side) * side
    y = x.copy()
    y[t[2]] = x[t[0]] + along - (rel - along)
    assert flipped_triangles(y, x, tris[:1]) == 1
    folded = flipped_triangles(y @ far.T, x, tris)
    assert folded == flipped_triangles(y, x, tris) and 1 <= folded <= 7      # its neighbours may


def test_distances_are_vertex_to_cell():
    """A frame lying on the target's polyline, with 2 more points on every side, is at distance 0
    (the vertex-to-vertex distance is a third of the spacing)."""
    target = Shape(_ring(40), lines=(np.append(np.arange(40), 0),))
    t = np.linspace(0, 40, 120, endpoint=False)
    i = np.floor(t).astype(int)
    frame = (1 - (t - i))[:, None] * target.points[i % 40] + (t - i)[:, None] * target.points[(i + 1) % 40]
    frame_shape = Shape(frame, lines=(np.append(np.arange(120), 0),))
    mean, haus = cell_distances(frame, CellLocator(target), CellLocator(frame_shape), target.points)
    assert haus < 1e-12
    from modalmorph.geometry import symmetric_distances
    assert symmetric_distances(frame, target.points)[0] > 0.01


def test_frame_metrics_and_folds():
    source = Shape(_ring(60, wobble=0.2), lines=(np.append(np.arange(60), 0),))
    target = Shape(_ring(50, r=0.8), lines=(np.append(np.arange(50), 0),))
    final = _ring(60, r=0.8)
    s = np.linspace(0, 1, 5)[:, None, None]
    frames = source.points[None] + s * (final - source.points)[None]
    m = frame_metrics(frames, source, target, np.zeros(5))
    assert m["folds"] == 0 and not m["self_intersections"].any()
    assert m["excursion"].max() < 1e-12 and m["overshoot"].max() < 1e-12
    assert m["mean_distance"][-1] < 1e-3 and m["hausdorff"][0] > m["hausdorff"][-1]
    folded = frames.copy()
    folded[2, 10:20] = folded[2, 10:20][::-1]
    m = frame_metrics(folded, source, target, np.zeros(5))
    assert m["folds"] == 1 and m["self_intersections"][2] > 0 and m["excursion"][2] > 0.01
    with pytest.warns(ModalMorphWarning, match="1 frame folds"):
        warn_folds(m)


def test_morph_metrics_hold_every_measure(contour_pair, surface_pair):
    for pair in (contour_pair, surface_pair):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ModalMorphWarning)
            m = mm.morph(pair.source, pair.target)
        n = len(m.times)
        for key in ("mean_distance", "hausdorff", "excursion", "overshoot", "self_intersections",
                    "flipped_triangles", "strain_energy"):
            assert len(m.metrics[key]) == n and np.all(np.isfinite(m.metrics[key]))
        folding = (m.metrics["self_intersections"] > 0) | (m.metrics["flipped_triangles"] > 0)
        assert m.metrics["folds"] == np.count_nonzero(folding)
        assert len([w for w in caught if w.category is ModalMorphWarning]) == (m.metrics["folds"] > 0)
        assert m.metrics["excursion"][0] < 1e-12 and m.metrics["excursion"][-1] < 1e-12


def _brute_vertex_to_cell(query, points, cells, kind):
    """Distance of every query point to the nearest cell, all (query, cell) pairs evaluated."""
    from modalmorph.cells import closest_on_segments, closest_on_triangles
    q = query.T[:, :, None]                                       # (dim, p, 1)
    corner = [points[cells[:, k]].T[:, None, :] for k in range(cells.shape[1])]   # (dim, 1, c)
    on = closest_on_segments(q, *corner) if kind == "segments" else closest_on_triangles(q, *corner)
    return np.sqrt(np.sum((on - q) ** 2, axis=0)).min(axis=1)


def _reference_metrics(frames, source, target, sample):
    """frame_metrics' distances, crossings and flips by a straightforward loop over the frames."""
    from modalmorph.cells import cells_of
    cells, kind = cells_of(source)
    tcells, tkind = cells_of(target)
    out = {key: [] for key in ("mean_distance", "hausdorff", "self_intersections", "flipped_triangles")}
    diag = np.linalg.norm(target.points.max(axis=0) - target.points.min(axis=0))
    for f, x in enumerate(frames):
        last = f == len(frames) - 1
        own = np.arange(len(x)) if last or len(x) <= sample else \
            np.linspace(0, len(x) - 1, sample).round().astype(int)
        theirs = np.arange(target.n) if last or target.n <= sample else \
            np.linspace(0, target.n - 1, sample).round().astype(int)
        d1 = _brute_vertex_to_cell(x[own], target.points, tcells, tkind)
        d2 = _brute_vertex_to_cell(target.points[theirs], x, cells, kind)
        out["mean_distance"].append(0.5 * (d1.mean() + d2.mean()) / diag)
        out["hausdorff"].append(max(d1.max(), d2.max()) / diag)
        out["self_intersections"].append(_brute_crossings(x, cells) if kind == "segments" else 0)
        if kind == "triangles":
            def normals(y):
                return np.array([np.cross(y[b] - y[a], y[c] - y[a]) for a, b, c in cells])
            # The source's normals turned with the frame (scipy's fit of the rotation).
            turn = Rotation.align_vectors(x - x.mean(axis=0),
                                          source.points - source.points.mean(axis=0))[0].as_matrix()
            n0, n1 = normals(source.points), normals(x)
            out["flipped_triangles"].append(sum(1 for u, v in zip(n0, n1)
                                                if u @ u > 0 and (turn @ u) @ v <= 0))
        else:
            out["flipped_triangles"].append(0)
    return out


def _perturbed_frames(source, target, rng, count):
    """A straight morph source -> target's nearest points, with noise and a few vertices thrown
    across the shape (so that frames fold)."""
    from scipy.spatial import cKDTree
    final = target.points[cKDTree(target.points).query(source.points)[1]]
    s = np.linspace(0, 1, count)[:, None, None]
    frames = source.points[None] + s * (final - source.points)[None]
    frames = frames + rng.normal(scale=0.02, size=frames.shape) * np.ptp(source.points)
    throw = rng.random(frames.shape[:2]) < 0.03
    frames[throw] = -frames[throw]
    return frames


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 10_000), dim=st.sampled_from([2, 3]), limit=st.sampled_from([50, 700, 60_000]),
       sample=st.sampled_from([7, 20_000]))
def test_frame_metrics_equal_a_per_frame_reference(seed, dim, limit, sample):
    """The vectorised metrics (every frame at once, or in groups of frames; sampled distances) are
    those of a loop over the frames with every (vertex, cell) pair and segment pair evaluated."""
    from modalmorph import synthetic
    from modalmorph.dynamics import quality
    rng = np.random.default_rng(seed)
    pair = (synthetic.contour_pair(int(rng.integers(20, 70)), int(rng.integers(20, 70)), seed=seed)
            if dim == 2 else synthetic.surface_pair(int(rng.integers(30, 90)), int(rng.integers(30, 90)), seed=seed))
    frames = _perturbed_frames(pair.source, pair.target, rng, int(rng.integers(2, 9)))
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(quality, "STACK_LIMIT", limit)
        patch.setattr(quality, "DISTANCE_SAMPLE", sample)
        got = frame_metrics(frames, pair.source, pair.target, np.zeros(len(frames)))
    want = _reference_metrics(frames, pair.source, pair.target, sample)
    for key in ("self_intersections", "flipped_triangles"):
        assert got[key].tolist() == want[key], key
    for key in ("mean_distance", "hausdorff"):
        assert np.allclose(got[key], want[key], rtol=1e-12, atol=1e-14), key


def test_frame_metrics_of_real_morphs_equal_the_reference(contour_pair, surface_pair):
    """On morphs of the synthetic pairs (every frame of the default 30), as above."""
    for pair in (contour_pair, surface_pair):
        m = mm.morph(pair.source, pair.target)
        want = _reference_metrics(m.frames, pair.source, pair.target, 20_000)
        for key in ("self_intersections", "flipped_triangles"):
            assert m.metrics[key].tolist() == want[key], key
        for key in ("mean_distance", "hausdorff"):
            assert np.allclose(m.metrics[key], want[key], rtol=1e-12, atol=1e-14), key


def test_frame_counts_equal_one_frame_at_a_time():
    """frame_self_intersections / frame_flipped_triangles of stacked frames are the single-frame
    counts of each (the lift keeps frames apart even when they overlap in space)."""
    from modalmorph.dynamics.quality import frame_flipped_triangles, frame_self_intersections
    rng = np.random.default_rng(3)
    base = _ring(80, wobble=0.3)
    frames = base[None] + rng.normal(scale=0.05, size=(12, 80, 2))
    frames[5] = frames[5][::-1] * [1, -1]
    counts = frame_self_intersections(frames, _closed(80))
    assert counts.tolist() == [self_intersections(x, _closed(80)) for x in frames]
    assert counts.sum() > 0
    pts3 = rng.normal(size=(40, 3))
    tris = rng.integers(0, 40, size=(60, 3))
    frames3 = pts3[None] + rng.normal(scale=0.3, size=(7, 40, 3))
    flips = frame_flipped_triangles(frames3, pts3, tris)
    assert flips.tolist() == [flipped_triangles(x, pts3, tris) for x in frames3]
    assert flips.sum() > 0
