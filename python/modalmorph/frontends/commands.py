"""What the ``modalmorph`` sub-commands do: read, run the engine, write VTK files and pictures."""
from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import ModalMorphError
from ..cells import CellLocator
from ..pipeline import match, morph
from ..io.publish import OutputSet
from ..io.report import json_text, morph_report
from ..io.vtkio import (FRAME_FILES, add_field_value, add_point_array, morph_frame, points_like,
                        polydata_like, pvd_outputs, read_polydata, shape_from_polydata, stage_pvd, write_text,
                        write_vtk_file)
from ..options import make_options
from ..shape import Shape

#: The embedded demo pair (Sunnybrook SC-HF-I-07, slice 3, CC0): end-diastole to end-systole.
DEMO_CASE = ("SC-HF-I-07", 3)
#: The demo keeps every DEMO_STRIDE-th contour point (the raw contours are sampled every 0.5 px).
DEMO_STRIDE = 4


def _read_inputs(paths: list, names: list, dim, labels: dict | None = None):
    """Every input as polydata and a Shape named ``names[i]``; label images are extracted first
    (:func:`modalmorph.io.labels.surface_from_labels` with ``labels``) and must share one world
    space; their extraction reports are returned too (None for surface files)."""
    from ..io.labels import is_label_image, surface_from_labels
    read, infos = [], []
    for path in paths:
        if is_label_image(path):
            s = surface_from_labels(path, **(labels or {}))
            read.append(s.polydata)
            infos.append(s.info)
        else:
            read.append(read_polydata(path))
            infos.append(None)
    spaces = {i["space"] for i in infos if i is not None}
    if len(spaces) > 1:
        raise ModalMorphError(f"the label images are in different world spaces "
                              f"({' and '.join(sorted(spaces))}); convert them so all use the same")
    return read, [shape_from_polydata(pd, dim, name) for pd, name in zip(read, names)], infos


def _read_pair(source: Path, target: Path, dim, labels: dict | None = None):
    """Both inputs as polydata and Shapes (:func:`_read_inputs`), and the label images'
    extraction reports."""
    pds, shapes, infos = _read_inputs([source, target], ["source", "target"], dim, labels)
    return pds[0], pds[1], shapes[0], shapes[1], infos


def run_match(source: Path, target: Path, output: Path, options: dict, progress,
              labels: dict | None = None) -> None:
    """``modalmorph match``: the source with point arrays MatchedTarget, MatchAffinity,
    MatchedPosition (the corresponding point on the target) and MatchConfidence (0-1)
    (``labels``: :func:`modalmorph.io.labels.surface_from_labels` options for label images).

    The options and the output place are checked before the inputs are read, and the output is
    written beside an old one and switched in by one rename (:class:`OutputSet`).
    """
    if output.suffix.lower() not in (".vtp", ".vtk"):
        raise ModalMorphError(f"{output}: write the match as .vtp or .vtk")
    make_options(**options)
    with OutputSet([output], inputs=(source, target)) as out:
        src_pd, _, S, T, _ = _read_pair(source, target, options.get("dim"), labels)
        result = match(S, T, progress=progress, **options)
        pd = polydata_like(src_pd, S.points)
        add_point_array(pd, "MatchedTarget", result.target_index)
        add_point_array(pd, "MatchAffinity", result.affinity)
        add_point_array(pd, "MatchedPosition", points_like(src_pd, result.positions))
        add_point_array(pd, "MatchConfidence", result.confidence)
        add_field_value(pd, "MatchedCount", result.n_matched)
        write_vtk_file(pd, out.path(output.name), output)
        out.commit()


def morph_frames(src_pd, result, target: Shape) -> list:
    """One polydata per frame (:func:`modalmorph.io.vtkio.morph_frame` at each frame time)."""
    locator = CellLocator(target)
    return [morph_frame(src_pd, result, t, target, locator) for t in result.times]


def run_morph(source: Path, target: Path, output: Path, options: dict, progress,
              labels: dict | None = None):
    """``modalmorph morph``: OUT.pvd with one .vtp per frame, and OUT.json with the report (with
    each label image's extraction under ``inputs.source_labels`` / ``inputs.target_labels``).

    The three are one output set: checked before the work, switched in together.
    """
    if output.suffix.lower() != ".pvd":
        raise ModalMorphError(f"{output}: write the morph as a .pvd collection")
    make_options(**options)
    with pvd_outputs(output, inputs=(source, target), extra=(output.with_suffix(".json"),)) as out:
        found = _stage_morph(out, source, target, output, options, progress, labels)
        out.commit()
    return found


def _stage_morph(out: OutputSet, source: Path, target: Path, output: Path, options: dict, progress,
                 labels: dict | None = None):
    """Morph ``source`` into ``target`` and write the collection ``output`` and its report into the
    open set ``out``; returns the morph and both shapes."""
    src_pd, _, S, T, infos = _read_pair(source, target, options.get("dim"), labels)
    result = morph(S, T, progress=progress, **options)
    stage_pvd(out, output, morph_frames(src_pd, result, T), result.times)
    report = morph_report(result, str(source), str(target), S.n, T.n)
    for name, info in zip(("source_labels", "target_labels"), infos):
        if info is not None:
            report["inputs"][name] = info
    path = output.with_suffix(".json")
    write_text(out.path(path.name), json_text(report), path)
    return result, S, T


def run_sequence(keyframes: list, output: Path, options: dict, progress, periodic: bool = False,
                 frames_per_segment: int | None = None, labels: dict | None = None):
    """``modalmorph sequence``: OUT.pvd through every keyframe on the first one's mesh, and
    OUT.json with ``keyframe_times`` and the per-frame and per-segment reports (one output set:
    checked before the work, switched in together).  Keyframes may be label images (one per
    phase, all in one world space; ``labels``: :func:`modalmorph.io.labels.surface_from_labels`
    options), each extraction reported under ``inputs.keyframe_labels`` (None for surface files)."""
    if output.suffix.lower() != ".pvd":
        raise ModalMorphError(f"{output}: write the sequence as a .pvd collection")
    make_options(**options)
    with pvd_outputs(output, inputs=tuple(keyframes), extra=(output.with_suffix(".json"),)) as out:
        found = _stage_sequence(out, keyframes, output, options, progress, periodic,
                                frames_per_segment, labels)
        out.commit()
    return found


def _stage_sequence(out: OutputSet, keyframes: list, output: Path, options: dict, progress,
                    periodic: bool, frames_per_segment: int | None, labels: dict | None = None):
    """Morph through ``keyframes`` and write the collection ``output`` and its report into the
    open set ``out``; returns the sequence and the keyframe shapes."""
    from ..io.report import sequence_report
    from ..io.vtkio import sequence_frame
    from ..sequence import sequence
    names = [f"keyframe {i} ({path})" for i, path in enumerate(keyframes)]
    pds, shapes, infos = _read_inputs(keyframes, names, options.get("dim"), labels)
    seq = sequence(shapes, periodic=periodic, frames_per_segment=frames_per_segment,
                   progress=progress, **options)
    locators: dict = {}
    stage_pvd(out, output, [sequence_frame(pds[0], seq, t, locators) for t in seq.times], seq.times)
    path = output.with_suffix(".json")
    report = sequence_report(seq, list(keyframes), [s.n for s in shapes])
    if any(info is not None for info in infos):
        report["inputs"]["keyframe_labels"] = infos
    write_text(out.path(path.name), json_text(report), path)
    return seq, shapes


def demo_inputs(folder: Path) -> tuple[Path, Path]:
    """Write the embedded demo contours (every DEMO_STRIDE-th point) into ``folder``."""
    from ..io.vtkio import polydata_from_shape
    paths = []
    for phase, pts in zip(("ED", "ES"), _demo_points()):
        n = len(pts)
        out = folder / _demo_name(phase)
        write_vtk_file(polydata_from_shape(Shape(pts, lines=(np.append(np.arange(n), 0),))), out)
        paths.append(out)
    return paths[0], paths[1]


def _demo_points() -> list:
    case, sl = DEMO_CASE
    base = resources.files("modalmorph") / "data" / "sunnybrook" / case / "2d"
    points = []
    for phase in ("ED", "ES"):
        with resources.as_file(base / f"slice{sl:02d}_{phase}.vtp") as p:
            points.append(shape_from_polydata(read_polydata(p), name=phase).points[::DEMO_STRIDE])
    return points


def _demo_name(phase: str) -> str:
    case, sl = DEMO_CASE
    return f"{case}_slice{sl:02d}_{phase}.vtp"


#: What ``modalmorph demo`` writes in its folder, besides ``morph_frames/``.
DEMO_FILES = ("morph.pvd", "morph.json", "matches.png", "shapes.png", "morph.gif")


def run_demo(folder: Path, options: dict, progress) -> None:
    """``modalmorph demo``: morph the embedded pair; write the morph, its report and pictures, and
    the cycle ED -> ES -> ED as a keyframe sequence (cycle.pvd, cycle.json, cycle.gif).

    Everything is written into a staging folder and switched in at the end, so a bad option or
    any failure leaves ``folder`` as it was (and does not create it).
    """
    from ..io.pictures import draw_frames, draw_gif, draw_matches
    make_options(**options)
    if folder.exists() and not folder.is_dir():
        raise ModalMorphError(f"{folder} is a file; the demo writes a folder: choose another -o")
    files = [folder / name for name in (_demo_name("ED"), _demo_name("ES"), *DEMO_FILES)]
    with OutputSet(files, folder=folder / "morph_frames", folder_entries=FRAME_FILES) as out:
        source, target = demo_inputs(out.path(""))
        result, S, T = _stage_morph(out, source, target, folder / "morph.pvd", options, progress)
        draw_matches(S.points, T.points, result.match.target_index, out.path("matches.png"))
        draw_frames(result.frames, T.points, out.path("shapes.png"))
        draw_gif(result.frames, T.points, result.times, out.path("morph.gif"))
        out.commit()
    print(f"{result.match.n_matched} of {S.n} source nodes matched; {len(result.times)} frames; "
          f"final mean distance {100 * result.metrics['mean_distance'][-1]:.2f}% of the target's size")
    # The cardiac cycle ED -> ES -> ED as one keyframe sequence on the ED contour's mesh.
    keys = [folder / _demo_name("ED"), folder / _demo_name("ES")]
    output = folder / "cycle.pvd"
    with pvd_outputs(output, inputs=tuple(keys), extra=(folder / "cycle.json", folder / "cycle.gif")) as out:
        cycle, _ = _stage_sequence(out, keys, output, options, progress, True,
                                   None if "frames" in options else 12)
        draw_gif(cycle.frames, T.points, cycle.times, out.path("cycle.gif"))
        out.commit()
    print(f"cycle ED -> ES -> ED: {len(cycle.times)} frames, keyframes at times "
          f"{', '.join(f'{t:g}' for t in cycle.keyframe_times)}; mean distance to each keyframe "
          f"{', '.join(f'{100 * d:.2f}%' for d in cycle.metrics['keyframe_mean_distance'])}")
    print(f"wrote {folder}/morph.pvd, morph.json, matches.png, shapes.png, morph.gif, cycle.pvd, "
          "cycle.json, cycle.gif")
