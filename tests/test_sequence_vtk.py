"""ModalSequenceFilter in plain (pip) VTK: a temporal polydata input in, the sequence out."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("vtkmodules")

from vtkmodules.util.vtkAlgorithm import VTKPythonAlgorithmBase  # noqa: E402
from vtkmodules.vtkCommonCore import vtkCommand  # noqa: E402
from vtkmodules.vtkCommonDataModel import vtkDataObject, vtkPolyData  # noqa: E402
from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as SDDP  # noqa: E402

import modalmorph  # noqa: E402
from modalmorph import synthetic  # noqa: E402
from modalmorph.errors import ModalMorphWarning  # noqa: E402
from modalmorph.frontends.filters import ModalSequenceFilter  # noqa: E402
from modalmorph.io.vtkio import polydata_from_shape, polydata_points  # noqa: E402


class Phases(VTKPythonAlgorithmBase):
    """A temporal source: one polydata per time step (like a .pvd reader)."""

    def __init__(self, shapes, times):
        super().__init__(nInputPorts=0, nOutputPorts=1, outputType="vtkPolyData")
        self.pds, self.times = [polydata_from_shape(s) for s in shapes], list(times)

    def RequestInformation(self, request, in_info, out_info):
        info = out_info.GetInformationObject(0)
        info.Set(SDDP.TIME_STEPS(), self.times, len(self.times))
        info.Set(SDDP.TIME_RANGE(), [self.times[0], self.times[-1]], 2)
        return 1

    def RequestData(self, request, in_info, out_info):
        info = out_info.GetInformationObject(0)
        t = info.Get(SDDP.UPDATE_TIME_STEP()) if info.Has(SDDP.UPDATE_TIME_STEP()) else self.times[0]
        i = int(np.argmin(np.abs(np.array(self.times) - t)))
        vtkPolyData.GetData(out_info, 0).ShallowCopy(self.pds[i])
        return 1


@pytest.fixture(scope="module")
def phases():
    a, b = synthetic.contour_pair(40, 36, seed=1), synthetic.contour_pair(40, 30, seed=4, angle_deg=5.0)
    return [a.source, a.target, b.target]


def _sequence_filter(phases, **props):
    source = Phases(phases, [0.0, 0.3, 0.9])                  # phase times need not be the keyframe times
    alg = ModalSequenceFilter()
    alg.SetInputConnection(source.GetOutputPort())
    for name, value in props.items():
        getattr(alg, f"Set{name}")(value)
    return alg


def _frame(alg, t):
    alg.UpdateTimeStep(t)
    out = vtkPolyData()
    out.DeepCopy(alg.GetOutputDataObject(0))
    return out


def test_time_steps_and_frames_are_the_sequence(phases):
    alg = _sequence_filter(phases, Periodic=1, FramesPerSegment=4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModalMorphWarning)
        expected = modalmorph.sequence(phases, periodic=True, frames_per_segment=4)
        alg.UpdateInformation()
    steps = alg.GetOutputInformation(0).Get(SDDP.TIME_STEPS())
    np.testing.assert_allclose(steps, expected.times)
    assert len(steps) == 13 and set(expected.keyframe_times) <= set(steps)
    for i in (0, 5, 8, 12):
        frame = _frame(alg, expected.times[i])
        np.testing.assert_allclose(polydata_points(frame)[:, :2], expected.frames[i], atol=1e-9)
        assert frame.GetNumberOfPoints() == phases[0].n and frame.GetNumberOfLines() == 1
        assert frame.GetInformation().Get(vtkDataObject.DATA_TIME_STEP()) == expected.times[i]
    fd = _frame(alg, 2.0).GetFieldData()
    assert fd.GetArray("Keyframe").GetValue(0) == 2 and fd.GetArray("Segment").GetValue(0) == 1
    assert alg.GetSolveCount() == 1                             # times re-sample the cached solve
    alg.SetPeriodic(0)
    alg.UpdateInformation()
    assert len(alg.GetOutputInformation(0).Get(SDDP.TIME_STEPS())) == 9 and alg.GetSolveCount() == 2


def test_an_input_without_time_steps_is_reported(phases):
    from vtkmodules.util import vtkConstants
    from vtkmodules.util.misc import calldata_type
    from vtkmodules.vtkFiltersSources import vtkSphereSource
    alg = ModalSequenceFilter()
    sphere = vtkSphereSource()
    alg.SetInputConnection(sphere.GetOutputPort())
    messages = []

    @calldata_type(vtkConstants.VTK_STRING)
    def collect(obj, event, message):
        messages.append(message)

    alg.AddObserver(vtkCommand.ErrorEvent, collect)
    alg.Update()
    assert alg.GetOutputDataObject(0).GetNumberOfPoints() == 0
    assert any("fewer than 2 time steps" in m for m in messages), messages
