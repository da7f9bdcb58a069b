"""The benchmark's ground-truth cases (bench/cases.py): deterministic, and their truth is exact."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("vtkmodules")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

import cases as C  # noqa: E402


def _lv():
    return C.sunnybrook_lv("SC-HF-I-07", ring=24, levels=1)


def test_case_generation_is_deterministic():
    for name in ("sunnybrook-hf-s3", "cap-endo-paper", "synthetic-surface"):
        try:
            a, b = C.BUILDERS[name](), C.BUILDERS[name]()
        except C.CaseUnavailable:
            continue
        assert np.array_equal(a.source.points, b.source.points)
        assert np.array_equal(a.target.points, b.target.points)
        assert np.array_equal(a.truth, b.truth)
        assert [np.array_equal(p, q) for p, q in zip(a.target.polys, b.target.polys)] == [True] * len(a.target.polys)


def test_surface_truth_is_the_source_for_an_identity_warp():
    P, tris = _lv()
    c = C.surface_case("identity", P, P, tris, 400, 350, C.Warp(), C.Pose(), "", "")
    assert c.source.n != c.target.n
    np.testing.assert_allclose(c.truth, c.source.points, atol=1e-9 * c.diagonal)
    assert c.score(c.source.points)["precision"] == 1.0


def test_surface_truth_follows_a_similarity_exactly():
    P, tris = _lv()
    pose = C.Pose(angle_deg=25.0, scale=1.2, shift=0.3, seed=4)
    c = C.surface_case("posed", P, P, tris, 400, 350, C.Warp(), pose, "", "")
    np.testing.assert_allclose(c.truth, pose.apply(c.source.points, P), atol=1e-9 * c.diagonal)
    # the truth lies on the moved full-resolution surface, within a fraction of the target spacing
    # from the independently decimated target
    off = np.linalg.norm(c.project(c.truth) - c.truth, axis=1)
    assert np.median(off) < 0.1 * c.spacing


def test_surface_truth_carries_a_second_state_by_vertex_identity():
    # target state = source state shifted per vertex: the truth must move every source vertex by
    # the barycentric mix of those per-vertex shifts (checked with a field linear in position)
    P, tris = _lv()
    A = np.array([[1.1, 0.1, 0.0], [0.0, 0.9, 0.2], [0.05, 0.0, 1.0]])
    c = C.surface_case("linear", P, P @ A.T, tris, 300, 250, C.Warp(), C.Pose(), "", "")
    np.testing.assert_allclose(c.truth, c.source.points @ A.T, atol=1e-9 * c.diagonal)


def test_contour_truth_is_exact_for_identity_and_similarity():
    full = C.sunnybrook_contour("SC-HF-I-07", 3)
    c = C.contour_case("identity", full, 40, 33, C.Warp(), C.Pose(), (0.0, 0.5), "", "")
    np.testing.assert_allclose(c.truth, c.source.points, atol=1e-9 * c.diagonal)
    pose = C.Pose(angle_deg=30.0, scale=0.8, shift=0.2, seed=2)
    c = C.contour_case("posed", full, 40, 33, C.Warp(), pose, (0.0, 0.5), "", "")
    np.testing.assert_allclose(c.truth, pose.apply(c.source.points, full), atol=1e-9 * c.diagonal)


def test_score_counts_right_matches_within_the_tolerance():
    c = C.case("sunnybrook-hf-s3")
    right = c.score(c.truth)
    assert right["precision"] == 1.0 and right["matched"] == 1.0 and right["median_error"] == 0.0
    off = c.truth.copy()
    off[::2] += 2.0 * C.TOLERANCE_SPACINGS * c.spacing      # every other vertex wrong
    off[1::4] = np.nan                                       # a quarter unmatched
    s = c.score(off)
    assert s["matched"] == pytest.approx(0.75)
    assert s["precision"] == pytest.approx(1 / 3)


def test_bar_correspondence_on_a_traced_contour_does_not_depend_on_its_pose():
    """A segmented slice's contour lies on the image's pixel grid; turned or scaled, its bars (the
    Delaunay graph) and so its match stay the same (qhull's own triangulation changed 12 of 146
    edges here, and the matched positions by 3.5e-4 of the diagonal)."""
    import modalmorph as mm
    from modalmorph.geometry import bbox_diagonal
    from modalmorph.shape import Shape
    c = C.case("sunnybrook-hf-s7")
    S, T = c.source, c.target
    base = mm.match(S, T, element="axial")
    a = np.radians(40.0)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    for move in (lambda x: x @ R.T + [37.0, 74.0], lambda x: 1000.0 * x):
        moved = mm.match(Shape(move(S.points), S.lines), Shape(move(T.points), T.lines), element="axial")
        np.testing.assert_allclose(moved.positions, move(base.positions),
                                   atol=1e-9 * bbox_diagonal(move(T.points)))
