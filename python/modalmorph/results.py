"""Result containers returned by :func:`modalmorph.match` and :func:`modalmorph.morph`."""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .errors import ModalMorphError


@dataclass(frozen=True)
class Match:
    """Correspondences from the source's nodes to the target's.

    Attributes
    ----------
    target_index : (n1,) int array
        For each source vertex, the index of its matched target vertex (the one nearest its
        matched position), or -1 when unmatched (the paper's rule with ``refine='none'``, or a
        confidence below ``min_confidence``).
    affinity : (n1,) float array
        Modal affinity Z of each source node to its matched target node (to its best candidate when
        unmatched); 0 is a perfect match, dimensionless (features are normalised per mode).
    rotation : (dim, dim) array
        Rotation of the similarity transform target ~ scale * rotation @ source + translation,
        fitted to the matched pairs (Horn / Umeyama).
    scale : float
        Scale of that transform.
    translation : (dim,) array
        Translation of that transform, in the input's length unit.
    info : dict
        Diagnostics: modes used, clusters of near-degenerate modes, rigid modes, iterations.
    positions : (n1, dim) float array
        For each source vertex, the corresponding point on the target's surface or contour (on
        its cells, so it can lie between vertices), in the input's length unit.  With
        ``refine='none'``: the matched target vertex, or for an unmatched vertex the paper's
        neighbourhood estimate after the similarity.
    confidence : (n1,) float array
        Posterior probability (0-1) that the match is right rather than an outlier; with
        ``refine='none'``, 1 for matched and 0 for unmatched vertices.
    """

    target_index: np.ndarray
    affinity: np.ndarray
    rotation: np.ndarray
    scale: float
    translation: np.ndarray
    info: dict = field(default_factory=dict)
    positions: Optional[np.ndarray] = None
    confidence: Optional[np.ndarray] = None

    @property
    def n_matched(self) -> int:
        """Number of matched source nodes."""
        return int(np.count_nonzero(self.target_index >= 0))

    @property
    def pairs(self) -> np.ndarray:
        """(m, 2) int array of (source index, target index) for the matched nodes."""
        src = np.flatnonzero(self.target_index >= 0)
        return np.column_stack([src, self.target_index[src]])


@dataclass(frozen=True)
class Morph:
    """Transitional shapes from the source to the target.

    Attributes
    ----------
    frames : (n_frames, n, dim) array
        Node positions of every frame, in the source's length unit; frame 0 is the initial state.
    times : (n_frames,) array
        Time of every frame, in units of the model's reference period (see the README).
    match : Match
        The correspondences the morph was driven by.
    targets : (n, dim) array
        Where each source node is pulled to (its matched position; with ``refine='none'`` its
        match or the neighbourhood estimate).
    metrics : dict
        Per frame (arrays of length n_frames): ``mean_distance`` and ``hausdorff`` (symmetric, over
        the target's bounding-box diagonal), ``strain_energy`` (of the deformation alone, over E L^dim with L the source's RMS radius,
        dimensionless; :mod:`modalmorph.dynamics.energy`);
        plus ``matched`` (int) and ``converged`` (bool).
    params : dict
        Every parameter used, JSON-serialisable.
    timings : dict
        Seconds spent per stage.
    """

    frames: np.ndarray
    times: np.ndarray
    match: Match
    targets: np.ndarray
    metrics: dict
    params: dict
    timings: dict

    def at(self, time: float) -> np.ndarray:
        """The shape at ``time``: clamped to the time range, linear between frames.

        Raises
        ------
        ModalMorphError
            When ``time`` is not a real number (NaN, a string, a complex number).
        """
        if not isinstance(time, numbers.Real) or math.isnan(time):
            raise ModalMorphError(f"the time must be a real number (or +-inf for the ends), got {time!r}")
        t = float(np.clip(time, self.times[0], self.times[-1]))
        i = int(np.searchsorted(self.times, t, side="right")) - 1
        i = min(max(i, 0), len(self.times) - 1)
        if i == len(self.times) - 1 or t == self.times[i]:
            return self.frames[i].copy()
        w = (t - self.times[i]) / (self.times[i + 1] - self.times[i])
        return (1.0 - w) * self.frames[i] + w * self.frames[i + 1]
