"""The morph end to end: approaches the target, finite, deterministic, unit invariant."""
import numpy as np
import pytest

import modalmorph as mm
from modalmorph.shape import Shape


@pytest.mark.parametrize("element", ["sclaroff", "axial"])
@pytest.mark.parametrize("which", ["contour", "surface"])
def test_morph_approaches_the_target(element, which, contour_pair, surface_pair):
    pair = contour_pair if which == "contour" else surface_pair
    m = mm.morph(pair.source, pair.target, element=element)
    assert np.all(np.isfinite(m.frames))
    np.testing.assert_allclose(m.frames[0], pair.source.points)
    mean = m.metrics["mean_distance"]
    assert m.metrics["converged"]
    assert mean[-1] < 0.4 * mean[0]
    assert mean[-1] < 0.035
    assert m.frames.shape == (len(m.times), pair.source.n, pair.source.dim)
    for key in ("mean_distance", "hausdorff", "strain_energy"):
        assert m.metrics[key].shape == m.times.shape and np.all(np.isfinite(m.metrics[key]))


def test_morph_with_all_modes_reaches_the_node_targets(contour_pair):
    """With every mode of a model that has them all (bars: 2n), each node lands on its target.
    (The Sclaroff model keeps only the resolvable part of its Gaussian basis, so it cannot.)"""
    m = mm.morph(contour_pair.source, contour_pair.target, element="axial", modes_fraction=1.0,
                 tol=1e-6, steps=500)
    err = np.linalg.norm(m.frames[-1] - m.targets, axis=1).max()
    assert err < 1e-4 * np.ptp(contour_pair.target.points)


def test_morph_is_deterministic(surface_pair):
    a = mm.morph(surface_pair.source, surface_pair.target)
    b = mm.morph(surface_pair.source, surface_pair.target)
    assert np.array_equal(a.frames, b.frames)


def test_units_do_not_change_the_morph(contour_pair):
    base = mm.morph(contour_pair.source, contour_pair.target)
    S = Shape(contour_pair.source.points * 1e-3, contour_pair.source.lines)
    T = Shape(contour_pair.target.points * 1e-3, contour_pair.target.lines)
    metres = mm.morph(S, T)
    assert np.array_equal(metres.match.target_index, base.match.target_index)
    np.testing.assert_allclose(metres.frames * 1e3, base.frames, rtol=1e-6)
    np.testing.assert_allclose(metres.times, base.times)


def test_at_clamps_and_interpolates(contour_pair):
    m = mm.morph(contour_pair.source, contour_pair.target)
    np.testing.assert_allclose(m.at(-5.0), m.frames[0])
    np.testing.assert_allclose(m.at(1e9), m.frames[-1])
    mid = 0.5 * (m.times[1] + m.times[2])
    np.testing.assert_allclose(m.at(mid), 0.5 * (m.frames[1] + m.frames[2]))


def test_initial_displacement_cx(contour_pair):
    m = mm.morph(contour_pair.source, contour_pair.target, cx=1.0, modes_fraction=1.0)
    assert m.metrics["mean_distance"][0] < 0.2 * mm.morph(contour_pair.source, contour_pair.target)\
        .metrics["mean_distance"][0]


def test_progress_is_reported_in_order(contour_pair):
    seen = []
    mm.morph(contour_pair.source, contour_pair.target, progress=lambda f, msg: seen.append(f))
    assert seen == sorted(seen) and seen[-1] == 1.0
