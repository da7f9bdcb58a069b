"""Bad input gets a clear ModalMorphError naming the problem (and the fix), never a crash."""
import numpy as np
import pytest

import modalmorph as mm
from modalmorph import pipeline
from modalmorph.errors import ModalMorphError
from modalmorph.shape import Shape, as_shape

GOOD = np.column_stack([np.cos(np.linspace(0, 6, 20)), np.sin(np.linspace(0, 6, 20)) * 0.7])


@pytest.mark.parametrize("bad, message", [
    (np.zeros((0, 2)), "empty"),
    (np.array([[1.0, 2.0]]), "1 point"),
    (np.vstack([GOOD, [[np.nan, 0.0]]]), "NaN"),
    (np.vstack([GOOD, GOOD[3:4]]), "coincide"),
    (np.column_stack([np.arange(10.0), 2 * np.arange(10.0)]), "one line"),
    (np.column_stack([GOOD, GOOD.sum(axis=1)]), "one plane"),
    (np.ones((5, 4)), r"\(n, 2\) or \(n, 3\)"),
    ([["a", "b"]], "numeric"),
])
def test_bad_shapes(bad, message):
    with pytest.raises(ModalMorphError, match=message):
        # A planar 3D source needs a target in its plane (then the pair is matched in it,
        # tests/test_plane.py): here one on another plane.
        mm.match(bad, np.column_stack([GOOD, -GOOD.sum(axis=1)]) if message == "one plane" else GOOD)


def test_two_d_and_three_d_mixed():
    surface = np.random.default_rng(1).normal(size=(30, 3))
    with pytest.raises(ModalMorphError, match="2D and the target 3D"):
        mm.morph(GOOD, surface)


@pytest.mark.parametrize("option, value, message", [
    ("k", -1.0, "k must"), ("dt", 0.0, "dt must"), ("steps", 0, "steps must"),
    ("modes_fraction", 2.0, "modes_fraction"), ("nu", 0.5, "Poisson"), ("E", -3.0, "Young"),
    ("element", "tetra", "element must"), ("damping", (0.1,), "two critical-damping"),
    ("sigma", float("inf"), "sigma must"), ("material", "steel", "material must be one of"),
    ("match_modes", 0, "match_modes"), ("tol", 1.5, "tol must"), ("bogus", 1, "unknown option"),
    ("mass", "lumped", "applies to the axial element only"),
])
def test_absurd_parameters(option, value, message):
    with pytest.raises(ModalMorphError, match=message):
        mm.morph(GOOD, GOOD, **{option: value})


def test_cell_index_out_of_range():
    with pytest.raises(ModalMorphError, match="refers to point"):
        mm.match(Shape(GOOD, lines=(np.array([0, 1, 99]),)), GOOD)


def test_too_large_for_the_dense_sclaroff_model(monkeypatch):
    monkeypatch.setattr(pipeline, "DENSE_SCLAROFF_DOF_LIMIT", 30)
    with pytest.raises(ModalMorphError, match="degrees of freedom.*element='axial'"):
        mm.match(GOOD, GOOD)


def test_errors_are_value_errors():
    assert issubclass(ModalMorphError, ValueError)


def test_merge_duplicates_repairs_duplicated_points():
    pts, index = mm.merge_duplicates(np.vstack([GOOD, GOOD[:2]]))
    assert len(pts) == len(GOOD) and index[-2:].tolist() == [0, 1]
    mm.match(pts, GOOD)


def _cells_one_by_one(cells, n, what="polys", name="s"):
    """Reference cell validation: one cell at a time, in order."""
    out = []
    for c in (list(cells) if isinstance(cells, np.ndarray) and cells.ndim == 2 else cells):
        c = np.asarray(c)
        if c.size == 0:
            continue
        if not np.issubdtype(c.dtype, np.integer):
            raise ModalMorphError(f"{name}: {what} must hold integer point indices")
        if c.min() < 0 or c.max() >= n:
            index = int(c.min()) if c.min() < 0 else int(c.max())
            raise ModalMorphError(f"{name}: a {what[:-1]} refers to point {index}, "
                                  f"but the shape has {n} points (indices 0 to {n - 1})")
        out.append(c.astype(np.int64))
    return tuple(out)


_TRIS = np.random.default_rng(3).integers(0, 20, size=(40, 3))
_MIXED = [np.arange(k % 4 + 1) + k % 7 for k in range(30)]


@pytest.mark.parametrize("cells", [
    _TRIS, _TRIS.astype(np.uint16), tuple(_TRIS), [t.tolist() for t in _TRIS], _MIXED,
    [_TRIS[0].astype(np.int32), [], _TRIS[1].astype(np.uint64), np.array([], dtype=float)],
    np.zeros((0, 3), dtype=int), np.zeros((4, 0)), [],
    _TRIS.astype(float), _TRIS > 3, [_TRIS[0], np.array([0.5, 1.0]), np.array([1, 20])],
    np.vstack([_TRIS, [[1, 2, 20]], [[-1, 2, 3]]]), [_TRIS[0], np.array([1, 20]), np.array([0.5])],
    [np.array([0, -3, 2]), np.array([1, 99])],
], ids=["2d", "2d-uint16", "tuple", "lists", "mixed-sizes", "mixed-dtypes-empties", "no-rows",
        "no-columns", "none", "2d-float", "2d-bool", "float-then-range", "2d-range",
        "range-then-float", "negative"])
def test_cells_checked_at_once_as_one_by_one(cells):
    try:
        expected = _cells_one_by_one(cells, 20)
    except ModalMorphError as exc:
        with pytest.raises(ModalMorphError) as got:
            as_shape(np.random.default_rng(0).normal(size=(20, 3)), name="s", polys=cells)
        assert str(got.value) == str(exc)
        return
    got = as_shape(np.random.default_rng(0).normal(size=(20, 3)), name="s", polys=cells).polys
    assert len(got) == len(expected)
    assert all(g.dtype == np.int64 and np.array_equal(g, e) for g, e in zip(got, expected))
