"""VTK algorithms for plain VTK and ParaView: :class:`ModalMatchFilter` and :class:`LagrangeMorphFilter`.

Both take two vtkPolyData inputs, port 0 ``Source`` and port 1 ``Target``. Every engine option is a
``Set<Name>`` / ``Get<Name>`` pair (see :data:`PROPERTIES`); the ServerManager XML in ``xml/``
calls the same methods. These classes only translate between VTK and arrays and call
:func:`modalmorph.match` / :func:`modalmorph.morph`: bad input is reported as one VTK error (the
output window, or the algorithm's ``ErrorEvent`` observers) and leaves the outputs empty; no
exception escapes a pipeline request.

Example
-------
>>> morph = LagrangeMorphFilter()
>>> morph.SetInputConnection(0, source_reader.GetOutputPort())
>>> morph.SetInputConnection(1, target_reader.GetOutputPort())
>>> morph.SetSteps(50)
>>> morph.UpdateTimeStep(2.0)        # the shape at time 2 (model time units)
>>> frame = morph.GetOutput()
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Optional

import numpy as np
from vtkmodules.util.vtkAlgorithm import VTKPythonAlgorithmBase
from vtkmodules.vtkCommonCore import vtkCommand, vtkOutputWindow
from vtkmodules.vtkCommonDataModel import vtkDataObject, vtkPolyData
from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline

from ..pipeline import Morpher
from ..errors import ModalMorphError
from ..cells import CellLocator
from ..options import DEFAULTS, STAGE_OPTIONS
from ..results import Match, Morph
from ..shape import Shape
from ..io.vtkio import (add_point_array, morph_frame, points_like, polydata_from_shape, polydata_points,
                        sequence_frame, shape_from_polydata)

_SDDP = vtkStreamingDemandDrivenPipeline


@dataclass(frozen=True)
class Property:
    """How one engine option appears as a filter property.

    Attributes
    ----------
    option : str
        The engine's keyword (a name in :data:`modalmorph.options.OPTION_NAMES`).
    name : str
        The property name: the VTK methods are ``Set<name>`` and ``Get<name>``, and the
        ServerManager XML property has this name.
    kind : type
        ``str``, ``int`` or ``float``: the type of each element of the value.
    auto : object
        The property value that stands for the engine's ``None`` (automatic or from the material
        preset); ``None`` when the option has no such value.
    size : int
        Number of elements (2 for ``damping``, else 1).
    """

    option: str
    name: str
    kind: type
    auto: Any = None
    size: int = 1

    @property
    def default(self) -> Any:
        """The property value equivalent to the engine's default (``DEFAULTS``)."""
        value = getattr(DEFAULTS, self.option)
        return self.auto if value is None else value

    def to_option(self, value: Any) -> Any:
        """The engine's value for a property value (``auto`` becomes ``None``)."""
        if self.auto is not None and value == self.auto:
            return None
        if self.size > 1:
            return tuple(self._element(v) for v in value)
        return self._element(value)

    def _element(self, value: Any) -> Any:
        if self.kind is int:
            if float(value) != int(value):
                raise ModalMorphError(f"{self.name} must be a whole number, got {value!r}")
            return int(value)
        return self.kind(value)


#: Every engine option as a property, in the order of :class:`modalmorph.Options`.
PROPERTIES = (
    Property("element", "Element", str),
    Property("sigma", "Sigma", float, auto=0.0),
    Property("sigma_factor", "SigmaFactor", float),
    Property("material", "Material", str),
    Property("E", "YoungsModulus", float, auto=0.0),
    Property("nu", "PoissonsRatio", float, auto=-1.0),
    Property("rho", "Density", float, auto=0.0),
    Property("mass", "Mass", str),
    Property("match_modes", "MatchModes", int, auto=0),
    Property("assignment", "Assignment", str),
    Property("max_affinity", "MaxAffinity", float),
    Property("radius", "Radius", float, auto=0.0),
    Property("refine", "Refine", str),
    Property("min_confidence", "MinConfidence", float),
    Property("modes_fraction", "ModesFraction", float),
    Property("damping", "Damping", float, size=2),
    Property("k", "LoadStiffness", float),
    Property("cx", "InitialDisplacement", float),
    Property("cv", "InitialVelocity", float),
    Property("dt", "TimeStep", float),
    Property("steps", "Steps", int),
    Property("frames", "Frames", int),
    Property("tol", "Tolerance", float),
    Property("dim", "Dimension", int, auto=0),
    Property("scale", "Scale", str),
    Property("nodes", "Nodes", int, auto=0),
)

#: The options that matter to matching alone (the match filter's properties).
MATCH_OPTIONS = STAGE_OPTIONS["model"] + STAGE_OPTIONS["matching"] + STAGE_OPTIONS["confidence"]


def _accessors(prop: Property) -> tuple[Callable, Callable]:
    """The ``Set<name>`` and ``Get<name>`` methods of one property."""

    def setter(self, *values) -> None:
        value = tuple(values) if prop.size > 1 else values[0]
        if self._values[prop.name] != value:
            self._values[prop.name] = value
            self.Modified()

    def getter(self) -> Any:
        return self._values[prop.name]

    setter.__doc__ = f"Set the {prop.option!r} option (see modalmorph.Options)."
    getter.__doc__ = f"The {prop.option!r} option as a property value."
    return setter, getter


class _ShapePairFilter(VTKPythonAlgorithmBase):
    """Two vtkPolyData inputs (``Source``, ``Target``), options as properties, errors reported."""

    properties: tuple = ()

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        for prop in cls.properties:
            setter, getter = _accessors(prop)
            setattr(cls, f"Set{prop.name}", setter)
            setattr(cls, f"Get{prop.name}", getter)

    def __init__(self, n_outputs: int, n_inputs: int = 2) -> None:
        super().__init__(nInputPorts=n_inputs, inputType="vtkPolyData", nOutputPorts=n_outputs,
                         outputType="vtkPolyData")
        self._values = {p.name: p.default for p in self.properties}

    def options(self) -> dict:
        """The engine keyword arguments the current property values stand for."""
        return {p.option: p.to_option(self._values[p.name]) for p in self.properties}

    def _inputs(self) -> tuple[vtkPolyData, vtkPolyData]:
        return self.GetInputDataObject(0, 0), self.GetInputDataObject(1, 0)

    def _shapes(self, source_pd: vtkPolyData, target_pd: vtkPolyData,
                dim: Optional[int]) -> tuple[Shape, Shape]:
        return (shape_from_polydata(source_pd, dim=dim, name="Source"),
                shape_from_polydata(target_pd, dim=dim, name="Target"))

    def _progress(self, fraction: float, message: str) -> None:
        self.SetProgressText(message)
        self.UpdateProgress(fraction)

    def _report(self, exc: Exception) -> None:
        """Report an exception like vtkErrorMacro: to ErrorEvent observers, else the output window."""
        message = str(exc) if isinstance(exc, ModalMorphError) else f"{type(exc).__name__}: {exc}"
        text = f"{type(self).__name__}: {message}"
        if self.HasObserver(vtkCommand.ErrorEvent):
            self.InvokeEvent(vtkCommand.ErrorEvent, text)
        else:
            vtkOutputWindow.GetInstance().DisplayErrorText(f"ERROR: {text}\n")

    def _fail(self, exc: Exception, out_info) -> int:
        """Report ``exc`` (one message) and empty every output.

        The request is answered as done (1): a failure status makes the executive print a second,
        ten-line error of its own (the request's whole vtkInformation), and the empty output
        already tells downstream filters there is nothing to show.
        """
        self._report(exc)
        for port in range(self.GetNumberOfOutputPorts()):
            vtkPolyData.GetData(out_info, port).Initialize()
        return 1


class ModalMatchFilter(_ShapePairFilter):
    """Modal correspondences from the source's nodes to the target's.

    Output 0 is the source with point arrays ``MatchedTarget`` (index of the matched target point,
    -1 when unmatched), ``MatchAffinity`` (dimensionless, 0 is a perfect match),
    ``MatchedPosition`` (the corresponding point on the target, which can lie between its
    vertices) and ``MatchConfidence`` (0-1). Output 1 holds
    one line per matched pair, from the source point to its target point, with the pair's
    ``MatchAffinity`` on both ends.
    """

    properties = tuple(p for p in PROPERTIES if p.option in MATCH_OPTIONS)

    def __init__(self) -> None:
        super().__init__(n_outputs=2)
        self._morpher = Morpher()                      # models reused while only matching options change

    def RequestData(self, request, in_info, out_info) -> int:
        """Match the inputs and fill both outputs."""
        try:
            source_pd, target_pd = self._inputs()
            options = self.options()
            source, target = self._shapes(source_pd, target_pd, options["dim"])
            result = self._morpher.match(source, target, progress=self._progress, **options)
        except Exception as exc:  # noqa: BLE001 -- nothing may escape into ParaView
            return self._fail(exc, out_info)
        matched = vtkPolyData.GetData(out_info, 0)
        matched.ShallowCopy(source_pd)
        add_point_array(matched, "MatchedTarget", result.target_index)
        add_point_array(matched, "MatchAffinity", result.affinity)
        add_point_array(matched, "MatchedPosition", points_like(source_pd, result.positions))
        add_point_array(matched, "MatchConfidence", result.confidence)
        vtkPolyData.GetData(out_info, 1).ShallowCopy(match_lines(source_pd, target_pd, result))
        self._progress(1.0, "matched")
        return 1


def match_lines(source_pd: vtkPolyData, target_pd: vtkPolyData, result: Match) -> vtkPolyData:
    """One line cell per matched pair (source point to target point), ``MatchAffinity`` on both ends."""
    pairs = result.pairs
    m = len(pairs)
    points = np.vstack([polydata_points(source_pd)[pairs[:, 0]], polydata_points(target_pd)[pairs[:, 1]]])
    lines = tuple(np.array([i, i + m]) for i in range(m))
    out = polydata_from_shape(Shape(points=points, lines=lines))
    add_point_array(out, "MatchAffinity", np.tile(result.affinity[pairs[:, 0]], 2))
    return out


class _TemporalFilter(_ShapePairFilter):
    """A filter whose output is temporal: its time steps are those of a cached solve.

    Subclasses give :meth:`_key` (what the solve depends on), :meth:`_compute` (the solve) and
    :meth:`_frame` (the output at one time of it).  The solve is redone only when the key changes;
    an error is kept with the key and reported by ``RequestData`` (an empty output, one message).
    """

    def __init__(self, n_inputs: int) -> None:
        super().__init__(n_outputs=1, n_inputs=n_inputs)
        self._cache_key: Optional[tuple] = None
        self._solution: Any = None
        self.solve_count = 0

    def GetSolveCount(self) -> int:
        """How many times the output has been solved (not taken from the cache)."""
        return self.solve_count

    def _update_inputs(self) -> None:
        """Bring the inputs up to date before the key is read (nothing by default)."""

    def _solve(self):
        """The solution for the current inputs and properties, computed once per change of either."""
        key = self._key()
        if key != self._cache_key:
            self._cache_key = key
            self.solve_count += 1
            try:
                self._solution = self._compute()
            except Exception as exc:  # noqa: BLE001 -- kept, reported by RequestData
                self._solution = exc
        if isinstance(self._solution, Exception):
            raise self._solution
        return self._solution

    def RequestInformation(self, request, in_info, out_info) -> int:
        """Solve (the time steps depend on the solution) and publish TIME_STEPS and TIME_RANGE."""
        info = out_info.GetInformationObject(0)
        info.Remove(_SDDP.TIME_STEPS())
        info.Remove(_SDDP.TIME_RANGE())
        try:
            self._update_inputs()
            times = [float(t) for t in self._solve().times]
        except Exception:  # noqa: BLE001 -- RequestData reports it and empties the output
            return 1
        info.Set(_SDDP.TIME_STEPS(), times, len(times))
        info.Set(_SDDP.TIME_RANGE(), [times[0], times[-1]], 2)
        return 1

    def RequestUpdateExtent(self, request, in_info, out_info) -> int:
        """Ask the inputs for their data without this filter's time: the output's time is its own."""
        for port in range(self.GetNumberOfInputPorts()):
            info = in_info[port].GetInformationObject(0)
            if info is not None:
                info.Remove(_SDDP.UPDATE_TIME_STEP())
        return 1

    def RequestData(self, request, in_info, out_info) -> int:
        """The output at the requested time, with its arrays and metrics."""
        try:
            solution = self._solve()
            time = _requested_time(out_info.GetInformationObject(0), solution.times)
            frame = self._frame(solution, time)
        except Exception as exc:  # noqa: BLE001 -- nothing may escape into ParaView
            return self._fail(exc, out_info)
        output = vtkPolyData.GetData(out_info, 0)
        output.ShallowCopy(frame)
        output.GetInformation().Set(vtkDataObject.DATA_TIME_STEP(), time)
        return 1


class LagrangeMorphFilter(_TemporalFilter):
    """Transitional shapes from the source to the target, as a temporal output.

    The output's time steps are the engine's frame times (model time units); the shape at a
    requested time is clamped to that range and interpolated linearly between frames; its point
    and field data are those of the CLI's frames (:func:`modalmorph.io.vtkio.morph_frame`). The solve
    is cached on the inputs' modification times and the properties, so a new time only re-samples
    it.
    """

    properties = PROPERTIES

    def __init__(self) -> None:
        super().__init__(n_inputs=2)
        self._target: tuple = ()                        # target Shape and its CellLocator
        self._morpher = Morpher()                       # stages reused while later options change

    def _update_inputs(self) -> None:
        for port in (0, 1):
            connection = self.GetInputConnection(port, 0)
            connection.GetProducer().Update(connection.GetIndex())

    def _key(self) -> tuple:
        source_pd, target_pd = self._inputs()
        return (source_pd.GetMTime(), target_pd.GetMTime(), tuple(sorted(self._values.items())))

    def _compute(self) -> Morph:
        source_pd, target_pd = self._inputs()
        options = self.options()
        source, target = self._shapes(source_pd, target_pd, options["dim"])
        solution = self._morpher.morph(source, target, progress=self._progress, **options)
        self._target = (target, CellLocator(target))
        return solution

    def _frame(self, solution: Morph, time: float) -> vtkPolyData:
        return morph_frame(self.GetInputDataObject(0, 0), solution, time, *self._target)


class ModalSequenceFilter(_TemporalFilter):
    """One morph through the time steps of a temporal polydata input (one shape per phase, e.g. a
    .pvd or a file series of segmented surfaces), on the first step's mesh throughout.

    Keyframe i is the input's i-th time step; the output's time steps are the sequence's frame
    times (keyframe i at time i, see :func:`modalmorph.sequence`), and its frames are those of
    ``modalmorph sequence`` (:func:`modalmorph.io.vtkio.sequence_frame`: the morph filter's
    arrays, plus field data ``Segment`` and ``Keyframe``).  ``Periodic`` adds the return to the
    first keyframe; ``FramesPerSegment`` (0: the engine's ``frames`` less one) sets the frames
    each segment adds.  The solve is cached on the input and the properties.
    """

    properties = PROPERTIES

    def __init__(self) -> None:
        super().__init__(n_inputs=1)
        self._periodic, self._frames_per_segment = 0, 0
        self._first: Optional[vtkPolyData] = None
        self._locators: dict = {}

    def SetPeriodic(self, value: int) -> None:
        """Return from the last keyframe to the first (1) or not (0)."""
        if int(value) != self._periodic:
            self._periodic = int(value)
            self.Modified()

    def GetPeriodic(self) -> int:
        """Whether the sequence returns to the first keyframe."""
        return self._periodic

    def SetFramesPerSegment(self, value: int) -> None:
        """Frames each segment adds; 0 = the engine's ``frames`` option less one."""
        if int(value) != self._frames_per_segment:
            self._frames_per_segment = int(value)
            self.Modified()

    def GetFramesPerSegment(self) -> int:
        """Frames each segment adds (0: the engine's default)."""
        return self._frames_per_segment

    def _keyframes(self) -> list:
        """Deep copies of the input at each of its time steps."""
        connection = self.GetInputConnection(0, 0)
        producer, port = connection.GetProducer(), connection.GetIndex()
        producer.UpdateInformation()
        info = producer.GetOutputInformation(port)
        steps = list(info.Get(_SDDP.TIME_STEPS()) or ()) if info.Has(_SDDP.TIME_STEPS()) else []
        if len(steps) < 2:
            raise ModalMorphError("Input has fewer than 2 time steps; give a temporal source with one "
                                  "shape per phase (a .pvd collection or a file series)")
        out = []
        for t in steps:
            producer.UpdateTimeStep(t)
            pd = vtkPolyData()
            pd.DeepCopy(producer.GetOutputDataObject(port))
            out.append((t, pd))
        return out

    def _key(self) -> tuple:
        producer = self.GetInputConnection(0, 0).GetProducer()
        return (producer.GetMTime(), self._periodic, self._frames_per_segment,
                tuple(sorted(self._values.items())))

    def _compute(self):
        from ..sequence import sequence
        options = self.options()
        if self._frames_per_segment:                    # it replaces the Frames property
            options.pop("frames", None)
        keys = self._keyframes()
        shapes = [shape_from_polydata(pd, dim=options["dim"], name=f"Input at time {t:g}")
                  for t, pd in keys]
        solution = sequence(shapes, periodic=bool(self._periodic),
                            frames_per_segment=self._frames_per_segment or None,
                            progress=self._progress, **options)
        self._first, self._locators = keys[0][1], {}
        return solution

    def _frame(self, solution, time: float) -> vtkPolyData:
        return sequence_frame(self._first, solution, time, self._locators)


def _requested_time(info, times: np.ndarray) -> float:
    """The downstream's UPDATE_TIME_STEP clamped to the frame times (the first frame if none)."""
    if not info.Has(_SDDP.UPDATE_TIME_STEP()):
        return float(times[0])
    return float(np.clip(info.Get(_SDDP.UPDATE_TIME_STEP()), times[0], times[-1]))
