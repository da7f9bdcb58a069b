"""The Slicer module's logic against real MRML classes (slicer-core), checked against the engine."""
import os
from dataclasses import dataclass

import numpy as np
import pytest

if os.environ.get("MODALMORPH_REQUIRE_SLICER_CORE"):
    import slicer_core  # run.sh: a missing MRML is an error, not a skip
else:
    slicer_core = pytest.importorskip(
        "slicer_core", reason="needs the slicer-core package's MRML classes: run tests/slicer/run.sh")

from vtkmodules.util.numpy_support import vtk_to_numpy  # noqa: E402
from vtkmodules.vtkCommonDataModel import vtkPolyData  # noqa: E402
from vtkmodules.vtkCommonMath import vtkMatrix4x4  # noqa: E402
from vtkmodules.vtkFiltersCore import vtkStripper, vtkTriangleFilter  # noqa: E402
from vtkmodules.vtkFiltersSources import vtkSphereSource  # noqa: E402

import modalmorph  # noqa: E402
from modalmorph.synthetic import contour_pair, surface_pair  # noqa: E402
from modalmorph.io.vtkio import polydata_from_shape, polydata_points, shape_from_polydata  # noqa: E402
from ModalMorphLib import logic  # noqa: E402

CONTOUR_OPTIONS = {"steps": 25, "dt": 0.7071}
SURFACE_OPTIONS = {"steps": 12, "element": "axial"}


@dataclass
class Scene:
    """A scene set up as Slicer sets it up: sequence classes registered, proxies kept up to date."""

    scene: object
    sequences_logic: object

    def add_model(self, name: str, pd: vtkPolyData):
        node = self.scene.AddNewNodeByClass("vtkMRMLModelNode", name)
        node.SetAndObservePolyData(pd)
        return node

    def node_ids(self) -> list:
        nodes = self.scene.GetNodes()
        return [nodes.GetItemAsObject(i).GetID() for i in range(nodes.GetNumberOfItems())]


def make_scene(cache_dir) -> Scene:
    scene = slicer_core.vtkMRMLScene()
    cache = slicer_core.vtkCacheManager()
    cache.SetRemoteCacheDirectory(str(cache_dir))
    io = slicer_core.vtkDataIOManager()
    io.SetCacheManager(cache)
    scene.SetCacheManager(cache)
    scene.SetDataIOManager(io)
    sequences_logic = slicer_core.vtkSlicerSequencesLogic()
    sequences_logic.SetMRMLScene(scene)
    return Scene(scene, sequences_logic)


@pytest.fixture
def mrml(tmp_path) -> Scene:
    (tmp_path / "cache").mkdir()
    return make_scene(tmp_path / "cache")


@pytest.fixture(scope="module")
def contours():
    return contour_pair(40, 36)


@pytest.fixture(scope="module")
def engine_morph(contours):
    return modalmorph.morph(contours.source, contours.target, **CONTOUR_OPTIONS)


@pytest.fixture
def contour_result(mrml, contours):
    source = mrml.add_model("LV ED", polydata_from_shape(contours.source))
    target = mrml.add_model("LV ES", polydata_from_shape(contours.target))
    return logic.MorphLogic().run(source, target, CONTOUR_OPTIONS)


def points_of(node) -> np.ndarray:
    return polydata_points(node.GetPolyData())


def point_array(node, name: str) -> np.ndarray:
    arr = node.GetPolyData().GetPointData().GetArray(name)
    assert arr is not None, f"{node.GetName()} has no point array {name}"
    return vtk_to_numpy(arr)


def field_value(node, name: str) -> float:
    return node.GetPolyData().GetFieldData().GetArray(name).GetValue(0)


def in_3d(frames: np.ndarray) -> np.ndarray:
    """2D contour frames with the z = 0 of their polydata."""
    return np.concatenate([frames, np.zeros(frames.shape[:-1] + (1,))], axis=-1)


def assert_sequence_is_morph(sequence, morph) -> None:
    frames = morph.frames if morph.frames.shape[-1] == 3 else in_3d(morph.frames)
    assert sequence.GetNumberOfDataNodes() == len(morph.times)
    assert sequence.GetIndexName() == logic.TIME_INDEX_NAME
    assert sequence.GetIndexUnit() == logic.TIME_UNIT
    assert sequence.GetIndexType() == sequence.NumericIndex
    for i, (time, frame) in enumerate(zip(morph.times, frames)):
        assert float(sequence.GetNthIndexValue(i)) == pytest.approx(time, rel=1e-9, abs=1e-12)
        item = sequence.GetNthDataNode(i)
        assert item.IsA("vtkMRMLModelNode")
        np.testing.assert_allclose(points_of(item), frame, rtol=0, atol=1e-9)


def test_sequence_items_times_and_points_are_the_engine_morph(contour_result, engine_morph):
    assert_sequence_is_morph(contour_result.sequence, engine_morph)
    assert len(engine_morph.times) > 2


def test_sequence_items_carry_time_and_metrics(contour_result, engine_morph):
    sequence = contour_result.sequence
    last = sequence.GetNumberOfDataNodes() - 1
    for i in (0, last):
        item = sequence.GetNthDataNode(i)
        assert field_value(item, logic.TIME_FIELD) == pytest.approx(engine_morph.times[i])
        for metric, field in logic.METRIC_FIELDS.items():
            assert field_value(item, field) == pytest.approx(engine_morph.metrics[metric][i])


def test_sequence_items_keep_the_source_connectivity(contour_result, mrml):
    source = mrml.scene.GetFirstNodeByName("LV ED")
    item = contour_result.sequence.GetNthDataNode(3)
    assert item.GetPolyData().GetNumberOfLines() == source.GetPolyData().GetNumberOfLines() == 1
    np.testing.assert_array_equal(
        vtk_to_numpy(item.GetPolyData().GetLines().GetConnectivityArray()),
        vtk_to_numpy(source.GetPolyData().GetLines().GetConnectivityArray()))


def test_match_is_written_as_point_arrays_on_a_copy_of_the_source(contour_result, engine_morph, mrml):
    source = mrml.scene.GetFirstNodeByName("LV ED")
    match_model = contour_result.match_model
    assert match_model.GetID() != source.GetID()
    np.testing.assert_array_equal(points_of(match_model), points_of(source))
    np.testing.assert_array_equal(point_array(match_model, logic.TARGET_INDEX_ARRAY),
                                  engine_morph.match.target_index)
    np.testing.assert_allclose(point_array(match_model, logic.AFFINITY_ARRAY),
                               engine_morph.match.affinity, rtol=1e-12)
    np.testing.assert_allclose(point_array(match_model, logic.DISPLACEMENT_ARRAY)[:, :2],
                               engine_morph.targets - engine_morph.frames[0], atol=1e-9)
    assert source.GetPolyData().GetPointData().GetArray(logic.TARGET_INDEX_ARRAY) is None
    assert match_model.GetDisplayNode().GetActiveScalarName() == logic.AFFINITY_ARRAY


def test_browser_drives_a_proxy_model_through_the_frames(contour_result, engine_morph):
    browser, sequence = contour_result.browser, contour_result.sequence
    assert browser.GetMasterSequenceNode().GetID() == sequence.GetID()
    proxy = contour_result.proxy
    assert proxy is not None and proxy.IsA("vtkMRMLModelNode")
    np.testing.assert_allclose(points_of(proxy), in_3d(engine_morph.frames[0]), atol=1e-9)
    last = sequence.GetNumberOfDataNodes() - 1
    browser.SetSelectedItemNumber(last)
    np.testing.assert_allclose(points_of(contour_result.proxy), in_3d(engine_morph.frames[last]),
                               atol=1e-9)


def test_time_unit_is_the_engine_time_unit(engine_morph):
    assert engine_morph.params["time_unit"].split()[0] == logic.TIME_UNIT


def test_progress_rises_to_one(mrml, contours):
    seen = []
    source = mrml.add_model("a", polydata_from_shape(contours.source))
    target = mrml.add_model("b", polydata_from_shape(contours.target))
    logic.MorphLogic().run(source, target, CONTOUR_OPTIONS, progress=lambda f, m: seen.append((f, m)))
    fractions = [f for f, _ in seen]
    assert len(seen) >= 3 and fractions == sorted(fractions)
    assert 0.0 <= fractions[0] and fractions[-1] == 1.0
    assert all(isinstance(m, str) and m for _, m in seen)


def test_surface_morph_is_the_engine_morph(mrml):
    pair = surface_pair(60, 50)
    source = mrml.add_model("ED surface", polydata_from_shape(pair.source))
    target = mrml.add_model("ES surface", polydata_from_shape(pair.target))
    result = logic.MorphLogic().run(source, target, SURFACE_OPTIONS)
    assert_sequence_is_morph(result.sequence, modalmorph.morph(pair.source, pair.target,
                                                               **SURFACE_OPTIONS))
    assert result.sequence.GetNthDataNode(1).GetPolyData().GetNumberOfPolys() == len(pair.source.polys)


def test_transformed_models_are_morphed_in_world_coordinates(mrml, contours):
    shift = np.array([5.0, -7.0, 0.0])
    source = mrml.add_model("moved", polydata_from_shape(contours.source))
    target = mrml.add_model("target", polydata_from_shape(contours.target))
    transform = mrml.scene.AddNewNodeByClass("vtkMRMLLinearTransformNode", "shift")
    matrix = vtkMatrix4x4()
    for axis in range(3):
        matrix.SetElement(axis, 3, shift[axis])
    transform.SetMatrixTransformToParent(matrix)
    source.SetAndObserveTransformNodeID(transform.GetID())
    result = logic.MorphLogic().run(source, target, CONTOUR_OPTIONS)
    moved = modalmorph.Shape(contours.source.points + shift[:2], lines=contours.source.lines)
    assert_sequence_is_morph(result.sequence, modalmorph.morph(moved, contours.target,
                                                               **CONTOUR_OPTIONS))
    np.testing.assert_allclose(points_of(result.match_model)[:, :2], moved.points, atol=1e-9)


def test_triangle_strips_are_morphed_as_triangles(mrml):
    spheres = []
    for radius in (1.0, 0.7):
        src = vtkSphereSource()
        src.SetThetaResolution(8)
        src.SetPhiResolution(6)
        src.SetRadius(radius)
        stripper = vtkStripper()
        stripper.SetInputConnection(src.GetOutputPort())
        stripper.Update()
        spheres.append(stripper.GetOutput())
    assert spheres[0].GetNumberOfStrips() > 0
    source, target = (mrml.add_model(n, pd) for n, pd in zip(("strips", "small"), spheres))
    result = logic.MorphLogic().run(source, target, SURFACE_OPTIONS)
    triangulated = []
    for pd in spheres:
        tri = vtkTriangleFilter()
        tri.SetInputData(pd)
        tri.Update()
        triangulated.append(shape_from_polydata(tri.GetOutput()))
    item = result.sequence.GetNthDataNode(2).GetPolyData()
    assert item.GetNumberOfStrips() == 0 and item.GetNumberOfPolys() == len(triangulated[0].polys)
    assert_sequence_is_morph(result.sequence, modalmorph.morph(*triangulated, **SURFACE_OPTIONS))


def test_saved_scene_reloads_with_the_sequence(contour_result, engine_morph, mrml, tmp_path):
    path = tmp_path / "morph.mrb"
    assert mrml.scene.WriteToMRB(str(path))
    (tmp_path / "cache2").mkdir()
    reloaded = make_scene(tmp_path / "cache2")
    assert reloaded.scene.ReadFromMRB(str(path))
    sequence = reloaded.scene.GetFirstNodeByName(contour_result.sequence.GetName())
    assert sequence is not None and sequence.IsA("vtkMRMLSequenceNode")
    assert_sequence_is_morph(sequence, engine_morph)
    assert sequence.GetAttribute(logic.PARAMETERS_ATTRIBUTE) == \
        contour_result.sequence.GetAttribute(logic.PARAMETERS_ATTRIBUTE)
    browser = reloaded.scene.GetFirstNodeByClass("vtkMRMLSequenceBrowserNode")
    assert browser.GetMasterSequenceNode().GetID() == sequence.GetID()
    match_model = reloaded.scene.GetFirstNodeByName(contour_result.match_model.GetName())
    np.testing.assert_array_equal(point_array(match_model, logic.TARGET_INDEX_ARRAY),
                                  engine_morph.match.target_index)
    np.testing.assert_allclose(point_array(match_model, logic.AFFINITY_ARRAY),
                               engine_morph.match.affinity, rtol=1e-6)


# --- bad input: a clear error and the scene as it was ---------------------------------------------

def _collinear() -> vtkPolyData:
    pts = np.column_stack([np.linspace(0, 1, 10), np.linspace(0, 2, 10), np.zeros(10)])
    return polydata_from_shape(modalmorph.Shape(pts))


BAD_INPUTS = {
    "target is not a model": (lambda m, c, s: (s, m.scene.AddNewNodeByClass("vtkMRMLLinearTransformNode")),
                              {}, "must be a model node"),
    "target missing": (lambda m, c, s: (s, None), {}, "must be a model node"),
    "same node twice": (lambda m, c, s: (s, s), {}, "same model node"),
    "empty target": (lambda m, c, s: (s, m.add_model("empty", vtkPolyData())), {}, "empty"),
    "model without polydata": (lambda m, c, s: (s, m.scene.AddNewNodeByClass("vtkMRMLModelNode", "bare")),
                               {}, "holds no surface or contour"),
    "collinear target": (lambda m, c, s: (s, m.add_model("line", _collinear())), {}, "one line"),
    "unknown option": (lambda m, c, s: (s, m.add_model("t", polydata_from_shape(c.target))),
                       {"stepz": 3}, "unknown option stepz"),
    "invalid option": (lambda m, c, s: (s, m.add_model("t", polydata_from_shape(c.target))),
                       {"steps": 0}, "steps must be"),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_input_raises_and_leaves_the_scene_unchanged(mrml, contours, case):
    make_inputs, options, message = BAD_INPUTS[case]
    source = mrml.add_model("source", polydata_from_shape(contours.source))
    inputs = make_inputs(mrml, contours, source)
    before = mrml.node_ids()
    with pytest.raises(modalmorph.ModalMorphError, match=message):
        logic.MorphLogic().run(*inputs, options)
    assert mrml.node_ids() == before


def test_scene_without_sequence_browser_class_is_refused_unchanged(contours):
    scene = slicer_core.vtkMRMLScene()
    nodes = []
    for name, shape in (("s", contours.source), ("t", contours.target)):
        node = scene.AddNewNodeByClass("vtkMRMLModelNode", name)
        node.SetAndObservePolyData(polydata_from_shape(shape))
        nodes.append(node)
    count = scene.GetNumberOfNodes()
    with pytest.raises(modalmorph.ModalMorphError, match="vtkMRMLSequenceBrowserNode"):
        logic.MorphLogic().run(*nodes, CONTOUR_OPTIONS)
    assert scene.GetNumberOfNodes() == count


def test_failure_while_writing_nodes_removes_what_was_added(mrml, contours, monkeypatch):
    source = mrml.add_model("source", polydata_from_shape(contours.source))
    target = mrml.add_model("target", polydata_from_shape(contours.target))
    before = mrml.node_ids()

    def broken_browser(scene, sequence, name):
        scene.AddNewNodeByClass("vtkMRMLSequenceBrowserNode", name)
        raise RuntimeError("disk full")

    monkeypatch.setattr(logic, "add_browser", broken_browser)
    with pytest.raises(RuntimeError, match="disk full"):
        logic.MorphLogic().run(source, target, CONTOUR_OPTIONS)
    assert mrml.node_ids() == before


def test_cancel_from_the_progress_callback_leaves_the_scene_unchanged(mrml, contours):
    source = mrml.add_model("source", polydata_from_shape(contours.source))
    target = mrml.add_model("target", polydata_from_shape(contours.target))
    before = mrml.node_ids()

    def cancel(fraction, message):
        if fraction >= logic.ENGINE_SHARE:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        logic.MorphLogic().run(source, target, CONTOUR_OPTIONS, progress=cancel)
    assert mrml.node_ids() == before


@pytest.mark.parametrize("at", [0.0, 0.5, logic.ENGINE_SHARE, 1.0])
def test_cancel_at_any_progress_report_leaves_the_scene_unchanged(mrml, contours, at):
    """Apply cancelled from its progress callback, the very last report (1.0) included."""
    source = mrml.add_model("source", polydata_from_shape(contours.source))
    target = mrml.add_model("target", polydata_from_shape(contours.target))
    before = mrml.node_ids()

    def cancel(fraction, message):
        if fraction >= at:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        logic.MorphLogic().run(source, target, CONTOUR_OPTIONS, progress=cancel)
    assert mrml.node_ids() == before


@pytest.mark.parametrize("options", [5, "steps=3", [("steps", 3, 4)], {"damping": 5}, {"k": 2 + 1j},
                                     {"steps": np.float64(2.5)}, {"E": "soft"}])
def test_any_bad_options_are_one_error_and_leave_the_scene_unchanged(mrml, contours, options):
    source = mrml.add_model("source", polydata_from_shape(contours.source))
    target = mrml.add_model("target", polydata_from_shape(contours.target))
    before = mrml.node_ids()
    with pytest.raises(modalmorph.ModalMorphError):
        logic.MorphLogic().run(source, target, options)
    assert mrml.node_ids() == before


# ----------------------------------------------------------------------------- keyframe sequences


def _keyframes_node(mrml, shapes, name="LV phases"):
    node = mrml.scene.AddNewNodeByClass("vtkMRMLSequenceNode", name)
    item = mrml.scene.CreateNodeByClass("vtkMRMLModelNode")
    for i, shape in enumerate(shapes):
        item.SetName(f"phase {i}")
        item.SetAndObservePolyData(polydata_from_shape(shape))
        node.SetDataNodeAtValue(item, str(i))
    return node


def test_a_sequence_of_models_becomes_a_morph_sequence(mrml, contours):
    import json
    from modalmorph.cells import closest_points
    keys = [contours.source, contours.target]
    node = _keyframes_node(mrml, keys)
    out = logic.SequenceLogic().run(node, {}, periodic=True, frames_per_segment=5)
    expected = modalmorph.sequence(keys, periodic=True, frames_per_segment=5)
    seq = out.sequence
    assert seq.GetNumberOfDataNodes() == len(expected.times) == 11
    assert json.loads(seq.GetAttribute(logic.KEYFRAME_TIMES_ATTRIBUTE)) == [0.0, 1.0, 2.0]
    for i, t in enumerate(expected.times):
        assert float(seq.GetNthIndexValue(i)) == pytest.approx(t)
        points = polydata_points(seq.GetNthDataNode(i).GetPolyData())[:, :2]
        np.testing.assert_allclose(points, expected.frames[i], atol=1e-9)
    for k, t in enumerate(expected.keyframe_times):            # through every keyframe
        i = int(np.flatnonzero(expected.times == t)[0])
        key = keys[k % 2]
        points = polydata_points(seq.GetNthDataNode(i).GetPolyData())[:, :2]
        diag = np.linalg.norm(np.ptp(key.points, axis=0))
        assert closest_points(key, points).distance.mean() <= 0.01 * diag
    assert out.browser.GetMasterSequenceNode().GetID() == seq.GetID()


def test_a_sequence_of_one_model_is_refused_and_the_scene_kept(mrml, contours):
    node = _keyframes_node(mrml, [contours.source], name="one phase")
    before = mrml.node_ids()
    with pytest.raises(modalmorph.ModalMorphError, match="at least 2 model nodes"):
        logic.SequenceLogic().run(node, CONTOUR_OPTIONS)
    assert mrml.node_ids() == before
