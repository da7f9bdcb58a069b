"""Morpher: a re-solve reuses the stages whose inputs are unchanged, and gives a fresh morph's result."""
from dataclasses import fields

import numpy as np
import pytest

import modalmorph as mm
from modalmorph.options import STAGE_OPTIONS, Options
from modalmorph.shape import Shape


def _same(a: mm.Morph, b: mm.Morph) -> None:
    np.testing.assert_array_equal(a.frames, b.frames)
    np.testing.assert_array_equal(a.times, b.times)
    np.testing.assert_array_equal(a.match.target_index, b.match.target_index)
    np.testing.assert_array_equal(a.match.positions, b.match.positions)
    for key in ("mean_distance", "hausdorff", "excursion", "strain_energy"):
        np.testing.assert_array_equal(np.asarray(a.metrics[key]), np.asarray(b.metrics[key]))


def test_every_option_belongs_to_one_stage():
    names = [name for stage in STAGE_OPTIONS.values() for name in stage]
    assert sorted(names) == sorted(f.name for f in fields(Options))
    assert len(names) == len(set(names))


@pytest.mark.parametrize("element", ["sclaroff", "axial"])
def test_dynamics_options_reuse_models_and_match(element, contour_pair):
    S, T = contour_pair.source, contour_pair.target
    morpher = mm.Morpher()
    first = morpher.morph(S, T, element=element)
    assert {"model", "modes", "matching", "dynamics", "metrics"} <= set(first.timings)
    _same(first, mm.morph(S, T, element=element))
    again = morpher.morph(S, T, element=element, damping=(0.3, 0.9), frames=12, k=3.0)
    assert set(again.timings) == {"dynamics", "metrics"}
    _same(again, mm.morph(S, T, element=element, damping=(0.3, 0.9), frames=12, k=3.0))
    assert len(again.times) == 12


def test_matching_options_reuse_the_models_only(contour_pair):
    S, T = contour_pair.source, contour_pair.target
    morpher = mm.Morpher()
    morpher.morph(S, T)
    paper = morpher.morph(S, T, refine="none")
    assert "matching" in paper.timings and "modes" not in paper.timings
    _same(paper, mm.morph(S, T, refine="none"))
    # Back to the default: the matching is solved again (one correspondence is kept, the last).
    assert "matching" in morpher.morph(S, T).timings


@pytest.mark.parametrize("which", ["contour", "surface"])
def test_every_matching_option_change_gives_a_fresh_morphs_result(which, contour_pair, surface_pair):
    """Whatever a stage computes for later stages (e.g. only the modes the matching reads) must
    follow the options: each change, one after another on one Morpher, equals a fresh morph."""
    pair = contour_pair if which == "contour" else surface_pair
    S, T = pair.source, pair.target
    morpher = mm.Morpher()
    for options in (dict(), dict(match_modes=40), dict(match_modes=8), dict(match_modes=40, max_affinity=2.0),
                    dict(assignment="mutual", refine="none", radius=0.2 * np.ptp(T.points))):
        _same(morpher.morph(S, T, **options), mm.morph(S, T, **options))


def test_changed_shapes_or_model_options_rebuild(contour_pair):
    S, T = contour_pair.source, contour_pair.target
    morpher = mm.Morpher()
    morpher.morph(S, T)
    assert "modes" in morpher.morph(S, T, sigma_factor=2.5).timings
    # A shape edited in place (same object, new coordinates) is seen: compared by value.
    points = S.points.copy()
    edited = Shape(points, S.lines, S.polys)
    morpher.morph(edited, T)
    points[3] += 0.05 * np.ptp(points)
    moved = morpher.morph(edited, T)
    assert "modes" in moved.timings
    _same(moved, mm.morph(Shape(points.copy(), S.lines, S.polys), T))
    # New cells with the same points are another shape too.
    open_contour = Shape(S.points, (S.lines[0][:-1],), ())
    assert "modes" in morpher.morph(open_contour, T).timings


def test_a_failed_stage_is_not_kept(contour_pair):
    S, T = contour_pair.source, contour_pair.target
    morpher = mm.Morpher()
    with pytest.raises(mm.ModalMorphError):
        morpher.morph(S, T, modes_fraction=1e-9)
    _same(morpher.morph(S, T), mm.morph(S, T))
    with pytest.raises(mm.ModalMorphError):
        morpher.morph(S, np.full((5, 2), np.nan))
    _same(morpher.morph(S, T), mm.morph(S, T))
    # A failure inside the model stage (too few nodes for a model) leaves nothing half-built.
    with pytest.raises(mm.ModalMorphError):
        morpher.morph(S, T.points[:3])
    with pytest.raises(mm.ModalMorphError):
        morpher.morph(S, T.points[:3])
    _same(morpher.morph(S, T), mm.morph(S, T))


def test_a_confidence_threshold_reuses_the_correspondence(contour_pair):
    """A dragged MinConfidence re-applies the threshold: no model, match or goals' fit solved
    again, and each step equals a fresh morph (the frames do not depend on it, the matches do)."""
    S, T = contour_pair.source, contour_pair.target
    morpher = mm.Morpher()
    first = morpher.morph(S, T)
    cuts = np.quantile(first.match.confidence, [0.25, 0.75])
    for cut in (*cuts, 0.0):
        again = morpher.morph(S, T, min_confidence=float(cut))
        assert set(again.timings) == {"matching", "dynamics", "metrics"}
        fresh = mm.morph(S, T, min_confidence=float(cut))
        _same(again, fresh)
        np.testing.assert_array_equal(again.match.target_index < 0, first.match.confidence < cut)
        np.testing.assert_array_equal(again.match.rotation, fresh.match.rotation)
        assert again.metrics["matched"] == fresh.metrics["matched"]
    # Matched positions and confidences never depend on the threshold.
    np.testing.assert_array_equal(again.match.confidence, first.match.confidence)
