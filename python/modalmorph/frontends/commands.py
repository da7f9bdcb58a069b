"""What the ``modalmorph`` sub-commands do: read, run the engine, write VTK files and pictures."""
from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import ModalMorphError
from ..geometry import point_tree
from ..pipeline import match, morph
from ..io.report import morph_report, write_json
from ..io.vtkio import (add_field_value, add_point_array, morph_frame, polydata_like, read_polydata,
                    shape_from_polydata, write_polydata, write_pvd)

#: The embedded demo pair (Sunnybrook SC-HF-I-07, slice 3, CC0): end-diastole to end-systole.
DEMO_CASE = ("SC-HF-I-07", 3)
#: The demo keeps every DEMO_STRIDE-th contour point (the raw contours are sampled every 0.5 px).
DEMO_STRIDE = 4


def _read_pair(source: Path, target: Path, dim, labels: dict | None = None):
    """Both inputs as polydata and Shapes; label images are extracted first (their extraction
    reports are returned too, None for surface files)."""
    from ..io.labels import is_label_image, surface_from_labels
    read, infos = [], []
    for path, name in ((source, "source"), (target, "target")):
        if is_label_image(path):
            s = surface_from_labels(path, **(labels or {}))
            read.append(s.polydata)
            infos.append(s.info)
        else:
            read.append(read_polydata(path))
            infos.append(None)
    spaces = {i["space"] for i in infos if i is not None}
    if len(spaces) > 1:
        raise ModalMorphError(f"the source and target label images are in different world spaces "
                              f"({' and '.join(sorted(spaces))}); convert one so both use the same")
    return (read[0], read[1], shape_from_polydata(read[0], dim, "source"),
            shape_from_polydata(read[1], dim, "target"), infos)


def run_match(source: Path, target: Path, output: Path, options: dict, progress,
              labels: dict | None = None) -> None:
    """``modalmorph match``: the source with point arrays MatchedTarget and MatchAffinity
    (``labels``: :func:`modalmorph.io.labels.surface_from_labels` options for label images)."""
    if output.suffix.lower() not in (".vtp", ".vtk"):
        raise ModalMorphError(f"{output}: write the match as .vtp or .vtk")
    src_pd, _, S, T, _ = _read_pair(source, target, options.get("dim"), labels)
    result = match(S, T, progress=progress, **options)
    out = polydata_like(src_pd, S.points)
    add_point_array(out, "MatchedTarget", result.target_index)
    add_point_array(out, "MatchAffinity", result.affinity)
    add_field_value(out, "MatchedCount", result.n_matched)
    write_polydata(out, output)


def morph_frames(src_pd, result, target_points: np.ndarray) -> list:
    """One polydata per frame (:func:`modalmorph.io.vtkio.morph_frame` at each frame time)."""
    tree = point_tree(target_points)
    return [morph_frame(src_pd, result, t, target_points, tree) for t in result.times]


def run_morph(source: Path, target: Path, output: Path, options: dict, progress,
              labels: dict | None = None):
    """``modalmorph morph``: OUT.pvd with one .vtp per frame, and OUT.json with the report (with
    each label image's extraction under ``inputs.source_labels`` / ``inputs.target_labels``)."""
    if output.suffix.lower() != ".pvd":
        raise ModalMorphError(f"{output}: write the morph as a .pvd collection")
    src_pd, _, S, T, infos = _read_pair(source, target, options.get("dim"), labels)
    result = morph(S, T, progress=progress, **options)
    write_pvd(output, morph_frames(src_pd, result, T.points), result.times)
    report = morph_report(result, str(source), str(target), S.n, T.n)
    for name, info in zip(("source_labels", "target_labels"), infos):
        if info is not None:
            report["inputs"][name] = info
    write_json(report, output.with_suffix(".json"))
    return result, S, T


def demo_inputs(folder: Path) -> tuple[Path, Path]:
    """Write the embedded demo contours (every DEMO_STRIDE-th point) into ``folder``."""
    from ..shape import Shape
    from ..io.vtkio import polydata_from_shape
    case, sl = DEMO_CASE
    base = resources.files("modalmorph") / "data" / "sunnybrook" / case / "2d"
    paths = []
    for phase in ("ED", "ES"):
        with resources.as_file(base / f"slice{sl:02d}_{phase}.vtp") as p:
            pts = shape_from_polydata(read_polydata(p), name=phase).points[::DEMO_STRIDE]
        n = len(pts)
        out = folder / f"{case}_slice{sl:02d}_{phase}.vtp"
        write_polydata(polydata_from_shape(Shape(pts, lines=(np.append(np.arange(n), 0),))), out)
        paths.append(out)
    return paths[0], paths[1]


def run_demo(folder: Path, options: dict, progress) -> None:
    """``modalmorph demo``: morph the embedded pair; write the morph, its report and pictures."""
    from ..io.pictures import draw_frames, draw_gif, draw_matches
    folder.mkdir(parents=True, exist_ok=True)
    source, target = demo_inputs(folder)
    result, S, T = run_morph(source, target, folder / "morph.pvd", options, progress)
    draw_matches(S.points, T.points, result.match.target_index, folder / "matches.png")
    draw_frames(result.frames, T.points, folder / "shapes.png")
    draw_gif(result.frames, T.points, result.times, folder / "morph.gif")
    print(f"{result.match.n_matched} of {S.n} source nodes matched; {len(result.times)} frames; "
          f"final mean distance {100 * result.metrics['mean_distance'][-1]:.2f}% of the target's size")
    print(f"wrote {folder}/morph.pvd, morph.json, matches.png, shapes.png, morph.gif")
