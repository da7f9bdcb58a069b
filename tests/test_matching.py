"""Modal matching (the paper's method, ``refine='none'``): self and permuted matches exact,
ground-truth precision/recall on differently sampled, deformed and rotated pairs, invariance to
rotation, translation, units.  The refined default is tested in ``test_refine.py``."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import modalmorph as mm
from modalmorph import synthetic
from modalmorph.shape import Shape


#: Precision / recall reached on the synthetic pairs (3 seeds x {0, 30} degrees); the README
#: quotes these.  (element, dim) -> (precision, recall) lower bounds asserted.
REACHED = {("sclaroff", 2): (0.95, 0.95), ("sclaroff", 3): (0.98, 0.98),
           ("axial", 2): (0.5, 0.5), ("axial", 3): (0.7, 0.65)}


def rotation2(deg):
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


def _permuted(shape, perm):
    inv = np.argsort(perm)
    lines = tuple(inv[l] for l in shape.lines)
    polys = tuple(inv[p] for p in shape.polys)
    return Shape(shape.points[perm], lines, polys)


@pytest.mark.parametrize("element", ["sclaroff", "axial"])
@pytest.mark.parametrize("which", ["contour", "surface"])
def test_self_and_permuted_matching_is_exact(element, which, contour_pair, surface_pair):
    S = (contour_pair if which == "contour" else surface_pair).source
    for refine in ("none", "modal-cpd"):
        same = mm.match(S, S, element=element, refine=refine)
        assert np.array_equal(same.target_index, np.arange(S.n))
        perm = np.random.default_rng(5).permutation(S.n)
        shuffled = mm.match(S, _permuted(S, perm), element=element, refine=refine)
        assert np.array_equal(perm[shuffled.target_index], np.arange(S.n))


@pytest.mark.parametrize("element, dim", sorted(REACHED))
def test_ground_truth_precision_and_recall(element, dim):
    results = []
    for seed in range(3):
        for angle in (0.0, 30.0):
            pair = (synthetic.contour_pair(seed=seed, angle_deg=angle) if dim == 2
                    else synthetic.surface_pair(seed=seed, angle_deg=angle))
            results.append(pair.precision_recall(mm.match(pair.source, pair.target, element=element,
                                                          refine="none").target_index))
    precision, recall = np.mean(results, axis=0)
    print(f"{element} {dim}D precision {precision:.3f} recall {recall:.3f}")
    want_p, want_r = REACHED[(element, dim)]
    assert precision >= want_p and recall >= want_r, (precision, recall)


def test_mutual_rule_is_precise(contour_pair):
    m = mm.match(contour_pair.source, contour_pair.target, assignment="mutual", refine="none")
    precision, recall = contour_pair.precision_recall(m.target_index)
    assert precision >= 0.9 and recall >= 0.5
    taken = m.target_index[m.target_index >= 0]
    assert len(set(taken.tolist())) == len(taken)


def test_match_reports_transform_and_affinity(contour_pair):
    m = mm.match(contour_pair.source, contour_pair.target, refine="none")
    assert m.scale == pytest.approx(0.8, rel=0.1)
    angle = np.degrees(np.arctan2(m.rotation[1, 0], m.rotation[0, 0]))
    assert angle == pytest.approx(30.0, abs=5.0)
    assert np.all(np.isfinite(m.affinity)) and np.all(m.affinity >= 0)
    assert m.pairs.shape == (m.n_matched, 2)


def test_refined_transform_is_the_similarity_of_the_matched_positions(contour_pair):
    """Refined, the reported similarity is the least-squares one taking every matched source
    vertex to its matched position (the scale within 10 % of the truth)."""
    from modalmorph.geometry import fit_similarity
    m = mm.match(contour_pair.source, contour_pair.target)
    fit = fit_similarity(contour_pair.source.points, m.positions)
    np.testing.assert_allclose(m.rotation, fit.rotation, atol=1e-12)
    np.testing.assert_allclose(m.translation, fit.translation, atol=1e-9)
    assert m.scale == pytest.approx(0.8, rel=0.1)


@settings(max_examples=6, deadline=None)
@given(angle=st.floats(-180, 180), shift=st.tuples(st.floats(-500, 500), st.floats(-500, 500)),
       unit=st.sampled_from([1e-3, 1.0, 25.4]))
def test_matching_invariant_to_moving_both_shapes_and_to_the_unit(contour_pair, angle, shift, unit):
    """The same rotation, translation and unit change applied to both shapes changes no match."""
    base = mm.match(contour_pair.source, contour_pair.target, refine="none").target_index

    def move(shape):
        return Shape(shape.points @ rotation2(angle).T * unit + np.array(shift) * unit, shape.lines)

    again = mm.match(move(contour_pair.source), move(contour_pair.target), refine="none").target_index
    assert np.array_equal(again, base)


@settings(max_examples=6, deadline=None)
@given(angle=st.floats(-30, 30))
def test_target_turned_up_to_30_degrees_still_matches(angle):
    pair = synthetic.contour_pair(seed=2, angle_deg=angle)
    precision, recall = pair.precision_recall(mm.match(pair.source, pair.target, refine="none").target_index)
    assert precision >= 0.7 and recall >= 0.7


def test_dense_unwarped_surface_matches_within_half_a_spacing():
    """400 -> 340 nodes, turned 30 degrees and scaled but not warped: the matcher itself holds on
    dense samplings (precision 1.00, median error 0.40 spacings measured).  On the warped pairs the
    median error is a fixed angle (about 10 degrees at 100 to 800 nodes), the modal optimum lying
    off the ground truth under the warp's shear, so the one-spacing precision falls as the spacing
    shrinks; that is not asserted here."""
    pair = synthetic.surface_pair(n1=400, n2=340, warp=0.0, seed=0)
    index = mm.match(pair.source, pair.target, refine="none").target_index
    precision, recall = pair.precision_recall(index)
    assert precision >= 0.95 and recall >= 0.95, (precision, recall)
    assert np.median(pair.errors_in_spacings(index)) <= 0.6


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), widths=st.lists(st.integers(1, 6), min_size=1, max_size=6))
def test_block_maps_are_scipys_procrustes(seed, widths):
    """fit_block_maps (one cross-product, a batched svd per block width, the sign for single
    modes) attains each block's orthogonal Procrustes optimum, tr(Q^T M) = the sum of M's singular
    values, and is scipy's orthogonal_procrustes to rounding where that is unique (M regular);
    a single mode's map is the sign of its cross-product, +-0 included."""
    from scipy.linalg import orthogonal_procrustes
    from modalmorph.correspond.matching import fit_block_maps
    rng = np.random.default_rng(seed)
    edges = np.cumsum([0] + widths)
    runs = [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]
    F1, F2 = rng.normal(size=(30, 3, edges[-1])), rng.normal(size=(25, 3, edges[-1]))
    F2[:, :, 0] = 0.0                                    # a zero cross-product: +-0 signs
    i, j = rng.integers(0, 30, size=20), rng.integers(0, 25, size=20)
    for run, Q in zip(runs, fit_block_maps(F1, F2, i, j, runs)):
        w = run.stop - run.start
        a, b = F2[j][:, :, run].reshape(-1, w), F1[i][:, :, run].reshape(-1, w)
        M = a.T @ b
        if w == 1:
            assert np.array_equal(Q, orthogonal_procrustes(a, b)[0])
            continue
        np.testing.assert_allclose(Q @ Q.T, np.eye(w), atol=1e-12)
        singular = np.linalg.svd(M, compute_uv=False)
        assert np.sum(Q * M) == pytest.approx(np.sum(singular), rel=1e-12)
        if singular[-1] > 1e-8 * singular[0]:
            np.testing.assert_allclose(Q, orthogonal_procrustes(a, b)[0], atol=1e-10)




@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), size=st.integers(1, 60), ties=st.booleans())
def test_reliable_median_is_numpys(seed, size, ties):
    """The rejection's median (one partition) is np.median bit for bit, odd and even counts, with
    repeated values too."""
    from modalmorph.correspond.matching import _median
    rng = np.random.default_rng(seed)
    z = rng.exponential(size=size)
    if ties:
        z = np.round(z, 1)
    assert _median(z) == float(np.median(z))


@pytest.mark.parametrize("element", ["sclaroff", "axial"])
@pytest.mark.parametrize("pair", ["contour-0", "contour-1", "contour-2", "surface-1"])
def test_screened_starts_pick_what_every_start_run_to_convergence_picks(element, pair):
    """best_alternation screens the turned starts (SCREEN_ITERATIONS alternations each, the best
    resumed): on synthetic pairs turned 30 degrees, where turned starts win with bars, it returns
    the start and the matches of running every start to convergence and applying the rule."""
    from modalmorph.correspond import matching
    from modalmorph.options import make_options
    from modalmorph.pipeline import _build, default_match_modes
    kind, seed = pair.split("-")
    p = (synthetic.contour_pair(seed=int(seed)) if kind == "contour"
         else synthetic.surface_pair(120, 100, seed=int(seed)))
    models = _build(p.source, p.target, make_options(element=element), None, {})
    count = default_match_modes(models.modes1, models.modes2, models.X1.shape[1], element)
    F1, l1 = matching.features(models.modes1, count)
    F2, l2 = matching.features(models.modes2, count)
    runs = matching.blocks(l1, l2)
    args = (models.X1, models.X2, F1, F2, runs)
    full = [matching.alternate(*args, start, "global", 4.0, matching.MAX_ITERATIONS)
            for start in matching.start_rotations(models.X1)]
    scores = [matching._objective(r[0]) for r in full]
    turned = 1 + int(np.argmin(scores[1:]))
    want = turned if scores[turned] < (1.0 - matching.ORIENTATION_MARGIN) * scores[0] else 0
    got = matching.best_alternation(*args, "global", 4.0)
    assert got[-1]["start"] == want
    assert np.array_equal(got[1], full[want][1]) and np.array_equal(got[2], full[want][2])
    np.testing.assert_array_equal(got[0], full[want][0])


@pytest.mark.parametrize("element", ["sclaroff", "axial"])
def test_a_screened_start_resumes_only_below_the_given_objective(element, monkeypatch):
    """best_alternation resumes its best screened start only when that start's objective is already
    below the given orientation's (synthetic surface 120/100: with Sclaroff's element it is 1.25
    of it and is not resumed, the given run kept; with bars 0.92, resumed and kept); a start not
    resumed reports its screened objective."""
    from modalmorph.correspond import matching
    from modalmorph.options import make_options
    from modalmorph.pipeline import _build, default_match_modes
    p = synthetic.surface_pair(120, 100, seed=1)
    models = _build(p.source, p.target, make_options(element=element), None, {})
    count = default_match_modes(models.modes1, models.modes2, models.X1.shape[1], element)
    F1, l1 = matching.features(models.modes1, count)
    F2, l2 = matching.features(models.modes2, count)
    calls = []
    real = matching.alternate

    def spy(*args, **kwargs):
        run = real(*args, **kwargs)
        calls.append((kwargs.get("resume") is not None, kwargs.get("assign_last", True), run))
        return run

    monkeypatch.setattr(matching, "alternate", spy)
    got = matching.best_alternation(models.X1, models.X2, F1, F2, matching.blocks(l1, l2), "global", 4.0)
    given = matching._objective(calls[0][2][0])
    screened = min(matching._objective(run[0]) for _, last, run in calls[1:] if not last)
    resumed = [run for again, _, run in calls if again]
    assert bool(resumed) == (screened < given) == (element == "axial")
    assert got[-1]["start"] == (1 if element == "axial" else 0)
    if not resumed:
        assert got[-1]["best_turned_objective"] == screened


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), dim=st.sampled_from([2, 3]), m=st.integers(3, 60))
def test_horn_rotation_is_fit_similarity_rotation_bit_for_bit(seed, dim, m):
    """The alternation's rotation-only Horn fit is exactly geometry.fit_similarity's rotation
    (the alternation's matches must not depend on which one it calls)."""
    from modalmorph.correspond.matching import horn_rotation
    from modalmorph.geometry import fit_similarity
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(m, dim))
    y = 1.3 * x @ np.linalg.qr(rng.normal(size=(dim, dim)))[0] + rng.normal(scale=0.2, size=(m, dim))
    assert np.array_equal(horn_rotation(x, y), fit_similarity(x, y).rotation)
