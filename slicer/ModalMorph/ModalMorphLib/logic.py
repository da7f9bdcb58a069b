"""Application-free logic of the ModalMorph Slicer module: two model nodes in, MRML nodes out.

MRML is reached only through the nodes and the scene handed in, and :mod:`slicer` is never
imported, so the same code runs inside 3D Slicer and in a plain Python with the ``slicer-core``
package (where the tests run it).
"""
from __future__ import annotations

import json
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Mapping, Optional

import numpy as np
from vtkmodules.vtkCommonDataModel import vtkDataObject, vtkPolyData
from vtkmodules.vtkCommonTransforms import vtkGeneralTransform
from vtkmodules.vtkFiltersCore import vtkTriangleFilter
from vtkmodules.vtkFiltersGeneral import vtkTransformPolyDataFilter

import modalmorph
from modalmorph.options import make_options
from modalmorph.io.vtkio import (add_field_value, add_point_array, polydata_like, polydata_points,
                              shape_from_polydata)

#: Name and unit of the sequence's numeric index: the engine's time, in 1/omega_1 (omega_1 the
#: fundamental elastic angular frequency, see Morph.params["time_unit"]).
TIME_INDEX_NAME = "time"
TIME_UNIT = "1/omega_1"

#: Point arrays written on the match model (a copy of the source model).
TARGET_INDEX_ARRAY = "ModalMorphTargetIndex"
AFFINITY_ARRAY = "ModalMorphAffinity"
DISPLACEMENT_ARRAY = "ModalMorphDisplacement"
POSITION_ARRAY = "ModalMorphMatchedPosition"
CONFIDENCE_ARRAY = "ModalMorphConfidence"

#: Field data on every sequence item: per-frame time and metrics (see Morph.metrics).
TIME_FIELD = "ModalMorphTime"
METRIC_FIELDS = {"mean_distance": "ModalMorphMeanDistance",
                 "hausdorff": "ModalMorphHausdorff",
                 "excursion": "ModalMorphExcursion",
                 "overshoot": "ModalMorphOvershoot",
                 "self_intersections": "ModalMorphSelfIntersections",
                 "flipped_triangles": "ModalMorphFlippedTriangles",
                 "strain_energy": "ModalMorphStrainEnergy"}

#: Node attribute holding the engine parameters (JSON) on the match model and the sequence.
PARAMETERS_ATTRIBUTE = "ModalMorph.Parameters"

#: Share of the progress bar taken by the engine; the rest is writing the nodes.
ENGINE_SHARE = 0.9

Progress = Callable[[float, str], None]


@dataclass(frozen=True)
class MorphNodes:
    """The nodes one morph added to the scene, and the engine's result.

    Attributes
    ----------
    match_model : vtkMRMLModelNode
        A copy of the source model carrying the match as point arrays
        (:data:`TARGET_INDEX_ARRAY`, :data:`AFFINITY_ARRAY`, :data:`DISPLACEMENT_ARRAY`).
    sequence : vtkMRMLSequenceNode
        One model node per frame, indexed by time (numeric index :data:`TIME_INDEX_NAME`, unit
        :data:`TIME_UNIT`).
    browser : vtkMRMLSequenceBrowserNode
        Browses ``sequence``; in Slicer its proxy model node is what the views show.
    morph : modalmorph.Morph
        The engine's result the nodes were written from.
    """

    match_model: Any
    sequence: Any
    browser: Any
    morph: modalmorph.Morph

    @property
    def proxy(self) -> Optional[Any]:
        """The browser's proxy model node (None where no Sequences logic watches the scene)."""
        return self.browser.GetProxyNode(self.sequence)


class MorphLogic:
    """Morph one model node into another and store the result as browsable MRML nodes.

    Works in any vtkMRMLScene that knows vtkMRMLSequenceBrowserNode: in Slicer the Sequences
    module registers it; elsewhere ``vtkSlicerSequencesLogic().SetMRMLScene(scene)`` does.
    One logic re-solves only what changed since its last run (:class:`modalmorph.Morpher`): an
    Apply after a dynamics parameter changed reuses the models and the correspondence.
    """

    def __init__(self) -> None:
        self._morpher = modalmorph.Morpher()

    def run(self, source_node, target_node, options: Optional[Mapping[str, Any]] = None,
            progress: Optional[Progress] = None) -> MorphNodes:
        """Morph ``source_node`` towards ``target_node`` and add the result to their scene.

        Parameters
        ----------
        source_node, target_node : vtkMRMLModelNode
            Two distinct model nodes of one scene holding surfaces or contours. A node under a
            transform is taken in world coordinates, and the outputs are in world coordinates.
        options : mapping, optional
            Engine options by name (see :class:`modalmorph.Options`); missing ones take the
            engine's defaults.
        progress : callable(fraction, message), optional
            Called with a fraction in [0, 1] and a message as the work goes on.

        Returns
        -------
        MorphNodes
            The match model, the sequence, its browser and the engine's result.

        Raises
        ------
        modalmorph.ModalMorphError
            On bad input (wrong node types, empty or degenerate models, an unknown or invalid
            option, a scene without the sequence classes). The scene is then left as it was.
        """
        try:
            options = dict(options or {})
        except (TypeError, ValueError):
            raise modalmorph.ModalMorphError(f"options must be a mapping of option names to values, "
                                             f"got {type(options).__name__}") from None
        make_options(**options)
        scene = _checked_scene(source_node, target_node)
        source_pd, target_pd = world_polydata(source_node), world_polydata(target_node)
        dim = options.get("dim")
        source = shape_from_polydata(source_pd, dim=dim, name=f"source model '{source_node.GetName()}'")
        target = shape_from_polydata(target_pd, dim=dim, name=f"target model '{target_node.GetName()}'")
        report = progress or (lambda fraction, message: None)
        morph = self._morpher.morph(source, target, progress=_scaled(report, 0.0, ENGINE_SHARE),
                                    **options)
        base = f"{source_node.GetName()} to {target_node.GetName()}"
        report(ENGINE_SHARE, "Writing the sequence")
        # Everything that can still fail, the last progress report (a cancel) included, runs where
        # a failure removes the nodes added so far: a failed Apply leaves the scene as it was.
        with _restored_on_error(scene):
            match_model = add_match_model(scene, source_pd, morph, f"{base} match")
            sequence = add_sequence(scene, source_pd, morph, f"{base} morph")
            browser = add_browser(scene, sequence, f"{base} browser")
            report(1.0, f"Done: {len(morph.times)} frames, {morph.match.n_matched} of {source.n} "
                        "nodes matched")
        return MorphNodes(match_model=match_model, sequence=sequence, browser=browser, morph=morph)


@dataclass(frozen=True)
class SequenceNodes:
    """The nodes one keyframe sequence added to the scene, and the engine's result.

    Attributes
    ----------
    sequence : vtkMRMLSequenceNode
        One model node per frame on the first keyframe's mesh, indexed by time (keyframe i at
        time i; attribute :data:`KEYFRAME_TIMES_ATTRIBUTE` lists the keyframe times, JSON).
    browser : vtkMRMLSequenceBrowserNode
        Browses ``sequence``.
    result : modalmorph.Sequence
        The engine's result the nodes were written from.
    """

    sequence: Any
    browser: Any
    result: Any


#: Attribute of a morph sequence made from keyframes: the keyframe times (JSON list).
KEYFRAME_TIMES_ATTRIBUTE = "ModalMorph.KeyframeTimes"


class SequenceLogic:
    """Morph through the model nodes of a sequence (one model per phase, e.g. a cardiac cycle)."""

    def run(self, keyframes_node, options: Optional[Mapping[str, Any]] = None, periodic: bool = False,
            frames_per_segment: Optional[int] = None, progress: Optional[Progress] = None) -> SequenceNodes:
        """Morph through the models of ``keyframes_node`` in index order; add the morph sequence.

        Parameters
        ----------
        keyframes_node : vtkMRMLSequenceNode
            A sequence in a scene whose data nodes are model nodes (at least 2), in one length
            unit (world coordinates).
        options : mapping, optional
            Engine options by name (see :class:`modalmorph.Options`).
        periodic : bool
            Return from the last model to the first.
        frames_per_segment : int, optional
            Frames each segment adds (see :func:`modalmorph.sequence`).
        progress : callable(fraction, message), optional

        Raises
        ------
        modalmorph.ModalMorphError
            When the node is not a sequence of at least 2 models in a scene, or on bad input or
            options; the scene is then left as it was.
        """
        options = dict(options or {})
        make_options(**options)
        if keyframes_node is None or not keyframes_node.IsA("vtkMRMLSequenceNode"):
            raise modalmorph.ModalMorphError("the keyframes must be a sequence node (vtkMRMLSequenceNode)")
        scene = keyframes_node.GetScene()
        if scene is None:
            raise modalmorph.ModalMorphError(f"the sequence '{keyframes_node.GetName()}' is not in a scene")
        count = keyframes_node.GetNumberOfDataNodes()
        nodes = [keyframes_node.GetNthDataNode(i) for i in range(count)]
        if count < 2 or any(n is None or not n.IsA("vtkMRMLModelNode") or n.GetPolyData() is None
                            for n in nodes):
            raise modalmorph.ModalMorphError(
                f"the sequence '{keyframes_node.GetName()}' must hold at least 2 model nodes "
                f"(it holds {count} data nodes)")
        pds = [world_polydata(n) for n in nodes]
        dim = options.get("dim")
        shapes = [shape_from_polydata(pd, dim=dim, name=f"keyframe {i} ('{n.GetName()}')")
                  for i, (pd, n) in enumerate(zip(pds, nodes))]
        report = progress or (lambda fraction, message: None)
        result = modalmorph.sequence(shapes, periodic=periodic, frames_per_segment=frames_per_segment,
                                     progress=_scaled(report, 0.0, ENGINE_SHARE), **options)
        report(ENGINE_SHARE, "Writing the sequence")
        name = f"{keyframes_node.GetName()} morph"
        with _restored_on_error(scene):
            sequence = add_sequence(scene, pds[0], result, name)
            sequence.SetAttribute(KEYFRAME_TIMES_ATTRIBUTE,
                                  json.dumps([float(t) for t in result.keyframe_times]))
            browser = add_browser(scene, sequence, f"{name} browser")
        report(1.0, f"Done: {len(result.times)} frames through {count} keyframes")
        return SequenceNodes(sequence=sequence, browser=browser, result=result)


def _checked_scene(source_node, target_node):
    """The scene both nodes belong to, after checking that the inputs can be morphed."""
    for role, node in (("source", source_node), ("target", target_node)):
        if node is None or not node.IsA("vtkMRMLModelNode"):
            raise modalmorph.ModalMorphError(f"the {role} must be a model node (vtkMRMLModelNode)")
        if node.GetScene() is None:
            raise modalmorph.ModalMorphError(f"the {role} model '{node.GetName()}' is not in a scene")
        if node.GetPolyData() is None:
            raise modalmorph.ModalMorphError(
                f"the {role} model '{node.GetName()}' holds no surface or contour (a volumetric "
                "mesh or no data); ModalMorph morphs polydata")
    if source_node.GetID() == target_node.GetID():
        raise modalmorph.ModalMorphError("the source and the target are the same model node; "
                                         "pick two different models")
    scene = source_node.GetScene()
    if target_node.GetScene().GetAddressAsString("") != scene.GetAddressAsString(""):
        raise modalmorph.ModalMorphError("the source and the target belong to different scenes")
    for class_name in ("vtkMRMLSequenceNode", "vtkMRMLSequenceBrowserNode"):
        if not scene.IsNodeClassRegistered(class_name):
            raise modalmorph.ModalMorphError(
                f"the scene does not know {class_name}: load Slicer's Sequences module "
                "(outside Slicer: vtkSlicerSequencesLogic().SetMRMLScene(scene))")
    return scene


def world_polydata(node) -> vtkPolyData:
    """A copy of a model node's polydata in world coordinates, triangle strips made triangles."""
    pd = vtkPolyData()
    pd.DeepCopy(node.GetPolyData())
    parent = node.GetParentTransformNode()
    if parent is not None:
        to_world = vtkGeneralTransform()
        parent.GetTransformToWorld(to_world)
        pd = _filtered(vtkTransformPolyDataFilter(), pd, lambda f: f.SetTransform(to_world))
    if pd.GetNumberOfStrips() > 0:
        pd = _filtered(vtkTriangleFilter(), pd, lambda f: f.PassLinesOn())
    return pd


def _filtered(vtk_filter, pd: vtkPolyData, configure: Callable) -> vtkPolyData:
    vtk_filter.SetInputData(pd)
    configure(vtk_filter)
    vtk_filter.Update()
    out = vtkPolyData()
    out.DeepCopy(vtk_filter.GetOutput())
    return out


def _scaled(progress: Progress, start: float, stop: float) -> Progress:
    return lambda fraction, message: progress(start + (stop - start) * float(fraction), message)


def _node_ids(scene) -> list:
    nodes = scene.GetNodes()
    return [nodes.GetItemAsObject(i).GetID() for i in range(nodes.GetNumberOfItems())]


@contextmanager
def _restored_on_error(scene) -> Iterator[None]:
    """Remove every node added inside the block when the block raises."""
    before = set(_node_ids(scene))
    try:
        yield
    except BaseException:
        # Browsers go first: a browser whose proxy node is removed makes the Sequences logic
        # create a new proxy (with display and storage nodes) at once.  A second pass removes
        # anything created while the first one ran.
        for _ in range(2):
            added = [scene.GetNodeByID(i) for i in reversed(_node_ids(scene)) if i not in before]
            for node in sorted((n for n in added if n is not None),
                               key=lambda n: not n.IsA("vtkMRMLSequenceBrowserNode")):
                if node.GetScene() is not None:
                    scene.RemoveNode(node)
        raise


def _in_3d(points: np.ndarray, template: vtkPolyData) -> np.ndarray:
    """(n, 3) world points: 2D points get the template's z, like the frames do."""
    return polydata_points(polydata_like(template, points))


def index_value(time: float) -> str:
    """The sequence index value of a frame time (10 significant digits)."""
    return format(float(time), ".10g")


def add_match_model(scene, source_pd: vtkPolyData, morph: modalmorph.Morph, name: str):
    """Add a copy of the source model with the match as point arrays, coloured by affinity.

    :data:`TARGET_INDEX_ARRAY` is the matched target node (-1: unmatched), :data:`AFFINITY_ARRAY`
    the modal affinity (0 is a perfect match), :data:`DISPLACEMENT_ARRAY` the vector from each
    source node to where the morph pulls it (its match, or the neighbourhood estimate),
    :data:`POSITION_ARRAY` the corresponding point on the target (world coordinates) and
    :data:`CONFIDENCE_ARRAY` its confidence (0-1).
    """
    pd = vtkPolyData()
    pd.DeepCopy(source_pd)
    add_point_array(pd, TARGET_INDEX_ARRAY, morph.match.target_index)
    add_point_array(pd, AFFINITY_ARRAY, morph.match.affinity)
    add_point_array(pd, POSITION_ARRAY, _in_3d(morph.match.positions, source_pd))
    add_point_array(pd, CONFIDENCE_ARRAY, morph.match.confidence)
    add_point_array(pd, DISPLACEMENT_ARRAY, _in_3d(morph.targets, source_pd) - polydata_points(source_pd))
    node = scene.AddNewNodeByClass("vtkMRMLModelNode", scene.GenerateUniqueName(name))
    node.SetAndObservePolyData(pd)
    node.SetAttribute(PARAMETERS_ATTRIBUTE, json.dumps(morph.params))
    node.CreateDefaultDisplayNodes()
    display = node.GetDisplayNode()
    display.SetActiveScalar(AFFINITY_ARRAY, vtkDataObject.POINT)
    display.SetScalarVisibility(True)
    return node


def add_sequence(scene, source_pd: vtkPolyData, morph, name: str):
    """Add a sequence of one model node per frame, indexed by :func:`index_value` of its time
    (``morph``: a :class:`modalmorph.Morph` or a :class:`modalmorph.Sequence`)."""
    sequence = scene.AddNewNodeByClass("vtkMRMLSequenceNode", scene.GenerateUniqueName(name))
    sequence.SetIndexName(TIME_INDEX_NAME)
    sequence.SetIndexUnit(TIME_UNIT)
    sequence.SetIndexType(sequence.NumericIndex)
    sequence.SetAttribute(PARAMETERS_ATTRIBUTE, json.dumps(morph.params))
    item = scene.CreateNodeByClass("vtkMRMLModelNode")
    for i, (time, points) in enumerate(zip(morph.times, morph.frames)):
        pd = polydata_like(source_pd, points)
        add_field_value(pd, TIME_FIELD, float(time))
        for metric, field in METRIC_FIELDS.items():
            add_field_value(pd, field, float(morph.metrics[metric][i]))
        item.SetName(f"{name} {i:04d}")
        item.SetAndObservePolyData(pd)
        sequence.SetDataNodeAtValue(item, index_value(time))
    return sequence


def add_browser(scene, sequence, name: str):
    """Add a sequence browser on ``sequence``, at its first item."""
    browser = scene.AddNewNodeByClass("vtkMRMLSequenceBrowserNode", scene.GenerateUniqueName(name))
    browser.SetAndObserveMasterSequenceNodeID(sequence.GetID())
    browser.SetSelectedItemNumber(0)
    return browser
