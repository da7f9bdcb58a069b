"""Fuzz of the VTK/ParaView filters: any input is either a result or one error message and empty
outputs; no exception or second (executive) message reaches the session (issue 12)."""
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

pytest.importorskip("vtkmodules")

from vtkmodules.vtkCommonCore import vtkOutputWindow, vtkStringOutputWindow  # noqa: E402
from vtkmodules.vtkCommonDataModel import vtkPolyData  # noqa: E402

from modalmorph import Shape, synthetic  # noqa: E402
from modalmorph.frontends import filters  # noqa: E402
from modalmorph.io.vtkio import polydata_from_shape  # noqa: E402

PAIR = synthetic.contour_pair(40, 36)
SOURCE = polydata_from_shape(PAIR.source)


@st.composite
def polydata(draw):
    """Points of any count and values (NaN, huge, duplicated, flat), as vertices or a polyline."""
    n = draw(st.integers(0, 40))
    if draw(st.booleans()) and n >= 8:
        pts = synthetic.contour_pair(n, 36).source.points
        pts = np.column_stack([pts, np.zeros(n)]) * draw(st.sampled_from([1.0, 1e200, 1e-200]))
    else:
        pts = np.array(draw(st.lists(st.tuples(*[st.floats(allow_nan=True, allow_infinity=True)] * 3),
                                     min_size=n, max_size=n)), dtype=float).reshape(-1, 3)
    if len(pts) == 0:
        return vtkPolyData()
    lines = (np.append(np.arange(len(pts)), 0),) if draw(st.booleans()) else ()
    return polydata_from_shape(Shape(pts, lines=lines))


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from([filters.ModalMatchFilter, filters.LagrangeMorphFilter]), polydata())
def test_any_target_is_a_result_or_one_message_and_empty_outputs(cls, target):
    window = vtkStringOutputWindow()
    previous = vtkOutputWindow.GetInstance()
    vtkOutputWindow.SetInstance(window)
    try:
        alg = cls()
        alg.SetInputDataObject(0, SOURCE)
        alg.SetInputDataObject(1, target)
        if cls is filters.LagrangeMorphFilter:
            alg.SetSteps(10)
            alg.UpdateTimeStep(1.0)
        else:
            alg.Update()
    finally:
        vtkOutputWindow.SetInstance(previous)
    text = window.GetOutput()
    errors = text.count("ERROR")
    sizes = [alg.GetOutputDataObject(p).GetNumberOfPoints() for p in range(alg.GetNumberOfOutputPorts())]
    if errors:
        assert errors == 1 and "vtkExecutive" not in text and "Traceback" not in text, text
        assert sizes == [0] * len(sizes)
    else:
        assert sizes[0] == SOURCE.GetNumberOfPoints()



@pytest.mark.parametrize("z", [(1e308, -1e308), (np.inf, np.inf), (0.0, 0.0)])
def test_a_spread_beyond_the_largest_float_is_one_error_without_a_numpy_warning(z):
    """A polydata whose coordinates spread beyond the largest float (x, and z too, from -1e308 to
    1e308) or are infinite: the adapter's one ModalMorphError, and no overflow or invalid-value
    warning from numpy before it (a ParaView session would print those).  The dimension is
    inferred from the spread before the coordinates are checked."""
    import warnings
    from modalmorph.errors import ModalMorphError
    from modalmorph.io.vtkio import shape_from_polydata
    n = PAIR.target.n
    pts = np.column_stack([PAIR.target.points, np.resize(np.array(z, dtype=float), n)])
    pts[0, 0], pts[1, 0] = -1e308, 1e308
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ModalMorphError):
            shape_from_polydata(polydata_from_shape(Shape(pts)))
