"""Fold-free goals (modalmorph.correspond.foldfree): contour order in 2D, triangle orientation in
3D, and morphs whose frames do not fold (issue 10).  Quality measures: tests/transition_quality.py."""
from importlib import resources

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.spatial import ConvexHull

import modalmorph as mm
from modalmorph.cells import CellLocator, closest_points
from modalmorph.correspond.foldfree import (fold_free_goals, isotonic, ordered_on_contour,
                                            unfolded_on_surface)
from modalmorph.dynamics.quality import flipped_triangles, self_intersections
from modalmorph.shape import Shape
from transition_quality import BOUNDS, failures, quality


def _ring(n):
    return (np.append(np.arange(n), 0),)


def _circle(n, radius=1.0, phase=0.0):
    t = 2 * np.pi * (np.arange(n) + phase) / n
    return radius * np.column_stack([np.cos(t), np.sin(t)])


def _fibonacci(n):
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = np.pi * (1 + 5 ** 0.5) * i
    return np.column_stack([np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z])


def _ellipsoid(n, axes, bend=0.0):
    """A triangulated ellipsoid (Fibonacci directions), bent by ``bend`` x^2 along z."""
    u = _fibonacci(n)
    x = 30.0 * u * np.asarray(axes)
    x[:, 2] += bend * 30.0 * u[:, 0] ** 2
    return Shape(x, polys=tuple(ConvexHull(u).simplices))


def test_isotonic_is_the_least_squares_monotone_fit():
    y, w = np.array([1.0, 3.0, 2.0, 2.0, 5.0, 4.0]), np.array([1.0, 1.0, 2.0, 1.0, 1.0, 3.0])
    t = isotonic(y, w)
    np.testing.assert_allclose(t, [1.0, 2.25, 2.25, 2.25, 4.25, 4.25])
    assert np.all(np.diff(t) >= 0)
    np.testing.assert_allclose(isotonic(np.arange(5.0), np.ones(5)), np.arange(5.0))


def test_contour_goals_out_of_order_are_reordered_on_the_target():
    """Two swapped goals on a circle cross; the reordered goals are strictly in the source's
    order, on the target polygon, and the goals already in order are kept exactly."""
    n = 40
    source = Shape(_circle(n, 2.0), lines=_ring(n))
    target_points = _circle(30, 1.0, 0.3)
    target = Shape(target_points, lines=_ring(30))
    goals = closest_points(target, _circle(n, 1.0)).points
    goals[[10, 11]] = goals[[11, 10]]
    goals[25] = goals[22]                       # one goal slid back past two neighbours
    assert self_intersections(goals, source.edges()) > 0
    out = fold_free_goals(source, target, goals, np.ones(n))
    assert self_intersections(out, source.edges()) == 0
    assert closest_points(target, out).distance.max() < 1e-12
    angle = np.unwrap(np.arctan2(out[:, 1], out[:, 0]))
    assert np.all(np.diff(angle) > 0)
    untouched = np.setdiff1d(np.arange(n), [9, 10, 11, 12, 22, 23, 24, 25, 26])
    np.testing.assert_array_equal(out[untouched][:5], goals[untouched][:5])


@settings(max_examples=40, deadline=None)
@given(n=st.integers(20, 60), phase=st.floats(0, 1), kept=st.floats(0.6, 0.9),
       reverse=st.booleans())
def test_a_closed_contour_on_an_open_target_keeps_its_goals_spread(n, phase, kept, reverse):
    """A closed source contour whose target is cut open (a fraction ``kept`` of a circle, as by
    a field of view), goals its closest points: the goals inside the arc are already in order and
    are kept; those across the gap bunch at the arc's ends.  Round a closed source on an open
    target the parameter steps sum to 0, and with their sum's sign (rounding) the order ran
    backwards about half the time and pooled every goal onto a short stretch of the target."""
    source = Shape(_circle(n, 1.0, phase), lines=_ring(n))
    m = 40
    t = 2 * np.pi * kept * np.arange(m) / (m - 1)
    arc = np.column_stack([np.cos(t), np.sin(t)])
    line = np.arange(m)[::-1] if reverse else np.arange(m)
    target = Shape(arc, lines=(line,))
    goals = closest_points(target, source.points).points
    out = fold_free_goals(source, target, goals, np.ones(n))
    inside = closest_points(Shape(arc[[0, -1]]), goals).distance > 0.2
    np.testing.assert_allclose(out[inside], goals[inside], atol=1e-9)


@pytest.mark.parametrize("reverse", [False, True])
def test_an_open_contour_whose_first_goals_snap_to_the_far_end_keeps_its_direction(reverse):
    """An open source arc that starts in the gap of an open target arc (its first goals snap to
    the target's far end, unexplained: confidence 0) and then runs along it: the confident goals
    are in order and are kept, but the first few, which make room at the target's start for the
    yielding ones (at the minimum gap).  Unweighted, the far-end goals outvoted the rest (the sum of the
    steps is last minus first) and the order ran backwards, pooling every goal together."""
    a = 2 * np.pi * np.r_[np.linspace(0.82, 0.88, 4), np.linspace(0.0, 0.6, 30)]
    source = Shape(np.column_stack([np.cos(a), np.sin(a)]) * 1.05, lines=(np.arange(34),))
    t = 2 * np.pi * 0.8 * np.arange(40) / 39
    target = Shape(np.column_stack([np.cos(t), np.sin(t)]),
                   lines=(np.arange(40)[::-1] if reverse else np.arange(40),))
    goals = closest_points(target, source.points).points
    weights = np.r_[np.zeros(4), np.ones(30)]
    out = fold_free_goals(source, target, goals, weights)
    np.testing.assert_allclose(out[10:], goals[10:], atol=1e-9)


def test_contour_order_follows_a_reversed_target_and_open_lines():
    """A target polyline running the other way round keeps the source's order reversed on it;
    an open source line on an open target stays within the target's ends."""
    n = 24
    source = Shape(_circle(n, 2.0), lines=_ring(n))
    target = Shape(_circle(n, 1.0)[::-1].copy(), lines=_ring(n))
    goals = _circle(n, 1.0)
    goals[[5, 6]] = goals[[6, 5]]
    out = fold_free_goals(source, target, goals)
    assert self_intersections(out, source.edges()) == 0
    angle = np.unwrap(np.arctan2(out[:, 1], out[:, 0]))
    assert np.all(np.diff(angle) > 0)

    x = np.linspace(0.0, 1.0, 12)
    points = np.column_stack([x, np.zeros(12)])
    line = (np.arange(12),)
    tpoints = np.column_stack([np.linspace(0.0, 2.0, 5), np.ones(5)])
    goals = np.column_stack([2.0 * x, np.ones(12)])
    goals[[0, 1, 11]] = [[0.3, 1.0], [0.0, 1.0], [1.7, 1.0]]
    out = ordered_on_contour(points, line, goals, tpoints, [(np.arange(5), False)], np.ones(12))
    assert np.all(np.diff(out[:, 0]) > 0) and out[:, 0].min() >= 0 and out[:, 0].max() <= 2.0
    np.testing.assert_allclose(out[:, 1], 1.0)


def test_flipped_surface_goals_are_relaxed_on_the_target():
    """Goals of a sphere with a patch folded over (two vertices' goals swapped and one pulled
    across its neighbours) flip triangles; the relaxed goals flip none and stay on the target."""
    source = _ellipsoid(300, (1.0, 1.0, 1.0))
    target = _ellipsoid(500, (0.9, 0.9, 0.9))
    tri = source.triangles()
    goals = closest_points(target, 0.9 * source.points).points
    a, b = tri[0, 0], tri[0, 1]
    goals[[a, b]] = goals[[b, a]]
    c = tri[50, 0]
    goals[c] = goals[tri[50, 1]] + 1.5 * (goals[tri[50, 1]] - goals[c])
    goals[c] = closest_points(target, goals[c][None]).points[0]
    assert flipped_triangles(goals, source.points, tri) > 0
    out = unfolded_on_surface(source.points, tri, goals, CellLocator(target))
    assert flipped_triangles(out, source.points, tri) == 0
    assert closest_points(target, out).distance.max() < 1e-9
    kept = np.all(out == goals, axis=1)
    assert np.count_nonzero(kept) > 0.8 * source.n


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), far=st.sampled_from([1.0, 100.0, 1e4]))
def test_a_collapsed_goal_triangle_is_folded_whatever_its_rounding(seed, far):
    """Goal triangles collapsed to a point or a line up to rounding (two vertices 1e-13 of an
    edge apart, or the three on one line), far from the origin or not: folded (inside out) in
    the goals' fold test and in the frames' quality measure alike, whatever the rounding's
    direction; the test was the sign of their facing, which that direction decides.  A thin
    triangle of 1e-6 of its area, the right way round, is not folded."""
    from modalmorph.correspond.foldfree import flipped
    from modalmorph.dynamics.quality import frame_flipped_mask
    rng = np.random.default_rng(seed)
    source = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    tri = np.array([[0, 1, 2]])
    base = rng.normal(size=3) * far
    nudge = rng.normal(size=3) * 1e-13
    collapsed = [np.array([base, base + nudge, base + [0.0, 1.0, 0.0]]),
                 np.array([base, base + [1.0, 0.0, 0.0], base + [2.0, 0.0, 0.0] + nudge])]
    thin = np.array([base, base + [1.0, 0.0, 0.0], base + [0.0, 1e-6, 0.0]])
    up = np.array([[0.0, 0.0, 1.0]])
    for goals, folded in [(g, True) for g in collapsed] + [(thin, False)]:
        assert flipped(up, np.array([True]), goals, tri, 1.0)[0] == folded
        # The frame measure with the source's other vertices far away, so the fitted turn is the
        # identity: only the triangle's own facing decides.
        points = np.vstack([source, [[5.0, 5.0, 5.0], [-5.0, 5.0, -5.0], [5.0, -5.0, -5.0]]])
        frame = np.vstack([goals - base, points[3:]])
        assert frame_flipped_mask(frame[None] + base, points, tri)[0, 0] == folded


def test_relaxation_stops_once_it_no_longer_lowers_the_flips():
    """A relaxation that cannot lower the flipped triangles (a target that projects every relaxed
    goal onto one point, so the relaxed triangles collapse) stops after RELAX_PATIENCE steps of the
    shape-preserving Laplacian and as many of the umbrella one, not RELAX_STEPS, and keeps the
    goals with the fewest flips: the given ones."""
    from modalmorph.correspond import foldfree
    source = _ellipsoid(300, (1.0, 1.0, 1.0))
    tri = source.triangles()
    goals = source.points.copy()
    a, b = tri[0, 0], tri[0, 1]
    goals[[a, b]] = goals[[b, a]]
    assert flipped_triangles(goals, source.points, tri) > 0

    class Stuck:
        """Projects every query point onto the first goal."""
        calls = 0

        def query(self, points):
            Stuck.calls += 1
            return CellLocator(goals[:1]).query(np.repeat(goals[:1], len(points), axis=0))

    out = unfolded_on_surface(source.points, tri, goals, Stuck())
    assert Stuck.calls == 2 * foldfree.RELAX_PATIENCE < foldfree.RELAX_STEPS
    assert np.array_equal(out, goals)


def _sunnybrook(case, i):
    vtkio = pytest.importorskip("modalmorph.io.vtkio")
    base = resources.files("modalmorph") / "data" / "sunnybrook" / case / "2d"
    pair = []
    for phase in ("ED", "ES"):
        path = base / f"slice{i:02d}_{phase}.vtp"
        if not path.is_file():
            pytest.skip("slice not embedded")
        with resources.as_file(path) as p:
            pair.append(vtkio.shape_from_polydata(vtkio.read_polydata(p), dim=2))
    return pair


def test_sunnybrook_correspondence_keeps_the_contour_order():
    """Every vertex keeps a matched position on the target and a confidence; the positions do
    not cross (the registered vertices' closest points crossed 76 times on this pair)."""
    S, T = _sunnybrook("SC-HF-I-07", 2)
    m = mm.match(S, T)
    assert m.positions.shape == S.points.shape and np.all(np.isfinite(m.positions))
    assert np.all(m.target_index >= 0) and np.all((m.confidence >= 0) & (m.confidence <= 1))
    assert self_intersections(m.positions, S.edges()) == 0
    assert closest_points(T, m.positions).distance.max() <= 1e-9 * np.ptp(T.points, axis=0).max()


@pytest.mark.parametrize("case,i,config", [
    ("SC-N-02", 4, dict(element="axial", scale="reduced")),
    ("SC-N-02", 8, dict(element="axial", scale="reduced", damping=(0.005, 0.03))),
    ("SC-HF-I-07", 1, dict(element="sclaroff", scale="dense")),
], ids=["N-02-4-axial-reduced", "N-02-8-axial-reduced-paper", "HF-I-07-1-sclaroff-dense"])
def test_sunnybrook_morphs_do_not_fold(case, i, config):
    """Full-resolution slice pairs whose frames crossed themselves (2, 1 and 14 crossings; the
    goals the last frame reaches crossed 4, 6 and 25 times); now none, within every bound."""
    S, T = _sunnybrook(case, i)
    m = mm.morph(S, T, **config)
    q = quality(m, S, T)
    assert q["crossings"] == 0 and m.metrics["folds"] == 0, q
    assert not failures(q), q


@pytest.mark.parametrize("element,bend", [("sclaroff", 0.4), ("axial", 0.2)])
def test_bent_thin_surface_morph_does_not_flip(element, bend):
    """A bent flat ellipsoid as target.  Sclaroff's element: closest points of the registered
    surface flipped 3 goal triangles (3 in the frames); the relaxed goals flip none.  The bar
    element, on a milder bend, guards the relaxation against turning good goals over (on the
    stronger bend its match turns the shape by 178 degrees, and the metric, against the
    source's normals, counts about 89 triangles turned with it)."""
    S = _ellipsoid(200, (1.4, 1.0, 0.4))
    T = _ellipsoid(150, (1.5, 1.0, 0.15), bend=bend)
    m = mm.morph(S, T, element=element)
    q = quality(m, S, T)
    assert q["flipped"] == 0 and m.metrics["folds"] == 0, q
    assert not failures(q), q
    assert set(BOUNDS) >= {"crossings", "flipped"}


def test_paper_goals_are_kept_as_the_paper_defines_them(surface_pair):
    """refine='none' (the paper's targets, not on the target's cells: matched target nodes and
    neighbourhood means) is not reordered or relaxed: the goals of the morph are the paper's."""
    from modalmorph.correspond.unmatched import node_targets
    from modalmorph.geometry import mean_spacing
    S, T = surface_pair.source, surface_pair.target
    radius = 6.0 * mean_spacing(T.points)
    m = mm.morph(S, T, refine="none", radius=radius)
    paper, _ = node_targets(S.points, T.points, m.match.target_index, radius)
    assert m.params["goals_moved"] == 0
    np.testing.assert_allclose(m.targets, paper, atol=1e-9 * np.ptp(T.points))
    assert flipped_triangles(paper, S.points, S.triangles()) > 0
