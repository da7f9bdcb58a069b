"""Every source vertex's correspondence: the modal matching refined by the modal-CPD registration
(:mod:`modalmorph.correspond.refine`), projected onto the target's cells without folding
(:mod:`modalmorph.correspond.foldfree`).

The modes may be computed on sampled nodes (the reduced path); the correspondence is not: the
displacement field is evaluated at every source vertex, and every vertex gets a point on the
target surface or contour, the target vertex nearest it, and a confidence.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from ..cells import CellLocator
from ..fem.modes import Modes
from ..geometry import Similarity, Frame, fit_similarity, frame_of, point_tree
from ..shape import Shape
from .foldfree import fold_free_goals
from .normals import segment_points, vertex_normals
from .refine import DEFORMATION_MODES, register_vertices, vertex_basis


#: Largest modal objective (mean affinity of each source node to its modal partner; two unrelated
#: nodes score about 2, features having unit RMS per mode) at which the modal matches set the
#: registration's start.  Sclaroff's element scores 0.07-0.39 on the bench and the embedded
#: Sunnybrook pairs (0.63 on a 32-node contour); the bar truss 0.58-1.13, and its matches turned
#: real one-frame Sunnybrook slices by up to 48 degrees.  Above 0.5 (a quarter of the unrelated
#: level) the given orientation, the stronger evidence for a pair from one scanner, is the start
#: (those slices: at most 22 degrees, most under 7).
INFORMATIVE_OBJECTIVE = 0.5
#: When a turned start wins the modal matching
#: (:func:`modalmorph.correspond.matching.best_alternation`), the registration also runs from the
#: given orientation's matches, and sigma^2 has the last word with this margin: in 3D the turned
#: start's registration is kept only when its final sigma^2 is lower by more than this fraction
#: than the given orientation's; on a contour the given orientation's replaces it only when it is
#: the one lower by more than this fraction.
#:
#: 3D.  The modal affinity cannot see a spin about a near-symmetry axis: on the CAP epicardium,
#: starts spun 22-46 degrees won the modal objective by 15-16 % and were wrong (found on 80 drawn
#: cases of an earlier version of bench/bench_sweep.py: precision 0.04-0.16 on 5 of the 9 3D
#: turned wins, 1.00 from the given orientation), while their registrations fitted worse (sigma^2
#: 26-59 % higher) or tied (within 0.03 %).  5 % is many times the ties and well below the
#: misfits.  On the sweep as shipped (``--seed 2026`` and ``--seed 7``, drawn afterwards) the
#: check lifts two CAP epicardium pairs of seed 7 from 0.23 and 0.15 to 1.00 and changes no other
#: 3D case.  A start that spins the source about an axis of near-symmetry is not put to sigma^2 at
#: all: the given orientation's matches are the start.  On the drawn surfaces of seeds 2026, 7,
#: 11, 23 and 41 (about 100) a turned start won in 3D four times, each a spin about the
#: ventricle's long axis and each wrong (precision 0.15-0.76 against 0.94-1.00 from the given
#: orientation); on one (seed 41, case 01) its registration fitted 44 % better, the modes
#: absorbing a 13-degree error of the pose, so sigma^2 kept it.
#: Seeds 5, 13, 31 and 50, drawn afterwards: seven more 3D wins, all such spins and all wrong.
#: Turned starts about other axes keep the sigma^2 check: on ``synthetic.surface_pair`` turned 60
#: degrees (no near-symmetry) one wins on 7 of 8 pairs and its registration is the more precise
#: on 6 (median error 0.15-0.22 rad against 0.19-0.28 from the given orientation).
#:
#: Contours.  There the turned start is usually right, so the default is reversed.  On the drawn
#: contours of seeds 2026, 5, 7, 11, 13, 23, 31, 41, 50, 101, 202 and 303 (bench/bench_sweep.py) a
#: turned start won 86 times with Sclaroff's element and 86 with bars; where the two
#: registrations' precision differed (34 and 45 times) the turned one was the more precise on 30
#: and 42, its sigma^2 up to 0.2 % and 0.8 % *above* the other's (seed 303 case 02 with bars: 1.00
#: against 0.00), so a tie keeps it.  The given orientation fitted clearly better on one pair, and
#: was right: seed 303 case 00 (a near-circular slice turned 13 degrees, the winning start turned
#: 24 degrees), sigma^2 21-27 % lower, precision 1.00 against 0.00 (Sclaroff) and 0.16 (bars).  At
#: 5 % it is the only pair whose precision changes (seed 13 case 36 switches too, 1.00 either
#: way); 2.5 % would also take seed 41 case 13 with bars (sigma^2 2.5 % lower, 0.94 against
#: 0.48), within 3 times the largest wrong tie.  Every contour turn is put to sigma^2, not only a
#: near-circular contour's spin: of Sclaroff's 86 wins above the 32 that were not spins had the
#: given orientation's sigma^2 at most 1.0 % lower, but on seeds 21-30 one was 5.7 % lower and
#: right (seed 26 case 38, an elongated N slice 6 turned 14 degrees: 0.97 -> 1.00).  Cost: a
#: second registration on every turned contour win (the 200 -> 170 synthetic contour, turned 30
#: degrees: 0.17 -> 0.29 s a morph with Sclaroff's element).
TURNED_MARGIN = 0.05


@dataclass(frozen=True)
class VertexMatch:
    """Correspondence of every source vertex, in the target's unit.

    Attributes
    ----------
    target_index : (n1,) int array
        Target vertex nearest each matched position (every vertex: the confidence threshold is
        applied by the pipeline, :func:`modalmorph.pipeline.confident`).
    positions : (n1, dim) array
        The corresponding point on the target's cells (segments or triangles; vertices without):
        the registered vertex's closest point, reordered where those would fold
        (:func:`modalmorph.correspond.foldfree.fold_free_goals`).
    confidence : (n1,) array
        Posterior probability of each match against the outlier component, 0-1.
    info : dict
        EM iterations, whether the kept fit's last EM run converged (``converged``: sigma^2
        settled before the iteration limit), final sigma (target unit), number of deformation
        modes.
    """

    target_index: np.ndarray
    positions: np.ndarray
    confidence: np.ndarray
    info: dict


def refined_vertices(source: Shape, target: Shape, frame1: Frame, modes1: Modes,
                     node_index: np.ndarray, nodes: Optional[np.ndarray] = None,
                     sigma: Optional[float] = None,
                     modal_objective: Optional[float] = None,
                     given_index: Optional[np.ndarray] = None, spin: bool = False) -> VertexMatch:
    """Refine the modal matching of ``source`` to ``target`` and match every source vertex.

    Parameters
    ----------
    source, target : Shape
        The shapes, input unit.
    frame1 : Frame
        The source's normalising frame (the target's is recomputed: centroid and RMS radius).
    modes1 : Modes
        The source model's modes (on every vertex, or on the sampled nodes).
    node_index : (n1,) int array
        The modal matches as source vertex -> target vertex (-1 unmatched).
    nodes : (m1, dim) array or None
        The source model's nodes in its normalised frame on the reduced Sclaroff path, else None
        (every vertex is a node).
    sigma : float or None
        The Gaussian width of the reduced Sclaroff model, normalised units.
    modal_objective : float or None
        The modal matching's objective (mean over source nodes of the affinity to their modal
        partner).  Above :data:`INFORMATIVE_OBJECTIVE` the registration starts from the given
        orientation (the identity between the normalised shapes) instead of the similarity of the
        modal matches; None: from the matches.
    given_index : (n1,) int array or None
        When ``node_index`` comes from a turned start of the modal matching: the matches of the
        run from the shapes' own orientation (same form).  The registration then also runs from
        those, and sigma^2 decides between the two with :data:`TURNED_MARGIN` (in 3D the turned
        start's is kept only if it fits clearly better; on a contour it is kept unless the given
        orientation's fits clearly better).
    spin : bool
        Whether that turned start turned the source about an axis of near-symmetry
        (:func:`modalmorph.correspond.matching.spin_starts`).  In 3D the registration then runs
        from ``given_index`` alone; a contour's spin is registered like any of its turns (see
        :data:`TURNED_MARGIN`).
    """
    inputs = registration_inputs(source, target, frame1, modes1, node_index, nodes, sigma,
                                 modal_objective, given_index, spin)
    samples: dict = {}                     # the farthest-point samples, drawn once for every start
    regs = [register_vertices(inputs.V1, inputs.V2, inputs.Phi, inputs.lam, start, inputs.normals,
                              inputs.between, samples=samples) for start in inputs.starts]
    reg, chosen = kept_start(regs, inputs.chosen, inputs.V1.shape[1])
    target_index, positions, confidence = matched(source, target, inputs, reg)
    info = dict(method="modal-cpd", iterations=reg.iterations, converged=bool(reg.converged),
                start=chosen,
                sigma=float(np.sqrt(reg.sigma2)) * inputs.frame2.scale,
                deformation_modes=int(inputs.lam.size))
    return VertexMatch(target_index, positions, confidence, info)


@dataclass(frozen=True)
class RegistrationInputs:
    """What :func:`refined_vertices` registers (normalised frames).

    Attributes
    ----------
    V1, V2 : (n1, dim), (n2, dim) arrays
        Source and target vertices, each in its normalised frame.
    frame2 : Frame
        The target's normalising frame.
    Phi, lam : (n1, dim, r) and (r,) arrays
        The displacement basis at every source vertex and its relative eigenvalues
        (:func:`modalmorph.correspond.refine.vertex_basis`).
    starts : list of Similarity
        The registration's start; after a turned modal start, the given orientation's matches'
        similarity second (:data:`TURNED_MARGIN`), or in 3D alone when the turned start was a
        spin about an axis of near-symmetry.
    chosen : str
        What the first start is (the registration info's ``start``).
    normals, between
        As for :func:`modalmorph.correspond.refine.register_vertices`.
    """

    V1: np.ndarray
    V2: np.ndarray
    frame2: Frame
    Phi: np.ndarray
    lam: np.ndarray
    starts: list
    chosen: str
    normals: Optional[tuple]
    between: Optional[tuple]


def registration_inputs(source: Shape, target: Shape, frame1: Frame, modes1: Modes,
                        node_index: np.ndarray, nodes: Optional[np.ndarray] = None,
                        sigma: Optional[float] = None, modal_objective: Optional[float] = None,
                        given_index: Optional[np.ndarray] = None,
                        spin: bool = False) -> RegistrationInputs:
    """The registration's inputs of :func:`refined_vertices` (parameters as there)."""
    frame2 = frame_of(target.points)
    V1, V2 = frame1.apply(source.points), frame2.apply(target.points)
    Phi, lam = vertex_basis(modes1, DEFORMATION_MODES, V1, nodes, sigma)
    informative = modal_objective is None or modal_objective <= INFORMATIVE_OBJECTIVE
    # A turned modal start is put beside (or, a surface's spin, replaced by) the given orientation's.
    beside = (informative and given_index is not None
              and np.count_nonzero(given_index >= 0) > V1.shape[1])
    if not informative:
        starts = [Similarity(np.eye(V1.shape[1]), 1.0, np.zeros(V1.shape[1]))]
        chosen = "given orientation (modal matches uninformative)"
    elif beside and spin and V1.shape[1] == 3:
        starts = [_matched_similarity(V1, V2, given_index)]
        chosen = ("modal matches from the given orientation (the turned start spun the source "
                  "about an axis of near-symmetry)")
    else:
        starts = [_matched_similarity(V1, V2, node_index)]
        starts += [_matched_similarity(V1, V2, given_index)] if beside else []
        chosen = "modal matches"
    n1, n2 = vertex_normals(source), vertex_normals(target)
    normals = None if n1 is None or n2 is None else (n1, n2)
    between = None if normals is None or V2.shape[1] != 2 else segment_points(V2, target.edges())
    return RegistrationInputs(V1, V2, frame2, Phi, lam, starts, chosen, normals, between)


def kept_start(regs: list, chosen: str, dim: int) -> tuple:
    """The registration kept among those of :attr:`RegistrationInputs.starts` (``regs``), with
    every run's iterations and its ``start`` label.  With a second one (the given orientation's
    beside the turned start's) one of the two is the default, the given orientation's in 3D
    (``dim``) and the turned start's on a contour, and the other replaces it only when its
    sigma^2 is lower by more than :data:`TURNED_MARGIN`."""
    if len(regs) == 1:
        return regs[0], chosen
    turned, given = regs
    default, challenger = (given, turned) if dim == 3 else (turned, given)
    reg = challenger if challenger.sigma2 < (1.0 - TURNED_MARGIN) * default.sigma2 else default
    if reg is given:
        chosen = "modal matches from the given orientation " + (
            "(the turned start's registration fitted no better)" if dim == 3 else
            "(its registration fitted clearly better than the turned start's)")
    return replace(reg, iterations=turned.iterations + given.iterations), chosen


def matched(source: Shape, target: Shape, inputs: RegistrationInputs,
            reg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every source vertex's match from the kept registration ``reg``: its target vertex (n1,),
    its point on the target's cells, fold-free, input unit (n1, dim), and its confidence (n1,)."""
    normalised = Shape(inputs.V2, target.lines, target.polys)
    cells = CellLocator(normalised)
    close = cells.query(reg.positions)
    confidence = reg.confidence(close.points)
    positions = inputs.frame2.undo(fold_free_goals(Shape(inputs.V1, source.lines, source.polys),
                                                   normalised, close.points, confidence, cells))
    target_index = point_tree(target.points).query(positions)[1].astype(np.int64)
    return target_index, positions, confidence


def _matched_similarity(V1: np.ndarray, V2: np.ndarray, node_index: np.ndarray) -> Similarity:
    """The similarity (Horn / Umeyama) of the matched vertices V1 -> V2[node_index] (-1 unmatched)."""
    rows = np.flatnonzero(node_index >= 0)
    return fit_similarity(V1[rows], V2[node_index[rows]])
