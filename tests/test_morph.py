"""The morph end to end: approaches the target, finite, deterministic, unit invariant."""
import numpy as np
import pytest

import modalmorph as mm
from modalmorph import pipeline
from modalmorph.geometry import mean_spacing
from modalmorph.options import make_options
from modalmorph.cells import closest_points
from modalmorph.shape import Shape


#: Final mean distance over the target's diagonal, measured 0.0082 / 0.021 (Sclaroff) and
#: 0.0185 / 0.0188 (bars) on the contour / surface fixtures; asserted with a 30 % margin.
FINAL_DISTANCE = {("sclaroff", "contour"): 0.011, ("sclaroff", "surface"): 0.028,
                  ("axial", "contour"): 0.024, ("axial", "surface"): 0.025}


@pytest.mark.parametrize("element", ["sclaroff", "axial"])
@pytest.mark.parametrize("which", ["contour", "surface"])
def test_morph_approaches_the_target(element, which, contour_pair, surface_pair):
    pair = contour_pair if which == "contour" else surface_pair
    m = mm.morph(pair.source, pair.target, element=element)
    assert np.all(np.isfinite(m.frames))
    np.testing.assert_allclose(m.frames[0], pair.source.points)
    mean = m.metrics["mean_distance"]
    assert m.metrics["converged"]
    # The goals (matched positions) lie on the target's cells, between its vertices, where the
    # vertex-to-vertex distance is about a third of a spacing: the last frame is measured on them.
    assert mean[-1] < 0.45 * mean[0]
    closest = closest_points(pair.target, m.frames[-1]).distance
    assert np.median(closest) < 0.01 * np.linalg.norm(np.ptp(pair.target.points, axis=0))
    # The paper's goals are target vertices: its final distances as measured.
    paper = mm.morph(pair.source, pair.target, element=element, refine="none").metrics["mean_distance"]
    assert paper[-1] < 0.4 * paper[0]
    assert paper[-1] < FINAL_DISTANCE[(element, which)]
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


@pytest.mark.parametrize("element", ["sclaroff", "axial"])
@pytest.mark.parametrize("which", ["contour", "surface"])
def test_units_do_not_change_the_morph(element, which, contour_pair, surface_pair):
    pair = contour_pair if which == "contour" else surface_pair
    base = mm.morph(pair.source, pair.target, element=element)
    S = Shape(pair.source.points * 1e-3, pair.source.lines, pair.source.polys)
    T = Shape(pair.target.points * 1e-3, pair.target.lines, pair.target.polys)
    metres = mm.morph(S, T, element=element)
    assert np.array_equal(metres.match.target_index, base.match.target_index)
    # Same to 1e-6 of the shape's size (rounding of the normalisation, amplified by the basis
    # truncation of the Gaussian element, moves near-zero coordinates by ~1e-7 of the size).
    size = np.ptp(pair.source.points)
    np.testing.assert_allclose(metres.frames * 1e3, base.frames, rtol=1e-6, atol=1e-6 * size)
    np.testing.assert_allclose(metres.times, base.times)


@pytest.mark.parametrize("which", ["contour", "surface"])
def test_length_options_are_in_the_input_unit(which, contour_pair, surface_pair):
    """sigma and radius given in millimetres and in metres give the same morph, scaled, and are
    reported as given; sigma is the same width for both models (each in its own normalised unit)."""
    pair = contour_pair if which == "contour" else surface_pair
    sigma, radius = 3.0 * mean_spacing(pair.source.points), 1.5 * mean_spacing(pair.target.points)
    base = mm.morph(pair.source, pair.target, sigma=sigma, radius=radius)
    S = Shape(pair.source.points * 1e-3, pair.source.lines, pair.source.polys)
    T = Shape(pair.target.points * 1e-3, pair.target.lines, pair.target.polys)
    metres = mm.morph(S, T, sigma=sigma * 1e-3, radius=radius * 1e-3)
    assert np.array_equal(metres.match.target_index, base.match.target_index)
    size = np.ptp(pair.source.points)
    np.testing.assert_allclose(metres.frames * 1e3, base.frames, rtol=1e-6, atol=1e-6 * size)
    assert base.params["sigma"] == pytest.approx(sigma) and base.params["radius"] == radius
    assert base.match.info["target_sigma"] == pytest.approx(sigma)
    models = pipeline._build(pair.source, pair.target, make_options(sigma=sigma), None, {})
    assert models.sigma * models.frame1.scale == pytest.approx(sigma)
    assert models.sigma2 * models.frame2.scale == pytest.approx(sigma)
    # radius is the paper's rule for unmatched nodes (refined, every vertex is matched).
    default = mm.morph(pair.source, pair.target, radius=radius, refine="none")
    assert not np.allclose(default.frames[-1], mm.morph(pair.source, pair.target, radius=4 * radius,
                                                         refine="none").frames[-1])


def test_modes_fraction_acts_on_the_reduced_bar_path(contour_pair):
    """On the reduced bar path the fraction applies to the 80 computed modes (the dynamics then
    adds the residual vector): 0.3 and 1.0 give different frames and the report says which."""
    runs = {f: mm.morph(contour_pair.source, contour_pair.target, element="axial", scale="reduced",
                        modes_fraction=f) for f in (0.3, 1.0)}
    assert runs[0.3].params["retained_modes"] == 24 and runs[1.0].params["retained_modes"] == 80
    assert runs[0.3].params["model_modes"] == runs[1.0].params["model_modes"] == 80
    assert not np.allclose(runs[0.3].frames[1], runs[1.0].frames[1])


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
