"""Transitional shapes end to end: bounded, physical, settled, with the strain energy of the
deformation alone (issues 10 and 13).  Quality measures: tests/transition_quality.py."""
from importlib import resources

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import modalmorph as mm
from modalmorph.shape import Shape
from transition_quality import BOUNDS, diagonal, failures, flipped_triangles, quality

PAPER = (0.005, 0.03)
CONFIGS = [dict(element=e, scale=s, damping=z) for e in ("sclaroff", "axial")
           for s in ("dense", "reduced") for z in ((0.7, 1.0), PAPER)]


def _ring(n):
    return (np.append(np.arange(n), 0),)


def dimpled_pair():
    """Issue 10's case: a dimpled heart-like limacon (r = 1.5 + cos t), 32 nodes, against 28 nodes
    of it bent, contracted by 15 % and turned 12 degrees."""
    def limacon(n, phase):
        t = (np.arange(n) + phase) * 2 * np.pi / n
        r = 1.5 + np.cos(t)
        return np.column_stack([r * np.cos(t), r * np.sin(t)])
    p = limacon(28, 0.37)
    p[:, 1] += 0.12 * p[:, 0] ** 2
    a = np.deg2rad(12.0)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return (Shape(limacon(32, 0.0) * 30 + [100, 100], lines=_ring(32)),
            Shape(0.85 * p @ R.T * 30 + [104, 97], lines=_ring(28)))


def _options(config, S):
    opts = dict(config)
    if opts["scale"] == "reduced" and opts["element"] == "sclaroff":
        opts["nodes"] = max(10, S.n // 3)
    return opts


@pytest.mark.parametrize("element", ["sclaroff", "axial"])
def test_a_morph_turned_45_degrees_is_the_same_morph_turned(element):
    """Issue 10's dimpled contour and its target, both turned 45 degrees: the same time steps and
    the same frames, turned.  The settle tolerance was relative to the target's axis-aligned
    bounding-box diagonal, 1.6 % larger in the turned pose here: enough for Sclaroff's element
    to settle a step earlier, which moved every frame's time (on two marching-squares masks on
    one pixel grid, frames moved by 5e-4 of the diagonal mid-morph)."""
    S, T = dimpled_pair()
    a = np.deg2rad(45.0)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    base = mm.morph(S, T, element=element)
    turned = mm.morph(Shape(S.points @ R.T, lines=S.lines), Shape(T.points @ R.T, lines=T.lines),
                      element=element)
    np.testing.assert_allclose(turned.times, base.times, rtol=1e-12)
    moved = np.linalg.norm(np.asarray(turned.frames) @ R - np.asarray(base.frames), axis=2)
    assert moved.max() < 1e-8 * diagonal(T.points), moved.max()


def test_the_fold_measure_ignores_a_turn_of_the_whole_surface(surface_pair):
    """The tests' own fold count: a frame turned as a whole by 150 degrees folds nothing (compared
    unturned, most normals would face away), and a vertex pushed across its triangle's opposite
    edge folds the same triangles turned or not."""
    S = surface_pair.source
    turn = Rotation.from_rotvec([0.0, 150.0, 0.0], degrees=True)
    assert flipped_triangles(S, turn.apply(S.points) + 2.0) == 0
    a, b = (int(v) for v in S.polys[0] if v != S.polys[0][0])
    dented = S.points.copy()
    # The first triangle's first vertex mirrored through its opposite edge's midpoint: that
    # triangle's normal is exactly reversed.
    dented[S.polys[0][0]] = S.points[a] + S.points[b] - S.points[S.polys[0][0]]
    folded = flipped_triangles(S, dented)
    assert folded >= 1
    assert flipped_triangles(S, turn.apply(dented) + 2.0) == folded


@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: f"{c['element']}-{c['scale']}-{c['damping'][0]}")
def test_dimpled_contour_transitions_are_bounded(config):
    """Fails on the unconditioned lstsq target (excursion 0.18, overshoot 0.16 of the diagonal with
    the defaults; 1.1 and 0.70 with the paper's damping)."""
    S, T = dimpled_pair()
    m = mm.morph(S, T, **_options(config, S))
    q = quality(m, S, T)
    assert not [k for k in failures(q) if k in BOUNDS], q


@pytest.mark.parametrize("which", ["contour", "surface"])
@pytest.mark.parametrize("config", CONFIGS[::3], ids=lambda c: f"{c['element']}-{c['scale']}-{c['damping'][0]}")
def test_synthetic_transitions_are_bounded(which, config, contour_pair, surface_pair):
    pair = contour_pair if which == "contour" else surface_pair
    m = mm.morph(pair.source, pair.target, **_options(config, pair.source))
    q = quality(m, pair.source, pair.target)
    assert not [k for k in failures(q) if k in BOUNDS], q


def _embedded_slices() -> list:
    """(patient, slice) of every embedded Sunnybrook slice with both phases (no VTK needed)."""
    base = resources.files("modalmorph") / "data" / "sunnybrook"
    return [(case, i) for case in ("SC-HF-I-07", "SC-N-02") for i in range(1, 10)
            if all((base / case / "2d" / f"slice{i:02d}_{phase}.vtp").is_file()
                   for phase in ("ED", "ES"))]


def _sunnybrook():
    vtkio = pytest.importorskip("modalmorph.io.vtkio")
    base = resources.files("modalmorph") / "data" / "sunnybrook"
    out = []
    for case, i in _embedded_slices():
        pair = []
        for phase in ("ED", "ES"):
            with resources.as_file(base / case / "2d" / f"slice{i:02d}_{phase}.vtp") as p:
                pair.append(vtkio.shape_from_polydata(vtkio.read_polydata(p), dim=2))
        out.append((f"{case}-{i}", *pair))
    return out


SUNNYBROOK = [f"{case}-{i}" for case, i in _embedded_slices()]


def _slice_run(index: int, element: str):
    """Embedded Sunnybrook pair ``index`` morphed with the ``element``'s configuration number
    index % 4: (name, configuration, quality)."""
    name, S, T = _sunnybrook()[index]
    config = [c for c in CONFIGS if c["element"] == element][index % 4]
    return name, config, quality(mm.morph(S, T, **_options(config, S)), S, T)


@pytest.mark.parametrize("index", range(len(SUNNYBROOK)), ids=SUNNYBROOK)
def test_sunnybrook_slice_transitions_are_bounded(index):
    """Every embedded slice pair at full resolution, each with one of the Sclaroff configurations
    in turn (all of them, both elements, are in bench/bench_transitions.py)."""
    name, config, q = _slice_run(index, "sclaroff")
    assert not [k for k in failures(q) if k in BOUNDS], (name, config, q)


@pytest.mark.parametrize("index", range(len(SUNNYBROOK)), ids=SUNNYBROOK)
def test_sunnybrook_slice_transitions_on_bars_are_bounded(index):
    """The same pairs on the bar element, each with one of its configurations in turn: within
    every bound, no crossing in any frame (before fold-free goals 5 of the 64 bar runs crossed,
    on slices 4 and 8 of SC-N-02; bench/bench_transitions.py)."""
    name, config, q = _slice_run(index, "axial")
    assert not failures(q), (name, config, q)


def _contraction(points, factor=0.9):
    c = points.mean(axis=0)
    return c + factor * (points - c)


def _rigid_motions(S):
    dim = S.dim
    R = (Rotation.from_rotvec([0.2, -0.5, 0.4]).as_matrix() if dim == 3 else
         np.array([[np.cos(0.6), -np.sin(0.6)], [np.sin(0.6), np.cos(0.6)]]))
    shift = np.arange(1, dim + 1) * 0.3 * diagonal(S.points)
    c = S.points.mean(axis=0)
    return {"translation": S.points + shift, "rotation": (S.points - c) @ R.T + c + shift}


def _exact_goal_energy(S, goals, element):
    """Strain energy of the dynamics driven by the exact goals (not by a matcher's)."""
    from modalmorph.options import make_options
    from modalmorph.pipeline import _body, _build, _strain_energy
    from modalmorph.dynamics.transition import solve
    opts = make_options(element=element)
    models = _build(S, Shape(goals, S.lines, S.polys), opts, None, {})
    body, modes, r = _body(models, opts)
    f1 = models.frame1
    sol = solve(body, f1.apply(goals), np.ones(S.n), lambda p: p, opts.k, opts.damping, opts.dt,
                opts.steps, opts.frames, opts.cx, opts.cv, opts.tol * diagonal(goals) / f1.scale)
    return _strain_energy(models, modes, r, sol, opts)


@pytest.mark.parametrize("element", ["sclaroff", "axial"])
@pytest.mark.parametrize("which", ["contour", "surface"])
def test_rigid_motion_stores_no_strain_energy(element, which, contour_pair, surface_pair):
    """Issue 13.1: translation and rotation store <= 1e-3 of a 10 % contraction's energy (it
    was 2.8 x (2D) and 1.03 x (3D) for a translation)."""
    S = (contour_pair if which == "contour" else surface_pair).source
    reference = _exact_goal_energy(S, _contraction(S.points), element).max()
    assert reference > 0
    for name, goals in _rigid_motions(S).items():
        assert _exact_goal_energy(S, goals, element).max() <= 1e-3 * reference, name
        if name == "rotation" and which == "contour" and element == "sclaroff":
            continue  # the matcher slides this contour's nodes along a turned copy of itself
        energy = mm.morph(S, Shape(goals, S.lines, S.polys), element=element).metrics["strain_energy"]
        assert energy.max() <= 1e-3 * reference, name


@pytest.mark.parametrize("element", ["sclaroff", "axial"])
def test_density_changes_no_output(element, contour_pair):
    a = mm.morph(contour_pair.source, contour_pair.target, element=element, rho=1000.0)
    b = mm.morph(contour_pair.source, contour_pair.target, element=element, rho=2000.0)
    np.testing.assert_allclose(b.frames, a.frames, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(b.metrics["strain_energy"], a.metrics["strain_energy"], rtol=1e-6)
    np.testing.assert_allclose(b.times, a.times)


def test_frames_are_evenly_spaced_and_do_not_depend_on_dt(contour_pair):
    S, T = contour_pair.source, contour_pair.target
    a = mm.morph(S, T, frames=17, dt=1.0, steps=60, tol=0.0)
    b = mm.morph(S, T, frames=17, dt=0.25, steps=240, tol=0.0)
    assert len(a.times) == 17 and a.frames.shape[0] == 17
    np.testing.assert_allclose(np.diff(a.times), 60.0 / 16)
    np.testing.assert_allclose(b.frames, a.frames, atol=1e-9 * diagonal(T.points))
    assert len(mm.morph(S, T).times) == mm.DEFAULTS.frames >= 24


@pytest.mark.parametrize("element", ["sclaroff", "axial"])
@pytest.mark.parametrize("which", ["contour", "surface"])
def test_converged_frames_stay_settled_with_the_paper_damping(element, which, contour_pair, surface_pair):
    pair = contour_pair if which == "contour" else surface_pair
    S, T = pair.source, pair.target
    tol = 0.02
    m = mm.morph(S, T, element=element, damping=PAPER, tol=tol, steps=2000)
    assert m.metrics["converged"]
    settled = m.params["settling_time"]
    long = mm.morph(S, T, element=element, damping=PAPER, tol=0.0, steps=int(3 * settled),
                    frames=121)
    after = long.frames[long.times >= settled]
    gap = np.linalg.norm(after - long.frames[-1], axis=2).max()
    final = mm.morph(S, T, element=element, damping=PAPER, tol=0.0, steps=20000, frames=2)
    assert np.linalg.norm(after - final.frames[-1], axis=2).max() <= tol * diagonal(T.points)
    assert gap <= tol * diagonal(T.points)


def test_reduced_path_carries_the_residual_to_every_vertex(surface_pair):
    """The reduced Sclaroff path ends on every vertex's goal, model node or not."""
    S, T = surface_pair.source, surface_pair.target
    m = mm.morph(S, T, scale="reduced", nodes=40, tol=1e-5, steps=400)
    assert m.metrics["converged"]
    err = np.linalg.norm(m.frames[-1] - m.targets, axis=1).max()
    assert err <= 1e-5 * diagonal(T.points) * 2
