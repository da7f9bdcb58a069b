"""Bad input gets a clear ModalMorphError naming the problem (and the fix), never a crash."""
import numpy as np
import pytest

import modalmorph as mm
from modalmorph import pipeline
from modalmorph.errors import ModalMorphError
from modalmorph.shape import Shape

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
        mm.match(bad, bad if message == "one plane" else GOOD)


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
