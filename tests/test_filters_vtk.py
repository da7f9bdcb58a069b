"""The VTK algorithms of :mod:`modalmorph.frontends.filters` in plain (pip) VTK, and the ParaView XML."""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

vtk_common = pytest.importorskip("vtkmodules.vtkCommonCore")

from vtkmodules.util import vtkConstants  # noqa: E402
from vtkmodules.util.misc import calldata_type  # noqa: E402
from vtkmodules.vtkCommonCore import vtkCommand, vtkOutputWindow, vtkStringOutputWindow  # noqa: E402
from vtkmodules.vtkCommonDataModel import vtkDataObject, vtkPolyData  # noqa: E402
from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as SDDP  # noqa: E402

import modalmorph  # noqa: E402
from modalmorph.frontends import filters  # noqa: E402
from modalmorph.materials import MATERIALS  # noqa: E402
from modalmorph.options import ASSIGNMENTS, DEFAULTS, ELEMENTS, MASSES, OPTION_NAMES  # noqa: E402
from modalmorph.shape import Shape  # noqa: E402
from modalmorph.synthetic import contour_pair, surface_pair  # noqa: E402
from modalmorph.io.vtkio import polydata_from_shape, polydata_points, shape_from_polydata  # noqa: E402

XML = Path(__file__).resolve().parents[1] / "xml" / "ModalMorph.xml"
PROXY_CLASSES = {"ModalMatchFilter": filters.ModalMatchFilter,
                 "LagrangeMorphFilter": filters.LagrangeMorphFilter,
                 "ModalSequenceFilter": filters.ModalSequenceFilter}
#: Input properties (name, port) of each proxy.
PROXY_INPUTS = {"ModalMatchFilter": [("Source", "0"), ("Target", "1")],
                "LagrangeMorphFilter": [("Source", "0"), ("Target", "1")],
                "ModalSequenceFilter": [("Input", "0")]}
GROUPS = {"Model": ("element", "sigma", "sigma_factor", "material", "E", "nu", "rho", "mass", "dim",
                   "scale", "nodes"),
          "Matching": ("match_modes", "assignment", "max_affinity", "radius", "refine",
                       "min_confidence"),
          "Dynamics": ("modes_fraction", "damping", "k", "cx", "cv", "dt", "steps", "frames",
                       "tol")}
BY_OPTION = {p.option: p for p in filters.PROPERTIES}


# ----------------------------------------------------------------------------- the XML


def _proxies() -> dict:
    root = ET.parse(XML).getroot()
    return {p.get("name"): p for p in root.iter("SourceProxy")}


def _option_properties(proxy: ET.Element) -> dict:
    names = {p.name for p in filters.PROPERTIES}
    return {e.get("name"): e for e in proxy if e.get("name") in names and e.tag.endswith("VectorProperty")}


def _xml_default(element: ET.Element, prop: filters.Property):
    words = element.get("default_values").split()
    values = [prop.kind(float(w)) if prop.kind is not str else w for w in words]
    return tuple(values) if prop.size > 1 else values[0]


def test_properties_cover_every_engine_option_once():
    assert tuple(p.option for p in filters.PROPERTIES) == OPTION_NAMES
    assert len({p.name for p in filters.PROPERTIES}) == len(filters.PROPERTIES)
    assert set(filters.MATCH_OPTIONS) == set(GROUPS["Model"] + GROUPS["Matching"])


@pytest.mark.parametrize("prop", filters.PROPERTIES, ids=lambda p: p.option)
def test_property_default_is_the_engine_default(prop):
    assert prop.to_option(prop.default) == getattr(DEFAULTS, prop.option)


def test_xml_proxies_point_at_the_python_algorithms():
    proxies = _proxies()
    assert set(proxies) == set(PROXY_CLASSES)
    for name, proxy in proxies.items():
        assert proxy.get("class") == f"modalmorph.frontends.filters.{name}"
        assert proxy.get("si_class") == "vtkSIPythonSourceProxy"
        assert proxy.get("label").replace(" ", "") == name  # pvpython's constructor name
        assert [h.get("category") for h in proxy.iter("ShowInMenu")] == ["ModalMorph"]


@pytest.mark.parametrize("name", sorted(PROXY_CLASSES))
def test_xml_inputs_are_source_and_target_polydata(name):
    inputs = [e for e in _proxies()[name] if e.tag == "InputProperty"]
    assert [(e.get("name"), e.get("port_index")) for e in inputs] == PROXY_INPUTS[name]
    for e in inputs:
        assert e.get("command") == "SetInputConnection"
        assert [d.get("value") for d in e.iter("DataType")] == ["vtkPolyData"]


@pytest.mark.parametrize("name", sorted(PROXY_CLASSES))
def test_xml_every_property_and_proxy_is_documented(name):
    proxy = _proxies()[name]
    docs = [proxy.find("Documentation")] + [e.find("Documentation") for e in proxy
                                            if e.tag.endswith("Property")]
    assert all(d is not None and len(d.text.split()) >= 5 for d in docs)


@pytest.mark.parametrize("name", sorted(PROXY_CLASSES))
def test_xml_properties_match_the_engine_options_and_defaults(name):
    cls = PROXY_CLASSES[name]
    props = _option_properties(_proxies()[name])
    assert set(props) == {p.name for p in cls.properties}
    for prop in cls.properties:
        element = props[prop.name]
        assert element.get("command") == f"Set{prop.name}" and hasattr(cls, f"Set{prop.name}")
        assert int(element.get("number_of_elements")) == prop.size
        assert _xml_default(element, prop) == prop.default, prop.name
        assert prop.to_option(_xml_default(element, prop)) == getattr(DEFAULTS, prop.option)


@pytest.mark.parametrize("name", ["LagrangeMorphFilter", "ModalSequenceFilter"])
def test_xml_morph_filter_has_every_option(name):
    props = _option_properties(_proxies()[name])
    assert {p.option for p in filters.PROPERTIES if p.name in props} == set(OPTION_NAMES)


@pytest.mark.parametrize("name", sorted(PROXY_CLASSES))
@pytest.mark.parametrize("option, choices", [("element", ELEMENTS), ("assignment", ASSIGNMENTS),
                                             ("mass", MASSES), ("material", tuple(MATERIALS))])
def test_xml_enumerations_are_the_engine_choices(name, option, choices):
    element = _option_properties(_proxies()[name])[BY_OPTION[option].name]
    assert tuple(s.get("value") for s in element.iter("String")) == choices


@pytest.mark.parametrize("name", ["LagrangeMorphFilter", "ModalSequenceFilter"])
def test_xml_dimension_enumeration(name):
    element = _option_properties(_proxies()[name])["Dimension"]
    assert {int(e.get("value")): e.get("text") for e in element.iter("Entry")} == {0: "Auto", 2: "2D", 3: "3D"}


@pytest.mark.parametrize("name", sorted(PROXY_CLASSES))
def test_xml_numbers_have_range_domains_holding_the_defaults(name):
    props = _option_properties(_proxies()[name])
    for prop in PROXY_CLASSES[name].properties:
        element = props[prop.name]
        if prop.kind is str or element.find("EnumerationDomain") is not None:
            continue
        domains = [d for d in element if d.tag in ("DoubleRangeDomain", "IntRangeDomain")]
        assert len(domains) == 1, prop.name
        values = [float(v) for v in element.get("default_values").split()]
        lows = [float(v) for v in domains[0].get("min").split()]
        highs = [float(v) for v in domains[0].get("max", "inf " * len(values)).split()]
        assert all(lo <= v <= hi for v, lo, hi in zip(values, lows, highs)), prop.name


@pytest.mark.parametrize("name", sorted(PROXY_CLASSES))
def test_xml_property_groups(name):
    proxy = _proxies()[name]
    groups = {g.get("label"): [p.get("name") for p in g] for g in proxy.iter("PropertyGroup")}
    options = {p.name for p in PROXY_CLASSES[name].properties}
    expected = {label: [BY_OPTION[o].name for o in members if BY_OPTION[o].name in options]
                for label, members in GROUPS.items()}
    assert groups == {k: v for k, v in expected.items() if v}


@pytest.mark.parametrize("name", ["LagrangeMorphFilter", "ModalSequenceFilter"])
def test_xml_morph_filter_publishes_timestep_values(name):
    proxy = _proxies()[name]
    steps = [e for e in proxy if e.get("name") == "TimestepValues"]
    assert len(steps) == 1 and steps[0].get("information_only") == "1"
    assert steps[0].find("TimeStepsInformationHelper") is not None


# ----------------------------------------------------------------------------- plain VTK


@pytest.fixture(scope="module")
def contours():
    pair = contour_pair(40, 36)
    return polydata_from_shape(pair.source), polydata_from_shape(pair.target)


def _connect(alg, source_pd, target_pd):
    alg.SetInputDataObject(0, source_pd)
    alg.SetInputDataObject(1, target_pd)
    return alg


def _errors(alg) -> list:
    """The list the messages ``alg`` reports through its ErrorEvent are appended to."""
    messages = []

    @calldata_type(vtkConstants.VTK_STRING)
    def collect(obj, event, message):
        messages.append(message)

    alg.AddObserver(vtkCommand.ErrorEvent, collect)
    return messages


def _engine(source_pd, target_pd, **options):
    return modalmorph.morph(shape_from_polydata(source_pd), shape_from_polydata(target_pd), **options)


def _time_steps(alg):
    alg.UpdateInformation()
    info = alg.GetOutputInformation(0)
    return np.array(info.Get(SDDP.TIME_STEPS())) if info.Has(SDDP.TIME_STEPS()) else None


def _frame(alg, time):
    alg.UpdateTimeStep(time)
    return alg.GetOutputDataObject(0)


def _array(pd, name):
    arr = pd.GetPointData().GetArray(name)
    return np.array([arr.GetTuple(i) for i in range(arr.GetNumberOfTuples())]).squeeze()


def _field(pd, name):
    return pd.GetFieldData().GetArray(name).GetValue(0)


def test_morph_time_steps_are_the_engine_frames(contours):
    alg = _connect(filters.LagrangeMorphFilter(), *contours)
    expected = _engine(*contours)
    steps = _time_steps(alg)
    np.testing.assert_allclose(steps, expected.times)
    info = alg.GetOutputInformation(0)
    assert info.Get(SDDP.TIME_RANGE()) == (expected.times[0], expected.times[-1])


def test_morph_frames_are_the_engine_shapes(contours):
    alg = _connect(filters.LagrangeMorphFilter(), *contours)
    expected = _engine(*contours)
    source_pts = polydata_points(contours[0])
    for i in (0, 1, len(expected.times) - 1):
        frame = _frame(alg, expected.times[i])
        np.testing.assert_allclose(polydata_points(frame)[:, :2], expected.frames[i], atol=1e-9)
        np.testing.assert_allclose(_array(frame, "Displacement"), polydata_points(frame) - source_pts)
        np.testing.assert_allclose(_array(frame, "DistanceToGoal"),
                                   np.linalg.norm(expected.frames[i] - expected.targets, axis=1))
        # To the target's polyline (vertex to cell), by brute force over its segments.
        shape = shape_from_polydata(contours[1])
        a, b = shape.points[shape.edges()[:, 0]], shape.points[shape.edges()[:, 1]]
        x = expected.frames[i][:, None]
        s = np.clip(np.sum((x - a) * (b - a), axis=2) / np.sum((b - a) ** 2, axis=1), 0, 1)
        nearest = np.min(np.linalg.norm(x - a - s[..., None] * (b - a), axis=2), axis=1)
        np.testing.assert_allclose(_array(frame, "DistanceToTarget"), nearest, rtol=1e-9, atol=1e-12)
        assert _field(frame, "TimeValue") == expected.times[i]
        assert frame.GetInformation().Get(vtkDataObject.DATA_TIME_STEP()) == expected.times[i]
        for key, name in (("mean_distance", "MeanDistance"), ("hausdorff", "Hausdorff"),
                          ("strain_energy", "StrainEnergy")):
            assert _field(frame, name) == pytest.approx(expected.metrics[key][i])
        assert _field(frame, "Matched") == expected.metrics["matched"]
        assert frame.GetNumberOfLines() == contours[0].GetNumberOfLines()


def test_morph_last_frame_is_near_the_target(contours):
    alg = _connect(filters.LagrangeMorphFilter(), *contours)
    steps = _time_steps(alg)
    first, last = _field(_frame(alg, steps[0]), "MeanDistance"), _field(_frame(alg, steps[-1]), "MeanDistance")
    assert last < 0.02 and last < first / 5


def test_morph_interpolates_between_steps_and_clamps(contours):
    alg = _connect(filters.LagrangeMorphFilter(), *contours)
    expected = _engine(*contours)
    t0, t1 = expected.times[1], expected.times[2]
    mid = _frame(alg, 0.25 * t0 + 0.75 * t1)
    pts = polydata_points(mid)[:, :2]
    np.testing.assert_allclose(pts, 0.25 * expected.frames[1] + 0.75 * expected.frames[2], atol=1e-9)
    assert not np.allclose(pts, expected.frames[1]) and not np.allclose(pts, expected.frames[2])
    late = _frame(alg, expected.times[-1] + 100.0)
    np.testing.assert_allclose(polydata_points(late)[:, :2], expected.frames[-1], atol=1e-9)
    assert late.GetInformation().Get(vtkDataObject.DATA_TIME_STEP()) == expected.times[-1]


def test_morph_without_a_time_request_gives_the_first_frame(contours):
    alg = _connect(filters.LagrangeMorphFilter(), *contours)
    alg.Update()
    np.testing.assert_allclose(polydata_points(alg.GetOutputDataObject(0)), polydata_points(contours[0]))


def test_morph_solves_once_per_input_or_property_change(contours):
    source_pd = vtkPolyData()
    source_pd.DeepCopy(contours[0])
    alg = _connect(filters.LagrangeMorphFilter(), source_pd, contours[1])
    steps = _time_steps(alg)
    for t in (steps[0], steps[1], 0.5 * (steps[1] + steps[2]), steps[-1], steps[1]):
        _frame(alg, t)
    assert alg.GetSolveCount() == 1
    alg.SetLoadStiffness(DEFAULTS.k)  # the same value: not a change
    _frame(alg, steps[2])
    assert alg.GetSolveCount() == 1
    alg.SetLoadStiffness(4.0)
    _frame(alg, steps[2])
    assert alg.GetSolveCount() == 2
    source_pd.Modified()
    _frame(alg, steps[1])
    assert alg.GetSolveCount() == 3


def test_a_dragged_dynamics_property_reuses_the_models_and_the_match(contours):
    alg = _connect(filters.LagrangeMorphFilter(), *contours)
    _time_steps(alg)
    assert "modes" in alg._solve().timings
    for k in (3.0, 3.5, 4.0):                  # the load stiffness slider dragged
        alg.SetLoadStiffness(k)
        _time_steps(alg)
        solution = alg._solve()
        assert set(solution.timings) == {"dynamics", "metrics"}
        source, target = (shape_from_polydata(pd, dim=2) for pd in contours)
        np.testing.assert_array_equal(solution.frames, modalmorph.morph(source, target, k=k).frames)


def test_morph_properties_reach_the_engine(contours):
    alg = _connect(filters.LagrangeMorphFilter(), *contours)
    alg.SetSteps(3)
    alg.SetTolerance(0.0)
    alg.SetDamping(0.1, 0.2)
    alg.SetPoissonsRatio(0.3)
    alg.SetElement("axial")
    assert alg.GetDamping() == (0.1, 0.2)
    options = alg.options()
    assert options["damping"] == (0.1, 0.2) and options["nu"] == 0.3 and options["sigma"] is None
    expected = _engine(*contours, steps=3, tol=0.0, damping=(0.1, 0.2), nu=0.3, element="axial")
    np.testing.assert_allclose(_time_steps(alg), expected.times)
    np.testing.assert_allclose(polydata_points(_frame(alg, expected.times[2]))[:, :2], expected.frames[2])


def test_morph_reports_progress(contours):
    alg = _connect(filters.LagrangeMorphFilter(), *contours)
    seen = []
    alg.AddObserver(vtkCommand.ProgressEvent, lambda obj, event: seen.append(obj.GetProgress()))
    alg.UpdateInformation()
    assert len(seen) >= 3 and seen[-1] == 1.0 and seen == sorted(seen)


def test_morph_of_surfaces(tmp_path):
    pair = surface_pair(60, 50)
    source_pd, target_pd = polydata_from_shape(pair.source), polydata_from_shape(pair.target)
    alg = _connect(filters.LagrangeMorphFilter(), source_pd, target_pd)
    expected = _engine(source_pd, target_pd)
    np.testing.assert_allclose(_time_steps(alg), expected.times)
    frame = _frame(alg, expected.times[-1])
    np.testing.assert_allclose(polydata_points(frame), expected.frames[-1], atol=1e-9)
    assert frame.GetNumberOfPolys() == source_pd.GetNumberOfPolys()
    assert np.abs(_array(frame, "Displacement")[:, 2]).max() > 0


def _bad_inputs(good: vtkPolyData) -> dict:
    pts = polydata_points(good)
    nan = pts.copy()
    nan[3, 0] = np.nan
    return {"empty": (vtkPolyData(), "empty"),
            "nan point": (polydata_from_shape(Shape(nan, lines=((0, 1, 2, 3, 4),))), "NaN"),
            "one point": (polydata_from_shape(Shape(pts[:1])), "1 point")}


@pytest.mark.parametrize("case", ["empty", "nan point", "one point"])
@pytest.mark.parametrize("cls", [filters.LagrangeMorphFilter, filters.ModalMatchFilter])
def test_bad_input_reports_an_error_and_leaves_no_output(contours, cls, case):
    bad, words = _bad_inputs(contours[1])[case]
    alg = _connect(cls(), contours[0], contours[1])
    errors = _errors(alg)
    alg.Update()
    assert alg.GetOutputDataObject(0).GetNumberOfPoints() == contours[0].GetNumberOfPoints()
    alg.SetInputDataObject(1, bad)
    assert alg.GetExecutive().Update() == 1  # answered, with an empty output: no executive dump
    assert len(errors) == 1 and "Target" in errors[0] and words in errors[0]
    for port in range(alg.GetNumberOfOutputPorts()):
        assert alg.GetOutputDataObject(port).GetNumberOfPoints() == 0
    if cls is filters.LagrangeMorphFilter:
        assert _time_steps(alg) is None
    alg.SetInputDataObject(1, contours[1])
    assert alg.GetExecutive().Update() == 1
    assert alg.GetOutputDataObject(0).GetNumberOfPoints() == contours[0].GetNumberOfPoints()
    assert len(errors) == 1


def test_bad_property_value_is_reported_not_raised(contours):
    alg = _connect(filters.LagrangeMorphFilter(), *contours)
    errors = _errors(alg)
    alg.SetElement("rubber band")
    alg.UpdateTimeStep(1.0)
    assert alg.GetOutputDataObject(0).GetNumberOfPoints() == 0
    assert len(errors) == 1 and "element must be one of" in errors[0]


def test_errors_go_to_the_output_window_without_observers(contours):
    window = vtkStringOutputWindow()
    previous = vtkOutputWindow.GetInstance()
    vtkOutputWindow.SetInstance(window)
    try:
        alg = _connect(filters.ModalMatchFilter(), contours[0], vtkPolyData())
        alg.Update()
    finally:
        vtkOutputWindow.SetInstance(previous)
    assert "ModalMatchFilter: Target is empty" in window.GetOutput()


def test_match_outputs_are_the_engine_match(contours):
    alg = _connect(filters.ModalMatchFilter(), *contours)
    alg.Update()
    expected = modalmorph.match(shape_from_polydata(contours[0]), shape_from_polydata(contours[1]))
    matched, lines = alg.GetOutputDataObject(0), alg.GetOutputDataObject(1)
    np.testing.assert_array_equal(_array(matched, "MatchedTarget"), expected.target_index)
    np.testing.assert_allclose(_array(matched, "MatchAffinity"), expected.affinity)
    np.testing.assert_allclose(polydata_points(matched), polydata_points(contours[0]))
    assert matched.GetNumberOfLines() == contours[0].GetNumberOfLines()
    m = expected.n_matched
    assert lines.GetNumberOfLines() == m and lines.GetNumberOfPoints() == 2 * m
    ends = polydata_points(lines)
    pairs = expected.pairs
    np.testing.assert_allclose(ends[:m], polydata_points(contours[0])[pairs[:, 0]])
    np.testing.assert_allclose(ends[m:], polydata_points(contours[1])[pairs[:, 1]])
    cells = lines.GetLines()
    assert cells.GetCellSize(0) == 2


def test_match_filter_options(contours):
    alg = _connect(filters.ModalMatchFilter(), *contours)
    assert not hasattr(alg, "SetSteps")
    alg.SetAssignment("mutual")
    alg.SetMatchModes(6)
    alg.Update()
    expected = modalmorph.match(shape_from_polydata(contours[0]), shape_from_polydata(contours[1]),
                                assignment="mutual", match_modes=6)
    np.testing.assert_array_equal(_array(alg.GetOutputDataObject(0), "MatchedTarget"), expected.target_index)
    # The paper's rule for unmatched nodes reads the radius: a match filter property too.
    alg.SetRefine("none")
    positions = {}
    for radius in (5.0, 60.0):
        alg.SetRadius(radius)
        alg.Update()
        positions[radius] = _array(alg.GetOutputDataObject(0), "MatchedPosition")
        expected = modalmorph.match(shape_from_polydata(contours[0]), shape_from_polydata(contours[1]),
                                    assignment="mutual", match_modes=6, refine="none", radius=radius)
        np.testing.assert_allclose(positions[radius][:, :2], expected.positions)
    assert not np.allclose(positions[5.0], positions[60.0])
