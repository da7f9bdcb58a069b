"""Keyframe sequences (modalmorph.sequence): through every keyframe, on K0's mesh, periodic."""
import warnings

import numpy as np
import pytest

import modalmorph as mm
from modalmorph import synthetic
from modalmorph.cells import closest_points
from modalmorph.errors import ModalMorphWarning
from modalmorph.geometry import bbox_diagonal


def _on_surface(points, key):
    """Mean vertex-to-cell distance of ``points`` to shape ``key`` over its diagonal (one way)."""
    return float(closest_points(key, points).distance.mean()) / bbox_diagonal(key.points)


@pytest.fixture(scope="module")
def three_contours():
    """Three keyframes: a contour, the same shape warped and smaller, and a third warp of it."""
    a = synthetic.contour_pair(60, 48, seed=1)
    b = synthetic.contour_pair(60, 40, seed=2, angle_deg=10.0)
    return a.source, a.target, b.target


@pytest.fixture(scope="module")
def cycle(three_contours):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModalMorphWarning)
        return mm.sequence(three_contours, periodic=True, frames_per_segment=6)


def test_passes_through_every_keyframe_on_k0s_mesh(cycle, three_contours):
    k0 = three_contours[0]
    assert cycle.frames.shape == (1 + 3 * 6, k0.n, 2)
    assert list(cycle.keyframe_times) == [0.0, 1.0, 2.0, 3.0]         # periodic: one more entry
    np.testing.assert_allclose(cycle.frames[0], k0.points, rtol=0, atol=1e-9)
    for i, t in enumerate(cycle.keyframe_times):
        frame = int(np.flatnonzero(cycle.times == t)[0])                  # a keyframe time is a frame time
        assert frame == 6 * i
        key = three_contours[i % 3]
        assert _on_surface(cycle.frames[frame], key) <= 0.01
        assert cycle.metrics["keyframe_mean_distance"][i] <= 0.01
    assert cycle.metrics["keyframe_mean_distance"][0] < 1e-12
    assert len(cycle.segments) == 3 and all(s.frames.shape[1] == k0.n for s in cycle.segments)


def test_each_segment_starts_where_the_last_ended(cycle):
    for before, after in zip(cycle.segments, cycle.segments[1:]):
        np.testing.assert_allclose(before.frames[-1], after.frames[0], rtol=0, atol=1e-9)
        assert before.times[-1] == after.times[0]
    assert np.all(np.diff(cycle.times) > 0)
    # The sequence's time maps to its segments' frames.
    for t in (0.0, 0.5, 1.0, 1.25, 2.0, 2.9, 3.0):
        s = cycle.segments[cycle.segment_at(t)]
        assert s.times[0] <= t <= s.times[-1]
    np.testing.assert_array_equal(cycle.at(1.0), cycle.frames[6])


def test_per_frame_metrics_cover_every_frame(cycle):
    for key in ("mean_distance", "hausdorff", "excursion", "overshoot", "self_intersections",
                "flipped_triangles", "strain_energy"):
        assert len(cycle.metrics[key]) == len(cycle.times)
    assert len(cycle.metrics["matched"]) == 3
    assert cycle.params["periodic"] is True and cycle.params["frames_per_segment"] == 6


def test_not_periodic_ends_on_the_last_keyframe(three_contours):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModalMorphWarning)
        s = mm.sequence(three_contours[:2], frames_per_segment=4)
    assert list(s.keyframe_times) == [0.0, 1.0] and len(s.times) == 5
    assert _on_surface(s.frames[-1], three_contours[1]) <= 0.01


def test_surface_sequence(surface_pair):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModalMorphWarning)
        s = mm.sequence([surface_pair.source, surface_pair.target], periodic=True, frames_per_segment=3)
    assert s.frames.shape == (7, surface_pair.source.n, 3)
    assert s.metrics["keyframe_mean_distance"].max() <= 0.01
    assert _on_surface(s.frames[3], surface_pair.target) <= 0.01
    assert _on_surface(s.frames[6], surface_pair.source) <= 0.01


@pytest.mark.parametrize("kwargs, text", [
    (dict(shapes=1), "at least 2 keyframes"),
    (dict(frames_per_segment=0), "frames_per_segment"),
    (dict(frames_per_segment=2.5), "frames_per_segment"),
    (dict(frames_per_segment=3, frames=4), "not both"),
])
def test_bad_arguments(three_contours, kwargs, text):
    kwargs = dict(kwargs)
    shapes = three_contours[:kwargs.pop("shapes", 3)]
    with pytest.raises(mm.ModalMorphError, match=text):
        mm.sequence(shapes, **kwargs)


def test_a_failing_segment_is_named(three_contours):
    flat = np.column_stack([np.linspace(0, 1, 30), np.zeros(30)])        # all on one line
    with pytest.raises(mm.ModalMorphError, match="keyframe 1"):
        mm.sequence([three_contours[0], flat])
