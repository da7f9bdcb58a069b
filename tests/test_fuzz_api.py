"""Fuzz of the Python API: every bad array or option is a ModalMorphError (one sentence), never
another exception, a warning or a silently wrong result (issue 12, classes 4, 7 and 10)."""
import functools
import json
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import modalmorph as mm
from modalmorph import synthetic

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from modalmorph.geometry import frame_of, turn_free_diagonal
from modalmorph.options import OPTION_NAMES, make_options

FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
CONTOUR = synthetic.contour_pair(seed=1)
GOOD = CONTOUR.target.points


def _one_sentence(exc: Exception) -> None:
    text = str(exc)
    assert text and "\n" not in text and "Traceback" not in text, text


def _api_outcome(call):
    """Run ``call`` with warnings as errors (except ModalMorphWarning: frames that fold, a result
    recorded in metrics['folds']): its result, or the ModalMorphError it raised."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.simplefilter("ignore", mm.ModalMorphWarning)
        try:
            return call()
        except mm.ModalMorphError as exc:
            _one_sentence(exc)
            return exc


# --- arrays -------------------------------------------------------------------------------------

_ELEMENTS = {
    "f": st.floats(allow_nan=True, allow_infinity=True, width=64)
    | st.sampled_from([1e300, -1e300, 1e-300, 1e160, 0.0]),
    "i": st.integers(-10**6, 10**6),
    "c": st.complex_numbers(max_magnitude=10.0),
    "b": st.booleans(),
}


@st.composite
def point_arrays(draw):
    if draw(st.integers(0, 4)) == 0:
        # a good contour blown up or shrunk towards the edges of the double range
        n = draw(st.integers(10, 40))
        return synthetic.contour_pair(n, 40).source.points * draw(
            st.sampled_from([1e300, 1e160, 1e90, 1e-90, 1e-160, 1e-300]))
    kind = draw(st.sampled_from(sorted(_ELEMENTS)))
    dtype = {"f": np.float64, "i": np.int64, "c": np.complex128, "b": np.bool_}[kind]
    n = draw(st.integers(0, 30))
    d = draw(st.sampled_from([1, 2, 2, 2, 3, 4]))
    shape = draw(st.sampled_from([(n, d), (n,), (n, d, 1)]))
    return draw(hnp.arrays(dtype, shape, elements=_ELEMENTS[kind]))


@FUZZ
@given(point_arrays())
def test_any_array_is_a_shape_or_a_modal_morph_error(points):
    out = _api_outcome(lambda: mm.match(points, GOOD))
    if not isinstance(out, mm.ModalMorphError):
        assert np.all(np.isfinite(out.affinity)) and out.target_index.shape == (len(points),)


@pytest.mark.parametrize("factor", [1e300, 1e-300, 1e160, 1e-160])
def test_extreme_coordinates_are_one_clear_error(factor):
    out = _api_outcome(lambda: mm.match(CONTOUR.source.points * factor, CONTOUR.target.points * factor))
    assert isinstance(out, mm.ModalMorphError)
    assert "unit" in str(out) and "coincide" not in str(out)


@pytest.mark.parametrize("factor", [1e-90, 1e90])
def test_coordinates_inside_the_supported_range_match_as_in_any_unit(factor):
    # the same input kind at unit scale: point lists (no cells, so no normals and no points
    # between vertices in the refinement)
    ref = mm.match(CONTOUR.source.points, CONTOUR.target.points)
    out = _api_outcome(lambda: mm.match(CONTOUR.source.points * factor, CONTOUR.target.points * factor))
    np.testing.assert_array_equal(out.target_index, ref.target_index)


def test_complex_points_are_refused_not_cast():
    out = _api_outcome(lambda: mm.match(CONTOUR.source.points + 1e-3j, CONTOUR.target))
    assert isinstance(out, mm.ModalMorphError) and "complex" in str(out)


def test_negative_cell_index_is_reported_as_itself():
    lines = (np.array([0, 1, -1]),)
    out = _api_outcome(lambda: mm.match(mm.Shape(CONTOUR.source.points, lines=lines), CONTOUR.target))
    assert isinstance(out, mm.ModalMorphError) and "point -1" in str(out)


# --- options ------------------------------------------------------------------------------------

_VALUES = (st.none() | st.booleans() | st.integers(-10, 10**6) | st.floats(allow_nan=True)
           | st.complex_numbers(max_magnitude=5) | st.text(max_size=8)
           | st.sampled_from(["sclaroff", "axial", "global", "mutual", "lumped", "auto", "rubber"])
           | st.integers(0, 200).map(np.int64) | st.floats(0, 10, width=32).map(np.float32)
           | st.lists(st.floats(0, 2), max_size=3) | st.tuples(st.floats(0, 2), st.floats(0, 2)))


@FUZZ
@given(st.dictionaries(st.sampled_from(OPTION_NAMES + ("stepz",)), _VALUES, max_size=4))
def test_any_options_are_valid_or_a_modal_morph_error(options):
    out = _api_outcome(lambda: make_options(**options))
    if not isinstance(out, mm.ModalMorphError):
        text = json.dumps(out.to_dict(), allow_nan=False)  # plain, finite, serialisable
        assert "j)" not in text


@FUZZ
@given(st.integers(1, 500), st.floats(0.015625, 1e5, allow_nan=False, width=32), st.integers(10, 3000))
def test_numpy_scalars_are_the_numbers_they_hold(steps, k, nodes):
    plain = make_options(steps=steps, k=float(np.float32(k)), nodes=nodes)
    numpy = make_options(steps=np.int64(steps), k=np.float32(k), nodes=np.int32(nodes))
    assert numpy == plain and type(numpy.steps) is int and type(numpy.k) is float


def test_complex_option_is_refused():
    with pytest.raises(mm.ModalMorphError, match="k must"):
        make_options(k=2 + 1j)


# --- results ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def small_morph():
    return mm.morph(CONTOUR.source, CONTOUR.target, steps=8)


@pytest.mark.parametrize("time", [float("nan"), "1.0", 1 + 1j, None])
def test_morph_at_a_non_time_is_an_error(small_morph, time):
    with pytest.raises(mm.ModalMorphError, match="time must be a real number"):
        small_morph.at(time)


@functools.lru_cache(maxsize=1)
def _cached_morph():
    return mm.morph(CONTOUR.source, CONTOUR.target, steps=8)


@given(st.floats(allow_nan=False))
@settings(max_examples=40, deadline=None)
def test_morph_at_any_real_time_is_a_finite_shape(time):
    m = _cached_morph()
    shape = m.at(time)
    assert shape.shape == m.frames[0].shape and np.all(np.isfinite(shape))


# --- sanity of results (class 4) and honest messages (class 7) ---------------------------------

def _ellipse(n, a=1.0, b=1.0):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([a * np.cos(t), b * np.sin(t)])


def test_a_four_point_source_is_refused_with_the_fix():
    out = _api_outcome(lambda: mm.morph(_ellipse(4), _ellipse(40, 1.3, 0.8)))
    assert isinstance(out, mm.ModalMorphError)
    assert "at least" in str(out) and "more densely" in str(out)


def test_very_unlike_samplings_are_refused_with_the_fix():
    pair = synthetic.contour_pair(10, 400, seed=1)
    out = _api_outcome(lambda: mm.match(pair.source, pair.target))
    assert isinstance(out, mm.ModalMorphError) and "resample" in str(out)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 3), st.sampled_from([0.05, 0.3, 0.75, 1.0]), st.integers(1, 60),
       st.sampled_from([0.3, 1.0, 3.0]), st.sampled_from([0.5, 2.0, 8.0]),
       st.sampled_from([(0.7, 1.0), (0.005, 0.03), (2.0, 3.0)]), st.sampled_from([1e-3, 1e-2, 0.05]),
       st.sampled_from(["sclaroff", "axial"]))
def test_converged_means_the_last_frame_is_within_tol_of_its_goals(seed, fraction, steps, dt, k,
                                                                   damping, tol, element):
    """The engine's own claim checked on its output: ``converged`` only when every vertex of the
    last frame is within tol x the target's size (2 sqrt(2) x its RMS radius, what ``tol`` is
    relative to) of where it is pulled to."""
    pair = synthetic.contour_pair(30, 26, seed=seed)
    out = _api_outcome(lambda: mm.morph(pair.source, pair.target, modes_fraction=fraction, steps=steps,
                                        dt=dt, k=k, damping=damping, tol=tol, element=element))
    if isinstance(out, mm.ModalMorphError):
        return
    gap = np.linalg.norm(out.frames[-1] - out.targets, axis=1).max()
    size = turn_free_diagonal(frame_of(pair.target.points), 2)
    if out.metrics["converged"]:
        assert gap <= tol * size * (1 + 1e-9), (gap / size, tol)


def test_a_morph_stopped_early_is_not_converged():
    r = mm.morph(CONTOUR.source, CONTOUR.target, steps=2)
    gap = np.linalg.norm(r.frames[-1] - r.targets, axis=1).max()
    assert gap > 1e-3 * np.linalg.norm(np.ptp(CONTOUR.target.points, axis=0))
    assert not r.metrics["converged"]


def _quad_grid(n, bulge):
    x, y = np.meshgrid(np.linspace(-1, 1, n), np.linspace(-1, 1, n), indexing="ij")
    pts = np.column_stack([x.ravel(), y.ravel(), (bulge * (x ** 2 + y ** 2)).ravel()])
    quads = tuple(np.array([i * n + j, (i + 1) * n + j, (i + 1) * n + j + 1, i * n + j + 1])
                  for i in range(n - 1) for j in range(n - 1))
    return mm.Shape(pts, polys=quads)


def test_axial_quad_mesh_names_the_mechanism_without_warnings():
    out = _api_outcome(lambda: mm.morph(_quad_grid(6, 0.3), _quad_grid(6, 0.5), element="axial"))
    assert isinstance(out, mm.ModalMorphError)
    assert "mechanism" in str(out) and "eigenvalue is zero" in str(out) and "sclaroff" in str(out)


def _voxel_block(size):
    """The boundary of a size^3 block of unit voxels, each face square split into two triangles
    (``bench/bench_voxel_pose.py``'s voxel surface of a full mask): a closed surface; from size 4
    on, a face's middle vertices have all their bars (mesh edges and hinge bars) in the face's
    plane."""
    from bench_voxel_pose import voxel_surface
    block = voxel_surface(np.ones((size, size, size), dtype=bool))
    n = size + 1
    assert block.n == n ** 3 - (n - 2) ** 3
    return block


def test_axial_surface_of_two_parts_is_named_a_mechanism_of_disconnected_parts():
    """Two closed surfaces in one polydata (an inner and an outer wall): bars along each one's
    edges leave the two free to move against each other.  The error says so and names the fixes,
    instead of suggesting quads or flat patches; Sclaroff's element, which couples every node,
    morphs the pair."""
    from test_folds import _ellipsoid

    def nested(n1, n2, scale):
        inner, outer = _ellipsoid(n1, (2 / 3, 16 / 30, 1.0)), _ellipsoid(n2, (1.0, 25 / 30, 4 / 3))
        tris = np.vstack([inner.triangles(), outer.triangles() + n1])
        return mm.Shape(np.vstack([inner.points, outer.points]) * scale, polys=tuple(tris))

    S, T = nested(150, 200, 1.0), nested(140, 180, 0.9)
    out = _api_outcome(lambda: mm.match(S, T, element="axial"))
    assert isinstance(out, mm.ModalMorphError)
    assert "2 disconnected parts" in str(out) and "Connectivity" in str(out) and "sclaroff" in str(out)
    m = mm.morph(S, T, element="sclaroff")
    assert np.mean(m.match.target_index[:150] < 140) > 0.95 and np.all(m.match.target_index[150:] >= 140)


def test_axial_voxel_surface_names_its_flat_patches_and_the_fixes():
    """Bars on a triangulated voxel-face surface: a vertex inside a flat face has all its bars in
    one plane, so moving it off the plane costs no strain energy to first order.  The message
    names flat patches and smoothing, not only quads (the mesh is already triangles).  On a
    6^3 block the matching's 38 lowest modes are all mechanisms, their eigenvalues rounding of
    zero (-2e-9 to -6e-10): judged against the largest of those, one looked like a negative-energy
    mode and the error blamed near-duplicate points; the model's own scale (a diagonal Rayleigh
    quotient, 2.6e6) shows them as zero."""
    for size in (4, 6):
        out = _api_outcome(lambda: mm.match(_voxel_block(size), _voxel_block(size), element="axial"))
        assert isinstance(out, mm.ModalMorphError)
        assert "mechanism" in str(out) and "flat patches" in str(out) and "Smooth" in str(out) \
            and "sclaroff" in str(out), (size, out)
    fixed = _api_outcome(lambda: mm.match(_voxel_block(4), _voxel_block(4), element="sclaroff"))
    assert not isinstance(fixed, mm.ModalMorphError), fixed


def test_the_offered_fix_for_the_mechanism_works():
    out = _api_outcome(lambda: mm.morph(_quad_grid(6, 0.3), _quad_grid(6, 0.5), element="sclaroff"))
    assert not isinstance(out, mm.ModalMorphError), out
    assert out.metrics["converged"]
