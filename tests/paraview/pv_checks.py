"""Checks of the ModalMorph plugin inside ParaView, run by tests/test_paraview.py.

    pvpython tests/paraview/pv_checks.py --plugin PLUGIN --work DIR [--checks a,b,...]

PLUGIN is build/plugin/.../ModalMorph.so (the package comes embedded) or xml/ModalMorph.xml (the
package must be importable). Each check runs in this one session, in the order given; the last
line printed is a JSON object {check: null when it passed, else the error}. The session going on
after a failing check is part of what is tested.
"""
from __future__ import annotations

import argparse
import json
import sys
import traceback
from pathlib import Path

import numpy as np
from paraview import servermanager
import paraview.simple as simple
from paraview.simple import GetAnimationScene, GetTimeKeeper, LoadPlugin, XMLPolyDataReader

CHECKS = ("loading", "time_steps", "frames", "frame_count", "cache", "match", "bad_input", "sequence",
          "oblique", "render", "sequence_render")


def shapes(work: Path) -> dict:
    """Write the test shapes as .vtp files (a contour pair and three bad targets); their paths."""
    from modalmorph.shape import Shape
    from modalmorph.synthetic import contour_pair
    from modalmorph.io.vtkio import polydata_from_shape, write_polydata
    from vtkmodules.vtkCommonDataModel import vtkPolyData

    pair = contour_pair(40, 36)
    nan = pair.target.points.copy()
    nan[5, 1] = np.nan
    # The pair on an oblique plane in world coordinates (turned 30 degrees about x, then 20 about
    # y, and moved), as a contour drawn on an oblique view is written.
    a, b = np.radians(30.0), np.radians(20.0)
    turn = (np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
            @ np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]]))

    def oblique(shape):
        return Shape(np.column_stack([shape.points, np.zeros(shape.n)]) @ turn.T + [5.0, -3.0, 40.0],
                     lines=shape.lines)

    data = {"source": polydata_from_shape(pair.source), "target": polydata_from_shape(pair.target),
            "empty": vtkPolyData(), "nan": polydata_from_shape(Shape(nan, lines=pair.target.lines)),
            "one_point": polydata_from_shape(Shape(pair.target.points[:1])),
            "oblique_source": polydata_from_shape(oblique(pair.source)),
            "oblique_target": polydata_from_shape(oblique(pair.target))}
    paths = {}
    for name, pd in data.items():
        paths[name] = work / f"{name}.vtp"
        write_polydata(pd, paths[name])
    return paths


class Session:
    """The pipeline the checks share: two readers and both filters."""

    def __init__(self, paths: dict, filters: dict):
        import modalmorph
        from modalmorph.io.vtkio import read_polydata, shape_from_polydata

        self.paths = paths
        self.source = XMLPolyDataReader(FileName=[str(paths["source"])])
        self.target = XMLPolyDataReader(FileName=[str(paths["target"])])
        self.match = filters["ModalMatchFilter"](Source=self.source, Target=self.target)
        self.morph = filters["LagrangeMorphFilter"](Source=self.source, Target=self.target)
        shape = {k: shape_from_polydata(read_polydata(paths[k])) for k in ("source", "target")}
        self.expected = modalmorph.morph(shape["source"], shape["target"])
        self.expected_match = modalmorph.match(shape["source"], shape["target"])

    def frame(self, time: float):
        """The morph's output at ``time``, fetched to this process."""
        self.morph.UpdatePipeline(time)
        return servermanager.Fetch(self.morph)


def _points(pd) -> np.ndarray:
    from modalmorph.io.vtkio import polydata_points
    return polydata_points(pd)


def _field(pd, name: str) -> float:
    return pd.GetFieldData().GetArray(name).GetValue(0)


def check_loading(s: Session) -> None:
    """Both filters exist, with inputs Source (port 0) and Target (port 1)."""
    import modalmorph.frontends.filters as filters
    for proxy in (s.match, s.morph):
        inputs = [(name, proxy.SMProxy.GetProperty(name)) for name in ("Source", "Target")]
        for port, (name, prop) in enumerate(inputs):
            assert prop is not None and prop.IsA("vtkSMInputProperty"), name
            assert prop.GetPortIndex() == port, (name, prop.GetPortIndex())
    assert isinstance(s.morph.GetClientSideObject(), filters.LagrangeMorphFilter)
    assert isinstance(s.match.GetClientSideObject(), filters.ModalMatchFilter)
    assert s.morph.Steps == s.morph.GetClientSideObject().GetSteps()


def check_time_steps(s: Session) -> None:
    """TimestepValues, the TimeKeeper and the animation scene follow the engine's frames."""
    s.morph.UpdatePipelineInformation()
    times = s.expected.times
    np.testing.assert_allclose(s.morph.TimestepValues, times)
    np.testing.assert_allclose(GetTimeKeeper().TimestepValues, times)
    scene = GetAnimationScene()
    scene.UpdateAnimationUsingDataTimeSteps()
    assert (scene.StartTime, scene.EndTime) == (times[0], times[-1]), (scene.StartTime, scene.EndTime)


def check_frames(s: Session) -> None:
    """UpdatePipeline(t) gives the engine's shapes, interpolated between steps; the end is near."""
    e = s.expected
    for i in (0, 1, len(e.times) // 2, len(e.times) - 1):
        np.testing.assert_allclose(_points(s.frame(e.times[i]))[:, :2], e.frames[i], atol=1e-9)
    t = 0.5 * (e.times[1] + e.times[2])
    mid = _points(s.frame(t))[:, :2]
    np.testing.assert_allclose(mid, 0.5 * (e.frames[1] + e.frames[2]), atol=1e-9)
    assert not np.allclose(mid, e.frames[1]) and not np.allclose(mid, e.frames[2])
    last = s.frame(e.times[-1])
    assert _field(last, "MeanDistance") < 0.02, _field(last, "MeanDistance")
    assert _field(last, "MeanDistance") == e.metrics["mean_distance"][-1]
    displacement = last.GetPointData().GetArray("Displacement")
    assert displacement.GetNumberOfComponents() == 3
    for name in ("Displacement", "DistanceToTarget", "DistanceToGoal"):
        assert last.GetPointData().GetArray(name) is not None, name


def check_frame_count(s: Session) -> None:
    """The Frames property sets the number of time steps the TimeKeeper sees, evenly spaced."""
    assert s.morph.Frames == len(s.expected.times)
    s.morph.Frames = 12
    s.morph.UpdatePipelineInformation()
    times = np.asarray(GetTimeKeeper().TimestepValues)
    assert len(times) == 12 and len(s.morph.TimestepValues) == 12, len(times)
    np.testing.assert_allclose(np.diff(times), times[-1] / 11)
    s.morph.Frames = len(s.expected.times)
    s.morph.UpdatePipelineInformation()


def check_cache(s: Session) -> None:
    """Changing only the time does not re-solve; changing a property does."""
    alg = s.morph.GetClientSideObject()
    s.frame(s.expected.times[1])
    solves = alg.GetSolveCount()
    for t in s.expected.times[::-1]:
        s.frame(t)
    GetAnimationScene().AnimationTime = float(s.expected.times[2])
    assert alg.GetSolveCount() == solves, (alg.GetSolveCount(), solves)
    s.morph.LoadStiffness = 3.0
    s.frame(s.expected.times[1])
    assert alg.GetSolveCount() == solves + 1, (alg.GetSolveCount(), solves)
    s.morph.LoadStiffness = 2.0
    s.morph.UpdatePipeline(float(s.expected.times[1]))


def check_match(s: Session) -> None:
    """The match filter's arrays and lines are the engine's match."""
    s.match.UpdatePipeline()
    matched = servermanager.Fetch(s.match, idx=0)
    lines = servermanager.Fetch(s.match, idx=1)
    arr = matched.GetPointData().GetArray("MatchedTarget")
    got = np.array([arr.GetValue(i) for i in range(arr.GetNumberOfTuples())])
    np.testing.assert_array_equal(got, s.expected_match.target_index)
    assert lines.GetNumberOfLines() == s.expected_match.n_matched


def check_bad_input(s: Session) -> None:
    """Each bad target: no output, no time steps, the session goes on; then a good one works."""
    n = s.expected.frames.shape[1]
    for name in ("empty", "nan", "one_point"):
        s.target.FileName = [str(s.paths[name])]
        s.morph.UpdatePipeline(float(s.expected.times[1]))
        s.match.UpdatePipeline()
        assert s.morph.GetDataInformation().GetNumberOfPoints() == 0, name
        assert s.match.GetDataInformation(0).GetNumberOfPoints() == 0, name
        s.morph.UpdatePipelineInformation()
        assert len(s.morph.TimestepValues) == 0, (name, s.morph.TimestepValues)
        print(f"pv_checks: bad input {name} done", file=sys.stderr, flush=True)
    s.target.FileName = [str(s.paths["target"])]
    s.morph.UpdatePipelineInformation()
    np.testing.assert_allclose(s.morph.TimestepValues, s.expected.times)
    np.testing.assert_allclose(_points(s.frame(s.expected.times[-1]))[:, :2], s.expected.frames[-1])
    s.match.UpdatePipeline()
    assert s.match.GetDataInformation(0).GetNumberOfPoints() == n


def check_render(s: Session) -> None:
    """Source, target, match lines and a mid-morph frame in one screenshot (needs a display)."""
    view = simple.CreateRenderView(ViewSize=[640, 480])
    view.OrientationAxesVisibility = 0
    mid = float(s.expected.times[len(s.expected.times) // 2])
    view.ViewTime = mid
    for proxy, color, width in ((s.source, [0.2, 0.4, 1.0], 3), (s.target, [1.0, 0.2, 0.2], 3),
                                (s.morph, [0.1, 0.8, 0.2], 4)):
        display = simple.Show(proxy, view)
        display.AmbientColor = display.DiffuseColor = color
        display.LineWidth = width
        display.ColorArrayName = ["POINTS", ""]
    lines = simple.Show(simple.OutputPort(s.match, 1), view)
    lines.AmbientColor = lines.DiffuseColor = [0.3, 0.3, 0.3]
    view.ResetCamera()
    simple.Render(view)
    simple.SaveScreenshot(str(s.paths["source"].parent / "render.png"), view, ImageResolution=[640, 480])
    simple.Delete(view)  # before exit: a view left to the interpreter's teardown raises an X error


def _phases(work: Path):
    """Three contour phases written as a .pvd collection (times 0, 1, 2); the shapes and path."""
    from modalmorph.synthetic import contour_pair
    from modalmorph.io.vtkio import polydata_from_shape, write_pvd
    a, b = contour_pair(40, 36, seed=1), contour_pair(40, 30, seed=4, angle_deg=5.0)
    shapes = [a.source, a.target, b.target]
    path = work / "phases.pvd"
    write_pvd(path, [polydata_from_shape(x) for x in shapes], [0.0, 1.0, 2.0])
    return shapes, path


def _sequence_filter(s: Session):
    """The ModalSequenceFilter on the phases' .pvd (periodic, 4 frames per segment), and the
    engine's sequence of the same shapes."""
    if not hasattr(s, "sequence"):
        import warnings
        import modalmorph
        shapes, path = _phases(s.paths["source"].parent)
        s.phases = simple.PVDReader(FileName=str(path))
        s.sequence = globals()["ModalSequenceFilter"](Input=s.phases, Periodic=1, FramesPerSegment=4)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            s.expected_sequence = modalmorph.sequence(shapes, periodic=True, frames_per_segment=4)
    return s.sequence, s.expected_sequence


def check_sequence(s: Session) -> None:
    """A .pvd of phases in: the sequence's time steps reach the TimeKeeper; frames and keyframes
    are the engine's."""
    seq, e = _sequence_filter(s)
    seq.UpdatePipelineInformation()
    np.testing.assert_allclose(seq.TimestepValues, e.times)
    keeper = set(np.round(GetTimeKeeper().TimestepValues, 12))
    assert set(np.round(e.times, 12)) <= keeper, (sorted(keeper), e.times)
    for i in (0, 6, 8, len(e.times) - 1):
        seq.UpdatePipeline(float(e.times[i]))
        frame = servermanager.Fetch(seq)
        np.testing.assert_allclose(_points(frame)[:, :2], e.frames[i], atol=1e-9)
        keyframe = _field(frame, "Keyframe")
        assert keyframe == (list(e.keyframe_times).index(e.times[i]) if e.times[i] in e.keyframe_times
                            else -1), (i, keyframe)


def check_oblique(s: Session) -> None:
    """Contours on an oblique plane in world coordinates: the morph filter's frames are the
    engine's, in world coordinates on that plane (not refused as planar, not projected onto x, y);
    then the plain pair again."""
    import modalmorph
    from modalmorph.io.vtkio import read_polydata, shape_from_polydata
    shapes = [shape_from_polydata(read_polydata(s.paths[k])) for k in ("oblique_source", "oblique_target")]
    expected = modalmorph.morph(*shapes)
    s.source.FileName = [str(s.paths["oblique_source"])]
    s.target.FileName = [str(s.paths["oblique_target"])]
    try:
        s.morph.UpdatePipelineInformation()
        np.testing.assert_allclose(s.morph.TimestepValues, expected.times)
        for i in (1, len(expected.times) - 1):
            got = _points(s.frame(float(expected.times[i])))
            np.testing.assert_allclose(got, expected.frames[i], atol=1e-9)
        normal = np.cross(*np.asarray(expected.match.info["plane"]["axes"]))
        off = (got - np.asarray(expected.match.info["plane"]["origin"])) @ normal
        assert np.abs(off).max() < 1e-9, np.abs(off).max()
    finally:
        s.source.FileName = [str(s.paths["source"])]
        s.target.FileName = [str(s.paths["target"])]
        s.morph.UpdatePipelineInformation()


def check_sequence_render(s: Session) -> None:
    """A mid-cycle frame of the sequence with the phases in one screenshot (needs a display)."""
    seq, e = _sequence_filter(s)
    view = simple.CreateRenderView(ViewSize=[640, 480])
    view.OrientationAxesVisibility = 0
    view.ViewTime = float(e.times[len(e.times) // 2])
    for proxy, color, width in ((s.phases, [0.2, 0.4, 1.0], 2), (seq, [0.1, 0.8, 0.2], 4)):
        display = simple.Show(proxy, view)
        display.AmbientColor = display.DiffuseColor = color
        display.LineWidth = width
        display.ColorArrayName = ["POINTS", ""]
    view.ResetCamera()
    simple.Render(view)
    simple.SaveScreenshot(str(s.paths["source"].parent / "sequence.png"), view, ImageResolution=[640, 480])
    simple.Delete(view)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plugin", required=True)
    parser.add_argument("--work", required=True, type=Path)
    parser.add_argument("--checks", default=",".join(c for c in CHECKS if not c.endswith("render")))
    args = parser.parse_args()
    LoadPlugin(args.plugin, ns=globals())
    import modalmorph
    print(f"pv_checks: ParaView {simple.GetParaViewVersion()}, modalmorph from "
          f"{getattr(modalmorph, '__file__', None) or 'the plugin'}", file=sys.stderr)
    args.work.mkdir(parents=True, exist_ok=True)
    session = Session(shapes(args.work), globals())
    results = {}
    for name in args.checks.split(","):
        try:
            globals()[f"check_{name}"](session)
            results[name] = None
        except Exception:  # noqa: BLE001 -- reported to the test, the next check still runs
            results[name] = traceback.format_exc()
    results["modalmorph_origin"] = getattr(modalmorph, "__file__", None)
    print(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
