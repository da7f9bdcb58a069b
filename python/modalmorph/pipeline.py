"""The public entry points :func:`match` and :func:`morph`: shapes in, correspondences and
transitional shapes out.  Everything here is orchestration; the numerics live in the modules it
calls."""
from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Callable, Iterator, Optional

import numpy as np
from scipy.spatial import cKDTree

from .cells import CellLocator
from .fem.axial import bar_edges, bar_matrices, bar_parts
from .correspond.candidates import DENSE_AFFINITY_LIMIT, candidate_match
from .dynamics.energy import modal_energy, stiffness_energy
from .dynamics.transition import Body, GoalFit, Transition, fit_goals, motion
from .dynamics.quality import frame_metrics, warn_folds
from .errors import ModalMorphError
from .geometry import Frame, fit_similarity, frame_of, mean_spacing, turn_free_diagonal
from .plane import planar
from .correspond.matching import ModalMatch, modal_match
from .fem.modes import GaussianProblem, Modes, gaussian_modes, gaussian_problem, truss_modes
from .materials import Material
from .options import Options, make_options, stage_key
from .fem.reduced import farthest_point_sample, interpolate
from .results import Match, Morph
from .scale import Plan, check_dense, plan as plan_scale
from .shape import Shape, as_shape, check_sampling, infer_dim, real_array
from .threads import blas_threads_for
from .correspond.unmatched import node_targets
from .correspond.foldfree import fold_free_goals
from .correspond.refine import DEFORMATION_MODES
from .correspond.vertices import INFORMATIVE_OBJECTIVE, refined_vertices

Progress = Optional[Callable[[float, str], None]]

#: Largest Sclaroff model (nodes x dim) solved densely; beyond it the eigensolve alone takes
#: minutes and gigabytes, so the engine refuses with a message (see :mod:`modalmorph.scale`).
DENSE_SCLAROFF_DOF_LIMIT = 9000


@dataclass
class _Models:
    """Both shapes, their normalising frames, and their modes.

    X1, X2 are the model nodes in normalised coordinates: every vertex, or on the reduced
    Sclaroff path the vertices ``nodes1`` / ``nodes2`` sampled from them.  ``sigma`` and
    ``sigma2`` are the Gaussian widths of the source and target models in their own normalised
    units (None for bars).  ``modes2`` holds the target's lowest modes only, those the matching
    compares (see :func:`_build`); on the reduced Sclaroff path so does ``modes1``, the source's
    modes the matching and the refinement read, and the dynamics read :attr:`dynamics_modes`.
    ``truss1`` is the source's sparse (K, M) on the bar paths; ``material`` the models';
    ``problem1`` the source's eigenproblem on the reduced Sclaroff path, kept for that full solve.
    """

    source: Shape
    target: Shape
    frame1: Frame
    X1: np.ndarray
    X2: np.ndarray
    modes1: Modes
    modes2: Modes
    sigma: Optional[float]
    plan: Plan
    sigma2: Optional[float] = None
    frame2: Optional[Frame] = None
    nodes1: Optional[np.ndarray] = None
    nodes2: Optional[np.ndarray] = None
    truss1: Optional[tuple] = None
    material: Optional[Material] = None
    problem1: Optional[GaussianProblem] = None

    @cached_property
    def dynamics_modes(self) -> Modes:
        """The source's modes as the dynamics read them: every mode.  That is ``modes1`` except on
        the reduced Sclaroff path, whose ``modes1`` holds only the lowest modes (computed without
        the rest: a subset eigensolve and no coefficients of the others), so a match alone never
        pays for the rest; they are solved here on first use, from the model built for those."""
        if self.nodes1 is None:
            return self.modes1
        return gaussian_modes(self.X1, self.sigma, self.material, problem=self.problem1)

    @cached_property
    def target_cells(self) -> CellLocator:
        """A locator of the target's cells (input unit), built once per model: the goals and the
        frame metrics of every re-solve query it."""
        return CellLocator(self.target)

    def source_nodes(self) -> np.ndarray:
        """Source vertex index of every model node."""
        return np.arange(self.source.n) if self.nodes1 is None else self.nodes1

    def target_nodes(self) -> np.ndarray:
        """Target vertex index of every model node."""
        return np.arange(self.target.n) if self.nodes2 is None else self.nodes2


def _points_of(obj, name: str) -> np.ndarray:
    return real_array(obj.points if isinstance(obj, Shape) else obj, name)


def _in_dim(obj, dim: int, name: str) -> Shape:
    if isinstance(obj, Shape):
        return as_shape(Shape(obj.points[:, :dim], obj.lines, obj.polys), name=name)
    pts = _points_of(obj, name)
    return as_shape(pts[:, :dim] if pts.ndim == 2 else pts, name=name)


def prepare_shapes(source, target, dim: Optional[int] = None) -> tuple[Shape, Shape]:
    """Validated source and target in one common dimension (constant z counts as 2D)."""
    p1, p2 = _points_of(source, "source"), _points_of(target, "target")
    for p, name in ((p1, "source"), (p2, "target")):
        if p.size == 0:
            raise ModalMorphError(f"{name} is empty: it has no points")
        if p.ndim != 2 or p.shape[1] not in (2, 3):
            raise ModalMorphError(f"{name}: points must be an (n, 2) or (n, 3) array, got shape {p.shape}")
    d1, d2 = infer_dim(p1, dim), infer_dim(p2, dim)
    if d1 != d2:
        raise ModalMorphError(f"the source is {d1}D and the target {d2}D; give two contours or two "
                              "surfaces (dim=2 takes both into their common plane, or projects them "
                              "onto x, y when they share none)")
    return _in_dim(source, d1, "source"), _in_dim(target, d1, "target")


def _modes(shape: Shape, X: np.ndarray, opts: Options, sigma: Optional[float],
           plan: Plan, count: Optional[int] = None,
           problem: Optional[GaussianProblem] = None) -> tuple[Modes, Optional[tuple]]:
    """The model's modes, and for bars its sparse (K, M) (the residual vector's eigenvalue and
    the strain energy are computed from them).  ``count`` asks for the lowest modes only (all when
    None); the reduced bar path computes its plan's count.  ``problem``: the Sclaroff model's
    eigenproblem when the caller keeps it (:func:`_sclaroff_problem`)."""
    material = opts.material_value
    if opts.element == "sclaroff":
        if problem is None:
            problem = _sclaroff_problem(X, opts, sigma)
        # The Gaussian coefficients interpolate the modes off the nodes: the reduced path's need.
        return gaussian_modes(X, sigma, material, count, coefficients=plan.nodes is not None,
                              problem=problem), None
    if plan.modes is None:
        check_dense((X.shape[0],), X.shape[1], "axial")
    edges = bar_edges(Shape(X, shape.lines, shape.polys))
    K, M = bar_matrices(X, edges, material, opts.mass)
    modes = (truss_modes(X, K, M, count=count, dense=True) if plan.modes is None
             else truss_modes(X, K, M, count=plan.modes))
    modes = replace(modes, info=dict(modes.info, bars=int(len(edges)),
                                     bar_parts=bar_parts(X.shape[0], edges)))
    return modes, (K, M)


def _sclaroff_problem(X: np.ndarray, opts: Options, sigma: float) -> GaussianProblem:
    """Sclaroff's model of the nodes X (normalised) as its elastic eigenproblem, once its size is
    checked against :data:`DENSE_SCLAROFF_DOF_LIMIT`."""
    check_dense((X.shape[0],), X.shape[1], "sclaroff", DENSE_SCLAROFF_DOF_LIMIT)
    return gaussian_problem(X, sigma, opts.material_value)


def check_stiff(modes: Modes, role: str, element: str) -> None:
    """Refuse a model with a mechanism: a first elastic eigenvalue that is zero (below 1e-10 of the
    largest computed), i.e. a deformation that costs no strain energy.  The morph's time unit and loaded
    frequencies are set by that eigenvalue, so it would otherwise divide by zero."""
    values = modes.values
    first = values[modes.elastic[0]] if modes.elastic.size else 0.0
    parts = int(modes.info.get("bar_parts", 1))
    if parts > 1:
        raise ModalMorphError(
            f"the {role}'s {element} model is a mechanism: its mesh has {parts} disconnected parts, "
            "and bars along its edges cannot hold them together (each moves freely against the "
            "others); use element='sclaroff', whose element couples every node, or keep one part "
            "(vtkPolyDataConnectivityFilter, ParaView: Connectivity; label images: the default "
            "largest component)")
    if not first > 1e-10 * float(np.max(np.abs(values))):
        fix = ("bars on an open mesh, on a mesh of quads or on flat patches (a vertex whose bars "
               "all lie in one plane moves off it freely, as on a voxel-face surface exported "
               "without smoothing) can be one: use element='sclaroff', triangulate the mesh "
               "(vtkTriangleFilter, ParaView: Triangulate) or smooth it "
               "(vtkWindowedSincPolyDataFilter, ParaView: Smooth)" if element == "axial"
               else "check the shape for disconnected or collapsed parts")
        raise ModalMorphError(f"the {role}'s {element} model is a mechanism: its first elastic "
                              f"eigenvalue is zero (a deformation without strain energy); {fix}")


def wanted_match_modes(dim: int, element: str) -> int:
    """Low-order modes compared by default: enough to tell nodes apart, few enough to be stable
    under resampling and deformation (measured on the synthetic pairs, see the README)."""
    return 24 if (element == "sclaroff" and dim == 3) else 32


def default_match_modes(modes1: Modes, modes2: Modes, dim: int, element: str) -> int:
    """:func:`wanted_match_modes`, or as many as both models have elastic modes."""
    available = min(modes1.elastic.size, modes2.elastic.size)
    return int(max(1, min(available, wanted_match_modes(dim, element))))


def _tick(progress: Progress, fraction: float, message: str) -> None:
    if progress is not None:
        progress(float(fraction), message)


def _build(S: Shape, T: Shape, opts: Options, progress: Progress, timings: dict,
           matching_only: bool = False) -> _Models:
    """Both models and their modes, from shapes validated by :func:`prepare_shapes`.
    ``matching_only``: the models serve the modal matching alone (:func:`_gaussian_start`), so the
    source too gets only the lowest modes the matching reads, as the target does."""
    t0 = time.perf_counter()
    f1, f2 = frame_of(S.points), frame_of(T.points)
    X1, X2 = f1.apply(S.points), f2.apply(T.points)
    plan = plan_scale(S.n, T.n, S.dim, opts.element, opts.scale, opts.nodes)
    nodes1 = nodes2 = None
    if plan.nodes is not None:
        nodes1, nodes2 = farthest_point_sample(X1, plan.nodes), farthest_point_sample(X2, plan.nodes)
        X1, X2 = X1[nodes1], X2[nodes2]
    check_sampling(X1.shape[0], X2.shape[0])
    sigma = sigma2 = None
    if opts.element == "sclaroff":
        # A user sigma is in the input's unit, the same width for both shapes: each model gets it
        # in its own normalised unit.  The default is one multiple of the spacing in both.
        if opts.sigma is not None:
            sigma, sigma2 = opts.sigma / f1.scale, opts.sigma / f2.scale
        else:
            sigma = sigma2 = opts.sigma_factor * max(mean_spacing(X1), mean_spacing(X2))
    timings["model"] = time.perf_counter() - t0
    _tick(progress, 0.05, "source modes")
    t0 = time.perf_counter()
    # Only the matching reads the target's modes, its lowest elastic ones: the rigid ones (3 or 6)
    # and those are computed (the eigenvectors are most of a dense eigensolve's work).  On the
    # reduced Sclaroff path the source's too, with the refinement's deformation modes; the
    # dynamics compute every mode when they run (_Models.dynamics_modes).
    dim = X2.shape[1]
    rigid = dim * (dim + 1) // 2
    match_count = opts.match_modes or wanted_match_modes(dim, opts.element)
    if matching_only:
        lowest = rigid + match_count
    else:
        lowest = (rigid + max(match_count, DEFORMATION_MODES)
                  if opts.element == "sclaroff" and plan.nodes is not None else None)
    problem1 = None if lowest is None else _sclaroff_problem(X1, opts, sigma)
    modes1, truss1 = _modes(S, X1, opts, sigma, plan, count=lowest, problem=problem1)
    _tick(progress, 0.35, "target modes")
    modes2, _ = _modes(T, X2, opts, sigma2, plan, count=rigid + match_count)
    timings["modes"] = time.perf_counter() - t0
    for modes, role in ((modes1, "source"), (modes2, "target")):
        check_stiff(modes, role, opts.element)
    return _Models(S, T, f1, X1, X2, modes1, modes2, sigma, plan, sigma2, f2, nodes1, nodes2, truss1,
                   opts.material_value, problem1)


def _match(models: _Models, opts: Options, progress: Progress, timings: dict) -> tuple[Match, ModalMatch]:
    _tick(progress, 0.65, "modal matching")
    t0 = time.perf_counter()
    count = opts.match_modes or default_match_modes(models.modes1, models.modes2, models.X1.shape[1],
                                                    opts.element)
    mm, objective = _modal_matching(models, count, opts)
    m = mm.target_index >= 0
    if np.count_nonzero(m) < models.X1.shape[1] + 1:
        raise ModalMorphError(f"only {int(np.count_nonzero(m))} nodes could be matched; the shapes "
                              "are too different for modal matching (try more match_modes, a larger "
                              "max_affinity, or assignment='global')")
    target_index = _vertex_index(models, mm.target_index)
    src, dst = models.source_nodes(), models.target_nodes()
    # Vertices that are not model nodes take the affinity of their nearest model node.
    nearest = cKDTree(models.source.points[src]).query(models.source.points)[1]
    aff = mm.affinity[nearest]
    sim = fit_similarity(models.source.points[src[m]], models.target.points[dst[mm.target_index[m]]])
    info = dict(mm.info, modal_objective=objective,
                sigma=None if models.sigma is None else models.sigma * models.frame1.scale,
                target_sigma=None if models.sigma2 is None else models.sigma2 * models.frame2.scale,
                source_modes=_mode_info(models.modes1), target_modes=_mode_info(models.modes2),
                scale=models.plan.to_dict(), matcher=mm.info.get("matcher", "dense affinity"))
    if models.nodes1 is not None:
        info.update(source_nodes=models.nodes1.tolist(), target_nodes=models.nodes2.tolist())
    match = Match(target_index=target_index, affinity=aff, rotation=sim.rotation,
                  scale=sim.scale, translation=sim.translation, info=info)
    match = _vertex_matches(models, match, opts, registration_start(models, match, mm, opts))
    timings["matching"] = time.perf_counter() - t0
    return match, mm


def _modal_matching(models: _Models, count: int, opts: Options) -> tuple[ModalMatch, Optional[float]]:
    """The modal matching of the models' nodes on ``count`` modes (the dense affinity while it is
    small enough, else :func:`modalmorph.correspond.candidates.candidate_match`) and its objective,
    the mean finite affinity of each source node to its partner (None when none is finite)."""
    dense = models.X1.shape[0] * models.X2.shape[0] <= DENSE_AFFINITY_LIMIT
    mm = (modal_match if dense else candidate_match)(models.X1, models.X2, models.modes1,
                                                      models.modes2, count, opts.assignment,
                                                      opts.max_affinity)
    finite = mm.affinity[np.isfinite(mm.affinity)]
    return mm, float(np.mean(finite)) if finite.size else None


def _gaussian_start(models: _Models, opts: Options) -> RegistrationStart:
    """The registration's start for a pair of bar contours whose own modal matches are
    uninformative: the modal matching of Sclaroff's element on the same shapes (its models built
    with the same options); contours only, so the 3D spin rule never applies to it.

    On contours the truss's modal objective is 0.58-1.13 (uninformative), so its registration
    started from the given orientation, which a turn of 20-30 degrees defeats: 7 of the 31 drawn
    real contours of ``bench/bench_sweep.py --seed 2026`` and ``--seed 7`` ended at precision
    0.02 or less where Sclaroff's element had 0.81-1.00.  The Gaussian element's modal matches
    are the descriptor of Sclaroff and Pentland's method; as the bars' start they lift those
    contours and the bench's five from a precision sum of 26.9 to 32.6, and the 37 contours of
    seeds 11 and 23, drawn afterwards, from 27.1 to 33.8 with no loss above 0.05
    (docs/correspondence.md, *Bars on turned near-circular contours*).  Surfaces keep the given
    orientation: there the same start traded gains on lofted LVs for spun CAP epicardia (the
    bench's 4 surfaces and 46 drawn ones: precision sum 41.2 -> 41.0).
    """
    # scale='auto': the descriptor takes the reduced path where a dense Gaussian model would be
    # refused, whatever the bars were asked for (their own path is unaffected).
    options = make_options(**dict(opts.to_dict(), element="sclaroff", scale="auto"))
    gaussian = _build(models.source, models.target, options, None, {}, matching_only=True)
    count = default_match_modes(gaussian.modes1, gaussian.modes2, gaussian.X1.shape[1], "sclaroff")
    mm, objective = _modal_matching(gaussian, count, options)
    given = None if mm.given_index is None else _vertex_index(gaussian, mm.given_index)
    return RegistrationStart(_vertex_index(gaussian, mm.target_index),
                             float("inf") if objective is None else objective, given, spin=False,
                             gaussian=True)


def _vertex_index(models: _Models, node_index: np.ndarray) -> np.ndarray:
    """Model-node matches (source node -> target node, -1 unmatched) as vertex indices: on the
    reduced path only the model nodes are matched."""
    src, dst = models.source_nodes(), models.target_nodes()
    m = node_index >= 0
    target_index = np.full(models.source.n, -1, dtype=np.int64)
    target_index[src[m]] = dst[node_index[m]]
    return target_index


def _radius(models: _Models, opts: Options) -> float:
    """The paper's neighbourhood radius for unmatched nodes, input unit (default 2 x the target
    model's mean node spacing)."""
    return opts.radius if opts.radius is not None else 2.0 * mean_spacing(models.target.points[models.target_nodes()])


@dataclass(frozen=True)
class RegistrationStart:
    """Where the refinement starts (:func:`registration_start`), in the form of
    :func:`modalmorph.correspond.vertices.refined_vertices`'s arguments.

    Attributes
    ----------
    index : (n1,) int array
        Modal matches, source vertex -> target vertex (-1 unmatched).
    objective : float or None
        Their matching's objective (None: none finite).
    given : (n1,) int array or None
        When a turned start won that matching: the matches of its run from the given
        orientation; else None.
    spin : bool
        Whether that turned start spun the source about an axis of near-symmetry.
    gaussian : bool
        Whether the matches are Sclaroff's element's for a bar model (:func:`_gaussian_start`).
    """

    index: np.ndarray
    objective: Optional[float]
    given: Optional[np.ndarray]
    spin: bool
    gaussian: bool = False


def registration_start(models: _Models, match: Match, modal: ModalMatch, opts: Options) -> RegistrationStart:
    """The refinement's start for the modal matching ``modal`` of ``models`` (``match``: it as
    vertex matches): its own matches, or for a pair of bar contours whose matches are
    uninformative (objective above :data:`INFORMATIVE_OBJECTIVE`) Sclaroff's element's
    (:func:`_gaussian_start`)."""
    objective = match.info.get("modal_objective")
    if (opts.element == "axial" and opts.refine != "none" and models.X1.shape[1] == 2
            and objective is not None and objective > INFORMATIVE_OBJECTIVE):
        try:
            return _gaussian_start(models, opts)
        except ModalMorphError:
            # A Gaussian model the bars' shapes cannot carry (e.g. too few modal matches): the
            # bars' registration then starts from the given orientation, as it would without it.
            pass
    given = None if modal.given_index is None else _vertex_index(models, modal.given_index)
    # The candidate matcher of large shapes reports no orientation (and no given matches).
    return RegistrationStart(match.target_index, objective, given,
                             bool(modal.info.get("orientation", {}).get("spin", False)))


def _vertex_matches(models: _Models, match: Match, opts: Options, start: RegistrationStart) -> Match:
    """``match`` with every vertex's MatchedPosition and MatchConfidence: the modal-CPD
    registration (:mod:`modalmorph.correspond.refine`) from ``start`` projected onto the
    target's cells, or with ``refine='none'`` the paper's targets (:func:`node_targets`)."""
    S, T = models.source, models.target
    if opts.refine == "none":
        positions, _ = node_targets(S.points, T.points, match.target_index, _radius(models, opts))
        return replace(match, positions=positions, confidence=(match.target_index >= 0).astype(float))
    vm = refined_vertices(S, T, models.frame1, models.modes1, start.index,
                          models.X1 if models.nodes1 is not None else None, models.sigma,
                          start.objective, start.given, start.spin)
    refine_info = vm.info if not start.gaussian else dict(
        vm.info, start=f"{vm.info['start']}, of Sclaroff's element (the bars' are uninformative)",
        start_objective=start.objective)
    sim = fit_similarity(S.points, vm.positions)
    return replace(match, target_index=vm.target_index, rotation=sim.rotation, scale=sim.scale,
                   translation=sim.translation, positions=vm.positions, confidence=vm.confidence,
                   info=dict(match.info, refine=refine_info))


def confident(match: Match, source_points: np.ndarray, min_confidence: float) -> Match:
    """``match`` with the matches below ``min_confidence`` undone (target index -1).

    Parameters
    ----------
    match : Match
        A refined match (every vertex matched) or the paper's (``refine='none'``: confidence 1
        where matched, 0 elsewhere, so no threshold in [0, 1] changes it).
    source_points : (n1, dim) array
        The source's vertices, input unit.
    min_confidence : float
        The threshold, 0-1; 0 keeps every match.

    Returns
    -------
    Match
        The same positions and confidences; its similarity refitted to the matches kept (kept as
        it was when at most ``dim`` of them are left).  Cheap, so a threshold dragged in a front
        end re-applies it without solving the matching again (:class:`Morpher`).
    """
    undone = match.confidence < min_confidence
    if not np.any(undone & (match.target_index >= 0)):
        return match
    target_index = np.where(undone, -1, match.target_index)
    kept = target_index >= 0
    if np.count_nonzero(kept) <= source_points.shape[1]:
        return replace(match, target_index=target_index)
    sim = fit_similarity(source_points[kept], match.positions[kept])
    return replace(match, target_index=target_index, rotation=sim.rotation, scale=sim.scale,
                   translation=sim.translation)


def _mode_info(modes: Modes) -> dict:
    return dict(modes.info, count=modes.count)


def _same_shape(a: Shape, b: Shape) -> bool:
    """Whether two shapes have equal points and cells (exact: a re-solve must not be stale)."""
    return (a.points.shape == b.points.shape and np.array_equal(a.points, b.points)
            and _same_cells(a.lines, b.lines) and _same_cells(a.polys, b.polys))


def _same_cells(a: tuple, b: tuple) -> bool:
    """Whether two cell lists are equal, compared as their sizes and their indices end to end
    (one comparison, not one per cell)."""
    if a is b:
        return True
    if len(a) != len(b):
        return False
    if not a:
        return True
    sizes_a, sizes_b = (np.fromiter((len(c) for c in cells), np.int64, len(cells)) for cells in (a, b))
    return bool(np.array_equal(sizes_a, sizes_b) and np.array_equal(np.concatenate(a), np.concatenate(b)))


class Morpher:
    """Matches and morphs, re-solving only the stages whose inputs changed since its last call.

    An interactive front end (a ParaView filter whose property is dragged, a Slicer panel) keeps
    one Morpher: when only dynamics options change (``damping``, ``k``, ``frames``, ...) the
    models, their modes and the correspondence of the previous call are reused (and, unless
    ``modes_fraction`` changed, the goals' fit, :class:`modalmorph.dynamics.transition.GoalFit`);
    when only ``min_confidence`` changes, the correspondence and the goals' fit are (the threshold
    is re-applied, :func:`confident`); and when only matching options change, the models are.  A
    stage is reused only if both shapes are equal to the previous ones (points and cells compared
    exactly, so a shape edited in place is seen) and so are the options it and the stages before
    it read (:data:`modalmorph.options.STAGE_OPTIONS`).  The results are those of a fresh
    :func:`morph`: every stage is deterministic.  The stages reused are absent from the result's
    ``timings``.
    """

    def __init__(self) -> None:
        self._shapes: Optional[tuple[Shape, Shape]] = None
        self._model_key: Optional[tuple] = None
        self._models: Optional[_Models] = None
        self._match_key: Optional[tuple] = None
        self._match: Optional[tuple[Match, ModalMatch]] = None
        self._confident: Optional[tuple[float, Match]] = None
        self._fit_key: Optional[tuple] = None
        self._fit: Optional[tuple[GoalFit, float]] = None

    def _models_for(self, S: Shape, T: Shape, opts: Options, progress: Progress, timings: dict,
                    prepared: float) -> _Models:
        """The models of the prepared shapes S and T (``prepared``: seconds their preparation
        took, added to the model stage's time when the models are built)."""
        key = stage_key(opts, "model")
        same = (self._models is not None and key == self._model_key
                and _same_shape(S, self._shapes[0]) and _same_shape(T, self._shapes[1]))
        if not same:
            # Freed before the new models are built.
            self._models = self._match = self._confident = self._fit = None
            models = _build(S, T, opts, progress, timings)
            self._shapes, self._model_key, self._models = (S, T), key, models
            timings["model"] += prepared
        return self._models

    def _match_for(self, models: _Models, opts: Options, progress: Progress,
                   timings: dict) -> tuple[Match, ModalMatch]:
        key = stage_key(opts, "matching")
        if self._match is None or key != self._match_key:
            self._match = self._confident = self._fit = None
            self._match, self._match_key = _match(models, opts, progress, timings), key
        # The threshold changes neither the matched positions nor their confidences, so the
        # goals' fit stays.
        result, mm = self._match
        if self._confident is None or opts.min_confidence != self._confident[0]:
            t0 = time.perf_counter()
            self._confident = (opts.min_confidence,
                               confident(result, models.source.points, opts.min_confidence))
            timings["matching"] = timings.get("matching", 0.0) + time.perf_counter() - t0
        return self._confident[1], mm

    @contextlib.contextmanager
    def _solving(self, source, target, opts: Options, progress: Progress,
                 timings: dict) -> Iterator[_Models]:
        """The shapes prepared and their models (:meth:`_models_for`), with the block that solves
        from them run under :func:`modalmorph.threads.blas_threads_for` the pair's size."""
        t0 = time.perf_counter()
        S, T = prepare_shapes(source, target, opts.dim)
        with blas_threads_for(max(S.n, T.n)):
            yield self._models_for(S, T, opts, progress, timings, time.perf_counter() - t0)

    def match(self, source, target, progress: Progress = None, **options) -> Match:
        """:func:`match`, reusing the models of the previous call when they still apply."""
        opts = make_options(**options)
        timings: dict = {}
        plane, source, target = planar(source, target, opts.dim)
        with self._solving(source, target, opts, progress, timings) as models:
            result, _ = self._match_for(models, opts, progress, timings)
        _tick(progress, 1.0, "done")
        result = replace(result, info=dict(result.info, timings=timings, params=opts.to_dict()))
        return result if plane is None else plane.match(result)

    def morph(self, source, target, progress: Progress = None, **options) -> Morph:
        """:func:`morph`, reusing the models and the correspondence of the previous call when
        they still apply."""
        opts = make_options(**options)
        timings: dict = {}
        plane, source, target = planar(source, target, opts.dim)
        with self._solving(source, target, opts, progress, timings) as models:
            result, mm = self._match_for(models, opts, progress, timings)
            # The goals' fit reads the models, the correspondence and modes_fraction only: a
            # change of the motion's options (damping, k, ...) re-solves from it.
            key = (opts.modes_fraction,)
            if key != self._fit_key:
                self._fit, self._fit_key = None, key
            morph, self._fit = _transition(models, result, mm, opts, progress, timings, self._fit)
        return morph if plane is None else plane.morph(morph)


def validated_pair(source, target, dim: Optional[int] = None) -> tuple[Shape, Shape]:
    """:func:`prepare_shapes`, for a pair on one oblique plane too (:mod:`modalmorph.plane`):
    validated in the plane's coordinates and returned in world coordinates."""
    plane, source, target = planar(source, target, dim)
    if plane is None:
        return prepare_shapes(source, target, dim)
    S, T = prepare_shapes(source, target, 2)
    return plane.world_shape(S), plane.world_shape(T)


def match(source, target, progress: Progress = None, **options) -> Match:
    """Modal matching of two shapes.

    Parameters
    ----------
    source, target : Shape or (n, 2|3) array-like
        The shapes, in one length unit; node counts may differ.
    progress : callable, optional
        ``progress(fraction, message)`` is called as the stages advance.
    **options
        Engine options, see :class:`modalmorph.options.Options`.

    Returns
    -------
    Match
    """
    return Morpher().match(source, target, progress, **options)


def morph(source, target, progress: Progress = None, **options) -> Morph:
    """Transitional shapes from ``source`` to ``target`` by Lagrange's equation.

    Parameters and options as for :func:`match`, plus the dynamics options (``modes_fraction``,
    ``damping``, ``k``, ``cx``, ``cv``, ``dt``, ``steps``, ``tol``).  To re-solve as options change
    (interactively), keep a :class:`Morpher`.

    Returns
    -------
    Morph
        Frames in the source's unit; frame 0 is the initial state (the source when cx = 0).
    """
    return Morpher().morph(source, target, progress, **options)


def _transition(models: _Models, result: Match, mm: ModalMatch, opts: Options, progress: Progress,
                timings: dict, fitted: Optional[tuple[GoalFit, float]] = None) -> tuple[Morph, tuple]:
    """The dynamics and the frames' metrics, from the models and their correspondence; and the
    goals' fit with the unmatched nodes' radius, ``fitted``, that a re-solve with the same
    modes_fraction (and models and correspondence) may pass back (computed when None)."""
    _tick(progress, 0.75, "dynamics")
    t0 = time.perf_counter()
    S, T, f1 = models.source, models.target, models.frame1
    body, modes, r = _body(models, opts)
    if fitted is None:
        fitted = _fit_goals(models, result, mm, opts, body)
    fit, radius = fitted
    sol = motion(body, fit, opts.k, tuple(opts.damping), opts.dt, opts.steps, opts.frames, opts.cx,
                 opts.cv, opts.tol * turn_free_diagonal(models.frame2, T.dim) / f1.scale,
                 reduced=models.nodes1 is not None)
    frames = f1.undo(sol.frames)
    if not np.all(np.isfinite(frames)):
        raise ModalMorphError("the integration produced non-finite shapes; lower k or dt")
    timings["dynamics"] = time.perf_counter() - t0
    _tick(progress, 0.95, "metrics")
    t0 = time.perf_counter()
    metrics = frame_metrics(frames, S, T, _strain_energy(models, modes, r, sol, opts),
                            target_cells=models.target_cells)
    metrics.update(matched=result.n_matched, converged=sol.settling.converged)
    timings["metrics"] = time.perf_counter() - t0
    params = opts.to_dict()
    params.update(retained_modes=r, model_modes=modes.count, radius=radius, scale_used=models.plan.path,
                  nodes_used=models.plan.nodes, sigma=result.info["sigma"],
                  target_sigma=result.info["target_sigma"],
                  settling_time=sol.settling.time, time_unit="1/omega_1 (fundamental elastic mode)",
                  **sol.info)
    warn_folds(metrics)
    _tick(progress, 1.0, "done")
    return Morph(frames=frames, times=sol.times, match=result, targets=f1.undo(sol.goals),
                 metrics=metrics, params=params, timings=timings), fitted


def _fit_goals(models: _Models, result: Match, mm: ModalMatch, opts: Options,
               body: Body) -> tuple[GoalFit, float]:
    """The goals' fit (:func:`modalmorph.dynamics.transition.fit_goals`) and the unmatched
    nodes' radius."""
    S, T, f1 = models.source, models.target, models.frame1
    goals, confidence, radius = _goals(models, result, mm, opts)

    # One locator of the target's cells for the goals and the metrics; closest points commute
    # with the normalising frame (a shift and a uniform scale).
    target_cells = models.target_cells

    def on_target(points: np.ndarray) -> np.ndarray:
        return f1.apply(target_cells.query(f1.undo(points)).points)

    # Goals on the target's cells are made fold-free; the paper's goals (refine='none': matched
    # target nodes and neighbourhood means, not on the cells) are kept as the paper defines them.
    def fold_free(points: np.ndarray, weights: np.ndarray) -> np.ndarray:
        return f1.apply(fold_free_goals(S, T, f1.undo(points), weights, target_cells))

    fit = fit_goals(body, f1.apply(goals), confidence, on_target,
                    untangle=None if opts.refine == "none" else fold_free)
    return fit, radius


def _goals(models: _Models, match: Match, mm: ModalMatch,
           opts: Options) -> tuple[np.ndarray, np.ndarray, float]:
    """Goal of every source vertex (input unit; NaN where none is known), its confidence in
    [0, 1], and the unmatched nodes' neighbourhood radius.

    Refined (default): every vertex's matched position on the target and its confidence.
    ``refine='none'``: the paper's rule at the model nodes (the matched target node, else the
    neighbourhood estimate, :func:`node_targets`), weight 1; no goal elsewhere.
    """
    radius = _radius(models, opts)
    if opts.refine != "none":
        return match.positions, match.confidence, radius
    S, T = models.source, models.target
    nodes = models.source_nodes()
    goals = np.full(S.points.shape, np.nan)
    goals[nodes], _ = node_targets(S.points[nodes], T.points[models.target_nodes()], mm.target_index,
                                   radius)
    confidence = np.zeros(S.n)
    confidence[nodes] = 1.0
    return goals, confidence, radius


def _body(models: _Models, opts: Options) -> tuple[Body, Modes, int]:
    """The source model as the dynamics needs it: retained modes at the nodes, the displacement
    field they give every vertex, and the residual vector's eigenvalue."""
    modes = models.dynamics_modes
    # modes_fraction of the computed modes on every path (on the reduced bar path, of the 80
    # lowest; the dynamics adds the target's residual vector to them).
    r = max(1, int(math.ceil(opts.modes_fraction * modes.count)))
    elastic = modes.elastic[modes.elastic < r]
    if elastic.size == 0:
        raise ModalMorphError(f"modes_fraction={opts.modes_fraction} keeps only rigid modes; raise it")
    unit = modes.values[elastic[0]]
    lam = np.maximum(modes.values[:r], 0.0) / unit
    phi = modes.matrix(r)
    n, dim = models.X1.shape
    if models.nodes1 is None:
        vertices = models.X1

        def field(C: np.ndarray) -> np.ndarray:
            return (phi @ C).reshape((n, dim) + C.shape[1:])
    else:
        vertices = models.frame1.apply(models.source.points)
        coeffs, rigid = modes.coefficients[:, :r], modes.rigid_coefficients[:, :r]

        def field(C: np.ndarray) -> np.ndarray:
            return interpolate(vertices, models.X1, models.sigma, coeffs @ C, rigid @ C)
    if models.truss1 is not None:
        K, M = models.truss1

        def residual_lambda(e: np.ndarray) -> float:
            v = e.ravel()
            return float(v @ (K @ v)) / float(v @ (M @ v)) / unit
    else:
        def residual_lambda(e: np.ndarray) -> float:
            return float(lam.max())
    body = Body(vertices=vertices, nodes=models.source_nodes(), phi=phi, lam=lam, band=lam[elastic],
                field=field, residual_lambda=residual_lambda)
    return body, modes, r


def _strain_energy(models: _Models, modes: Modes, r: int, sol: Transition, opts: Options) -> np.ndarray:
    """Strain energy of every frame's deformation over E L^dim (:mod:`modalmorph.dynamics.energy`):
    exact 1/2 u^T K u for bars; for the Gaussian element the modes' energy plus the residual
    vector's, estimated from its eigenvalue and its mass (the modes' mean mass per unit nodal
    displacement), since the element's nodal K is not formed."""
    young = opts.material_value.E
    if models.truss1 is not None:
        K = models.truss1[0]
        return stiffness_energy(K, sol.deformation.reshape(len(sol.times), -1), young)
    phi = modes.matrix(r)
    n = phi.shape[0] // models.X1.shape[1]
    e = sol.residual_vector
    mass = float(np.sum(e * e)) * n / e.shape[0] * r / float(np.sum(phi * phi))
    lam_e = sol.info["residual_lambda"] * modes.values[modes.elastic[0]]
    return modal_energy(modes.values[:r], sol.modal, young) + 0.5 * sol.residual ** 2 * lam_e * mass / young

