"""The JSON report written beside a morph: parameters, versions, matches, metrics, timings."""
from __future__ import annotations

import json
import math
import os
import platform
from pathlib import Path

import numpy as np
import scipy

from ..errors import ModalMorphError
from ..results import Morph


def versions() -> dict:
    """Versions of the software that produced a result."""
    out = {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__}
    from .. import __version__
    out["modalmorph"] = __version__
    try:
        from vtkmodules.vtkCommonCore import vtkVersion
        out["vtk"] = vtkVersion.GetVTKVersion()
    except ImportError:
        pass
    return out


def _plain(value):
    """JSON-ready copy: numpy scalars and arrays to Python, non-finite floats to None."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, (np.bool_,)):
        return bool(value)
    return value


def morph_report(morph: Morph, source: str, target: str, n_source: int, n_target: int) -> dict:
    """Everything needed to reproduce and judge a morph, JSON-serialisable."""
    m = morph.metrics
    return _plain({
        "inputs": {"source": source, "target": target, "source_points": n_source,
                   "target_points": n_target},
        "parameters": morph.params,
        "versions": versions(),
        "matching": {"matched": morph.match.n_matched, "unmatched": n_source - morph.match.n_matched,
                     "scale": morph.match.scale, "rotation": morph.match.rotation,
                     "translation": morph.match.translation,
                     "info": {k: v for k, v in morph.match.info.items() if k not in ("params",)}},
        "frames": {"count": int(len(morph.times)), "converged": bool(m["converged"]),
                   "time": morph.times, "mean_distance_to_target": m["mean_distance"],
                   "hausdorff_to_target": m["hausdorff"], "strain_energy": m["strain_energy"],
                   "excursion": m["excursion"], "overshoot": m["overshoot"],
                   "self_intersections": m["self_intersections"],
                   "flipped_triangles": m["flipped_triangles"], "folds": m["folds"],
                   "distances": "vertex to cell, symmetric, over the target's bounding-box diagonal"},
        "timings_s": morph.timings,
    })


def json_text(data: dict) -> str:
    """The JSON text of ``data``, refusing NaN and infinity."""
    return json.dumps(data, indent=1, allow_nan=False)


def sequence_report(seq, keyframes: list, points: list) -> dict:
    """The JSON report of a keyframe sequence (:class:`modalmorph.sequence.Sequence`): keyframe
    times and distances, every frame's metrics, and one morph report per segment."""
    m = seq.metrics
    per_frame = {k: v for k, v in m.items() if np.ndim(v) == 1 and len(v) == len(seq.times)}
    n = len(keyframes)
    segments = [morph_report(s, f"keyframe {i} (tracked on keyframe 0's mesh)",
                             str(keyframes[(i + 1) % n]), points[0], points[(i + 1) % n])
                for i, s in enumerate(seq.segments)]
    for r in segments:
        r.pop("versions")
    return _plain({
        "inputs": {"keyframes": [str(k) for k in keyframes], "points": points},
        "parameters": {k: v for k, v in seq.params.items() if k != "segments"},
        "versions": versions(),
        "keyframe_times": seq.keyframe_times,
        "keyframe_mean_distance": m["keyframe_mean_distance"],
        "keyframe_hausdorff": m["keyframe_hausdorff"],
        "frames": dict(per_frame, count=int(len(seq.times)), time=seq.times, folds=m["folds"],
                       distances="vertex to cell, symmetric, to the keyframe each frame moves to, "
                                 "over its bounding-box diagonal"),
        "segments": segments,
        "timings_s": seq.timings,
    })


def write_json(data: dict, path: str | os.PathLike) -> None:
    """Write JSON atomically (one rename, permissions from the umask), refusing NaN and infinity."""
    from .publish import OutputSet

    path = Path(path)
    text = json_text(data)
    with OutputSet([path]) as out:
        try:
            out.path(path.name).write_text(text, encoding="utf-8")
        except OSError as exc:
            raise ModalMorphError(f"{path}: could not write the file ({exc.strerror})") from None
        out.commit()
