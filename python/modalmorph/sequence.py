"""Keyframe sequences: one morph through shapes K0, K1, ..., Kn (and back to K0 when periodic),
on K0's mesh throughout, so every vertex is tracked through the whole cycle.

Segment i morphs the tracked shape (K0's vertices where segment i - 1 left them, with K0's
cells) to K(i+1) with the same engine and options as :func:`modalmorph.morph`: each segment is
matched and morphed on its own.  Time: keyframe i is at time i; within a segment the morph's own
time (in its source model's 1/omega_1) is scaled onto the unit interval, since every segment's
model has its own time unit.
"""
from __future__ import annotations

import time as clock
import warnings
from dataclasses import dataclass, replace
from typing import Callable, Optional, Sequence as Seq

import numpy as np

from .cells import CellLocator
from .dynamics.quality import cell_distances, warn_folds
from .errors import ModalMorphError, ModalMorphWarning
from .geometry import bbox_diagonal
from .pipeline import morph, validated_pair
from .shape import Shape

Progress = Optional[Callable[[float, str], None]]


@dataclass(frozen=True)
class Sequence:
    """A morph through keyframes.

    Attributes
    ----------
    frames : (F, n, dim) float array
        Vertex positions of every frame, K0's vertices in K0's length unit; frame 0 is K0.
    times : (F,) float array
        Time of every frame: keyframe i at time i (see the module's description).
    keyframe_times : (K,) float array
        Time of every keyframe, one per shape, plus the return to K0 when periodic; each is a
        frame time.
    keyframes : tuple of Shape
        The shape each keyframe time is reached on (K0, K1, ..., and K0 again when periodic).
    segments : tuple of Morph
        The morph of every segment, with its ``times`` in the sequence's time.
    metrics : dict
        Per frame (arrays of length F), each frame measured against its segment's target (the
        keyframe it moves to; frame 0 against K1): ``mean_distance``, ``hausdorff``,
        ``excursion``, ``overshoot``, ``self_intersections``, ``flipped_triangles``,
        ``strain_energy`` (see :func:`modalmorph.dynamics.quality.frame_metrics`); per keyframe:
        ``keyframe_mean_distance`` and ``keyframe_hausdorff`` (vertex to cell, symmetric, from
        the frame at that keyframe's time to the keyframe, over its bounding-box diagonal);
        ``folds`` (folding frames in all segments), per segment ``matched`` and ``converged``.
    params : dict
        The options, ``periodic``, ``frames_per_segment``, and each segment's parameters.
    timings : dict
        Seconds per segment.
    """

    frames: np.ndarray
    times: np.ndarray
    keyframe_times: np.ndarray
    keyframes: tuple
    segments: tuple
    metrics: dict
    params: dict
    timings: dict

    def segment_at(self, time: float) -> int:
        """Index of the segment that shows ``time`` (a keyframe time ends the segment before it;
        time 0 is segment 0's start)."""
        i = int(np.searchsorted(self.keyframe_times, float(time), side="left")) - 1
        return int(np.clip(i, 0, len(self.segments) - 1))

    def at(self, time: float) -> np.ndarray:
        """The shape at ``time``: clamped to the time range, linear between frames."""
        return self.segments[self.segment_at(time)].at(time)


def sequence(shapes: Seq, periodic: bool = False, frames_per_segment: Optional[int] = None,
             progress: Progress = None, **options) -> Sequence:
    """Morph through keyframes on the first shape's mesh.

    Parameters
    ----------
    shapes : sequence of Shape or (n, 2|3) array-like
        The keyframes K0, K1, ..., Kn (at least 2), one length unit, node counts may differ.
    periodic : bool
        Add a last segment from Kn back to K0.
    frames_per_segment : int, optional
        Frames each segment adds after its start (so keyframe i is frame i N); by default the
        engine's ``frames`` option less one.
    progress : callable, optional
        ``progress(fraction, message)``.
    **options
        Engine options, as for :func:`modalmorph.morph` (the same for every segment).

    Returns
    -------
    Sequence

    Raises
    ------
    ModalMorphError
        Fewer than 2 shapes, a bad ``frames_per_segment``, both it and ``frames``, shapes of
        different dimensions, or a segment that cannot be morphed (the message names it).
    """
    shapes = list(shapes)
    if len(shapes) < 2:
        raise ModalMorphError(f"a sequence needs at least 2 keyframes, got {len(shapes)}")
    if frames_per_segment is not None:
        if "frames" in options:
            raise ModalMorphError("give frames_per_segment or frames, not both")
        if isinstance(frames_per_segment, bool) or int(frames_per_segment) != frames_per_segment \
                or frames_per_segment < 1:
            raise ModalMorphError(f"frames_per_segment must be a whole number >= 1, got "
                                  f"{frames_per_segment!r}")
        options = dict(options, frames=int(frames_per_segment) + 1)
    dim = options.get("dim")
    keys = []
    for j, shape in enumerate(shapes):
        try:
            keys.append(validated_pair(shapes[0], shape, dim)[1])
        except ModalMorphError as exc:
            raise ModalMorphError(f"keyframe {j}: {exc}") from None
    first = keys[0]
    if periodic:
        keys.append(first)
    n_seg = len(keys) - 1
    current = shapes[0]
    segments, timings = [], {}
    for i in range(n_seg):
        t0 = clock.perf_counter()
        report = _part(progress, i, n_seg)
        name = f"segment {i} (keyframe {i} to {(i + 1) % len(shapes) if periodic else i + 1})"
        try:
            with warnings.catch_warnings():          # folds are reported once, for the sequence
                warnings.simplefilter("ignore", ModalMorphWarning)
                m = morph(current, keys[i + 1], progress=report, **options)
        except ModalMorphError as exc:
            raise ModalMorphError(f"{name}: {exc}") from None
        t = m.times - m.times[0]
        span = float(t[-1]) if t[-1] > 0 else 1.0
        segments.append(replace(m, times=i + t / span))
        current = Shape(m.frames[-1], first.lines, first.polys)
        timings[f"segment_{i}"] = clock.perf_counter() - t0
    frames = np.concatenate([segments[0].frames] + [s.frames[1:] for s in segments[1:]])
    times = np.concatenate([segments[0].times] + [s.times[1:] for s in segments[1:]])
    keyframe_times = np.arange(n_seg + 1, dtype=np.float64)
    metrics = _metrics(segments, keys, first)
    warn_folds(metrics, "the sequence")
    params = dict(options, periodic=bool(periodic), frames_per_segment=frames_per_segment,
                  keyframes=len(shapes), segments=[s.params for s in segments],
                  time_unit="keyframe i at time i; each segment's own time scaled onto [i, i + 1]")
    if progress is not None:
        progress(1.0, "done")
    return Sequence(frames=frames, times=times, keyframe_times=keyframe_times, keyframes=tuple(keys),
                    segments=tuple(segments), metrics=metrics, params=params, timings=timings)


def _part(progress: Progress, i: int, n: int) -> Progress:
    if progress is None:
        return None
    return lambda fraction, message: progress((i + float(fraction)) / n, f"segment {i + 1}/{n}: {message}")


def _metrics(segments: list, keys: list, first: Shape) -> dict:
    """Per-frame metrics of the segments joined, and each keyframe's distance to its frame."""
    out: dict = {}
    for key, value in segments[0].metrics.items():
        if np.ndim(value) == 1 and len(value) == len(segments[0].times):
            out[key] = np.concatenate([np.asarray(value)] + [np.asarray(s.metrics[key])[1:] for s in segments[1:]])
    mean, haus = [], []
    for i, key in enumerate(keys):
        x = segments[0].frames[0] if i == 0 else segments[i - 1].frames[-1]
        d = cell_distances(x, CellLocator(key), CellLocator(Shape(x, first.lines, first.polys)), key.points)
        diag = bbox_diagonal(key.points)
        mean.append(d[0] / diag)
        haus.append(d[1] / diag)
    out.update(keyframe_mean_distance=np.array(mean), keyframe_hausdorff=np.array(haus),
               folds=int(sum(int(s.metrics.get("folds", 0)) for s in segments)),
               matched=[int(s.metrics["matched"]) for s in segments],
               converged=[bool(s.metrics["converged"]) for s in segments])
    return out
