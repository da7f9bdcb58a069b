"""From segmentations to a morph in ParaView: label-image reader -> surface extraction -> ModalMorph.

    pvpython examples/pvpython_labels.py [SOURCE.vti TARGET.vti] [--label L] [--plugin PLUGIN]
                                         [--out DIR] [--screenshot]

SOURCE and TARGET are label images ParaView reads as image data with their origin, spacing and
direction (.vti); by default the script writes two into DIR: an end-diastole-like and an
end-systole-like ellipsoidal cavity (label 1) beside a second structure (label 2), on 1.5 x 1.5 x
4 mm voxels with a turned direction matrix.  The pipeline is

    XML image reader --> Programmable Filter (modalmorph.io.labels.surface_from_labels: surface nets
    or discrete flying edges, largest component, windowed-sinc smoothing, decimation) --> Lagrange
    Morph Filter (and Modal Match Filter)

For NIfTI, NRRD or MetaImage files use ``modalmorph.surface_from_labels`` (or the CLI) instead of
ParaView's readers: ParaView 5.11's NIfTI reader does not put the sform/qform on the image, and
VTK's NRRD and MetaImage readers drop or transpose the direction (see ``docs/cohort.md``).
PLUGIN is ModalMorph.so or xml/ModalMorph.xml (default: the XML; the repository's python/ folder is
put on the path).  ``--screenshot`` renders a picture (needs a display: ``xvfb-run -a``).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: The Programmable Filter's script: one label's surface, in the image's world coordinates.
EXTRACT = """
import sys
sys.path.insert(0, {python!r}) if {python!r} not in sys.path else None
from modalmorph.io.labels import surface_from_labels
surface = surface_from_labels(self.GetInputDataObject(0, 0), label={label}, target_vertices={vertices})
self.GetPolyDataOutput().ShallowCopy(surface.polydata)
"""


def write_example_images(folder: Path) -> tuple[Path, Path]:
    """Two label volumes as .vti (VTK's XML writer keeps origin, spacing and direction)."""
    import numpy as np
    from vtkmodules.util.numpy_support import numpy_to_vtk
    from vtkmodules.vtkCommonDataModel import vtkImageData
    from vtkmodules.vtkIOXML import vtkXMLImageDataWriter

    folder.mkdir(parents=True, exist_ok=True)
    size, spacing = np.array([40, 40, 20]), np.array([1.5, 1.5, 4.0])
    turn = np.radians(25.0)
    direction = np.array([[np.cos(turn), -np.sin(turn), 0.0], [np.sin(turn), np.cos(turn), 0.0], [0.0, 0.0, 1.0]])
    origin = np.array([-30.0, -25.0, 10.0])
    ijk = np.stack(np.meshgrid(*[np.arange(n) for n in size], indexing="ij"), -1)
    world = (ijk * spacing) @ direction.T + origin
    centre = ((size / 2 - 0.5) * spacing) @ direction.T + origin
    paths = []
    for name, axes in (("ed.vti", (20.0, 15.0, 24.0)), ("es.vti", (15.0, 12.0, 21.0))):
        d = world - centre
        labels = np.where(np.sum((d / axes) ** 2, -1) <= 1.0, 1, 0)
        labels[np.sum((d - [0.0, 22.0, 0.0]) ** 2, -1) <= 5.0 ** 2] = 2
        image = vtkImageData()
        image.SetDimensions(*map(int, size))
        image.SetSpacing(*spacing)
        image.SetOrigin(*origin)
        image.SetDirectionMatrix(*direction.ravel())
        scalars = numpy_to_vtk(np.ascontiguousarray(labels.astype(np.uint8).transpose(2, 1, 0)).ravel(), deep=True)
        scalars.SetName("labels")
        image.GetPointData().SetScalars(scalars)
        writer = vtkXMLImageDataWriter()
        writer.SetFileName(str(folder / name))
        writer.SetInputData(image)
        writer.Write()
        paths.append(folder / name)
    return paths[0], paths[1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", nargs="?", type=Path, default=None)
    parser.add_argument("target", nargs="?", type=Path, default=None)
    parser.add_argument("--label", type=int, default=1)
    parser.add_argument("--target-vertices", type=int, default=400)
    parser.add_argument("--plugin", type=Path, default=REPO / "xml" / "ModalMorph.xml")
    parser.add_argument("--out", type=Path, default=Path("out") / "pvpython_labels")
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--screenshot", action="store_true")
    args = parser.parse_args()
    if (args.source is None) != (args.target is None):
        parser.error("give both SOURCE and TARGET, or neither")

    from paraview import servermanager
    from paraview.simple import LoadPlugin, OpenDataFile, ProgrammableFilter
    from vtkmodules.util.numpy_support import vtk_to_numpy

    if str(REPO / "python") not in sys.path:
        sys.path.insert(0, str(REPO / "python"))
    LoadPlugin(str(args.plugin), ns=globals())
    source, target = (args.source, args.target) if args.source else write_example_images(args.out)
    script = EXTRACT.format(python=str(REPO / "python"), label=args.label, vertices=args.target_vertices)
    surfaces = []
    for path in (source, target):
        surface = ProgrammableFilter(Input=OpenDataFile(str(path)), OutputDataSetType="vtkPolyData", Script=script)
        surface.UpdatePipeline()
        points = servermanager.Fetch(surface).GetPoints()
        if points is None or points.GetNumberOfPoints() == 0:
            raise SystemExit(f"{path}: no surface for label {args.label}; see the error above")
        centre = vtk_to_numpy(points.GetData()).mean(axis=0)
        print(f"{path.name}: label {args.label} surface with {points.GetNumberOfPoints()} vertices, centred at "
              f"({centre[0]:.2f}, {centre[1]:.2f}, {centre[2]:.2f}) mm")
        surfaces.append(surface)
    match = ModalMatchFilter(Source=surfaces[0], Target=surfaces[1])  # noqa: F821 -- defined by LoadPlugin
    morph = LagrangeMorphFilter(Source=surfaces[0], Target=surfaces[1], Steps=args.steps)  # noqa: F821
    morph.UpdatePipelineInformation()
    match.UpdatePipeline()
    matched = servermanager.Fetch(match).GetPointData().GetArray("MatchedTarget")
    count = int((vtk_to_numpy(matched) >= 0).sum())
    print(f"{count} of {matched.GetNumberOfTuples()} source vertices matched")
    times = list(morph.TimestepValues)
    for t in times:
        morph.UpdatePipeline(t)
        fields = servermanager.Fetch(morph).GetFieldData()
        print(f"t = {t:7.3f}   mean distance {fields.GetArray('MeanDistance').GetValue(0):.4f}   "
              f"Hausdorff {fields.GetArray('Hausdorff').GetValue(0):.4f} (of the target's diagonal)")
    if args.screenshot:
        from paraview.simple import ColorBy, CreateRenderView, Delete, Render, SaveScreenshot, Show
        view = CreateRenderView(ViewSize=[800, 600])
        target_display = Show(surfaces[1], view)
        target_display.Opacity = 0.3
        ColorBy(Show(morph, view), ("POINTS", "DistanceToTarget"))
        view.ViewTime = times[len(times) // 2]
        view.ResetCamera()
        Render(view)
        SaveScreenshot(str(args.out / "labels_morph.png"), view, ImageResolution=[800, 600])
        print(f"wrote {args.out / 'labels_morph.png'}")
        Delete(view)
    return 0


if __name__ == "__main__":
    sys.exit(main())
