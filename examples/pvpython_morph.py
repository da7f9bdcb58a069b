"""Match and morph two shapes in ParaView, step through the morph, save a screenshot and a movie.

    pvpython examples/pvpython_morph.py [SOURCE TARGET] [--plugin PLUGIN] [--out DIR]

SOURCE and TARGET are any files ParaView reads as polydata (.vtp, .vtk, .stl, .ply, ...); by default
the end-diastolic and end-systolic left-ventricle contours of Sunnybrook case SC-HF-I-07, slice 3.
PLUGIN is the built ModalMorph.so (default: the one under build/plugin) or xml/ModalMorph.xml
(then the modalmorph package must be importable; this script adds the repository's python/ folder
when it is not). Rendering needs a display: on a headless machine run it under ``xvfb-run -a``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from paraview import servermanager
from paraview.simple import (ColorBy, CreateRenderView, Delete, GetAnimationScene, GetDisplayProperties,
                             LoadPlugin, OpenDataFile, OutputPort, Render, SaveAnimation, SaveScreenshot,
                             Show)

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "python" / "modalmorph" / "data" / "sunnybrook" / "SC-HF-I-07" / "2d"


def default_plugin() -> Path:
    """The built plugin under build/plugin if there is one, else the XML (package from python/)."""
    built = sorted((REPO / "build" / "plugin").glob("**/plugins/ModalMorph/ModalMorph.so"))
    return built[0] if built else REPO / "xml" / "ModalMorph.xml"


def load_plugin(plugin: Path) -> None:
    """Load the plugin; for the XML route make sure the modalmorph package can be imported."""
    if plugin.suffix == ".xml":
        try:
            import modalmorph  # noqa: F401 -- only whether it is importable
        except ImportError:
            sys.path.insert(0, str(REPO / "python"))
    LoadPlugin(str(plugin), ns=globals())


def build_pipeline(source_path: Path, target_path: Path, options: dict) -> dict:
    """Readers, the match filter and the morph filter."""
    source, target = OpenDataFile(str(source_path)), OpenDataFile(str(target_path))
    match = ModalMatchFilter(Source=source, Target=target)  # noqa: F821 -- defined by LoadPlugin
    morph = LagrangeMorphFilter(Source=source, Target=target, **options)  # noqa: F821
    morph.UpdatePipelineInformation()
    return dict(source=source, target=target, match=match, morph=morph)


def step_through(morph) -> list:
    """Update the morph at every time step and print the frame's metrics; the times."""
    times = list(morph.TimestepValues)
    if not times:
        raise SystemExit("the morph produced no time steps; see the error above")
    for t in times:
        morph.UpdatePipeline(t)
        fields = servermanager.Fetch(morph).GetFieldData()
        mean, hausdorff = (fields.GetArray(name).GetValue(0) for name in ("MeanDistance", "Hausdorff"))
        print(f"t = {t:7.3f}   mean distance {mean:.4f}   Hausdorff {hausdorff:.4f} "
              "(of the target's diagonal)")
    return times


def show(pipeline: dict):
    """A 2D-friendly view of source (blue), target (red), match lines (grey) and the morph."""
    view = CreateRenderView(ViewSize=[800, 600])
    view.OrientationAxesVisibility = 0
    styles = ((pipeline["source"], [0.2, 0.4, 1.0]), (pipeline["target"], [0.9, 0.2, 0.2]),
              (OutputPort(pipeline["match"], 1), [0.55, 0.55, 0.55]))
    for proxy, color in styles:
        display = Show(proxy, view)
        display.ColorArrayName = ["POINTS", ""]
        display.AmbientColor = display.DiffuseColor = color
        display.LineWidth = 6 if proxy is pipeline["target"] else 2
    morph = Show(pipeline["morph"], view)
    ColorBy(morph, ("POINTS", "DistanceToTarget"))
    morph.LineWidth = 3
    morph.SetScalarBarVisibility(view, True)
    view.ResetCamera()
    return view


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", nargs="?", type=Path, default=DATA / "slice03_ED.vtp")
    parser.add_argument("target", nargs="?", type=Path, default=DATA / "slice03_ES.vtp")
    parser.add_argument("--plugin", type=Path, default=None, help="ModalMorph.so or ModalMorph.xml")
    parser.add_argument("--out", type=Path, default=Path("out") / "pvpython_morph")
    parser.add_argument("--element", choices=("sclaroff", "axial"), default=None)
    parser.add_argument("--steps", type=int, default=None, help="largest number of time steps")
    parser.add_argument("--tolerance", type=float, default=None, help="0 runs every step")
    args = parser.parse_args()

    load_plugin(args.plugin or default_plugin())
    names = {"element": "Element", "steps": "Steps", "tolerance": "Tolerance"}
    options = {names[k]: v for k, v in vars(args).items() if k in names and v is not None}
    pipeline = build_pipeline(args.source, args.target, options)
    times = step_through(pipeline["morph"])

    args.out.mkdir(parents=True, exist_ok=True)
    view = show(pipeline)
    scene = GetAnimationScene()
    scene.UpdateAnimationUsingDataTimeSteps()
    scene.AnimationTime = times[len(times) // 2]
    GetDisplayProperties(pipeline["morph"], view).RescaleTransferFunctionToDataRange(False, True)
    Render(view)
    SaveScreenshot(str(args.out / "morph.png"), view, ImageResolution=[800, 600])
    SaveAnimation(str(args.out / "morph.ogv"), view, ImageResolution=[800, 600], FrameRate=5)
    print(f"wrote {args.out / 'morph.png'} and {args.out / 'morph.ogv'} ({len(times)} frames)")
    Delete(view)  # before exit: a view left to the interpreter's teardown raises an X error
    return 0


if __name__ == "__main__":
    sys.exit(main())
