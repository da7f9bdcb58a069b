"""Per-frame quality (modalmorph.dynamics.quality): paths, overshoot, folds, vertex-to-cell distances."""
import warnings

import numpy as np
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
    # Mirrored in z, a normal n becomes (-nx, -ny, nz): those closer to horizontal flip.
    n = np.cross(x[tris[:, 1]] - x[tris[:, 0]], x[tris[:, 2]] - x[tris[:, 0]])
    horizontal = int(np.count_nonzero(n[:, 0] ** 2 + n[:, 1] ** 2 > n[:, 2] ** 2))
    assert 0 < horizontal < len(tris)
    assert flipped_triangles(x * [1, 1, -1], x, tris) == horizontal
    turn = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    assert flipped_triangles(3 * x @ turn.T + 1, x, tris) == 0           # a similarity: none
    # Fold one triangle's third vertex across its first side, within its plane.
    t = tris[0]
    side, rel = x[t[1]] - x[t[0]], x[t[2]] - x[t[0]]
    along = np.dot(rel, side) / np.dot(side, side) * side
    y = x.copy()
    y[t[2]] = x[t[0]] + along - (rel - along)
    assert flipped_triangles(y, x, tris[:1]) == 1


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
