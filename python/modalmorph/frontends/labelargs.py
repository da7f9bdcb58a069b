"""Command-line arguments for label-image inputs (``--label``, ``--target-vertices``, ...), shared by
``modalmorph match``, ``morph``, ``sequence`` and ``batch``."""
from __future__ import annotations

import argparse

#: Extraction defaults, as :func:`modalmorph.io.labels.surface_from_labels` has them.
SMOOTHING_ITERATIONS = 20
PASS_BAND = 0.1


def add_label_options(parser: argparse.ArgumentParser) -> None:
    """The label-image flags (used only when an input is .nii .nii.gz .nrrd .nhdr .mha .mhd .vti)."""
    g = parser.add_argument_group("label images (.nii .nii.gz .nrrd .nhdr .mha .mhd .vti)")
    g.add_argument("--label", type=int, default=None,
                   help="label to extract [default: the image's only non-zero label]")
    g.add_argument("--target-vertices", type=int, default=None,
                   help="decimate the surface (contour) to about this many vertices "
                        "[default: 800 in 3D, 400 in 2D, so the dense path applies]")
    g.add_argument("--smoothing-iterations", type=int, default=SMOOTHING_ITERATIONS,
                   help=f"windowed-sinc smoothing iterations, 0 for none [default: {SMOOTHING_ITERATIONS}]")
    g.add_argument("--pass-band", type=float, default=PASS_BAND,
                   help=f"windowed-sinc pass band in (0, 2], lower smooths more [default: {PASS_BAND}]")
    g.add_argument("--all-components", action="store_true",
                   help="keep every connected piece [default: only the largest]")
    g.add_argument("--extractor", choices=("auto", "surface-nets", "flying-edges"), default="auto",
                   help="vtkSurfaceNets (VTK >= 9.3) or vtkDiscreteFlyingEdges [default: auto]")


def label_kwargs(args: argparse.Namespace) -> dict:
    """Keyword arguments of :func:`modalmorph.io.labels.surface_from_labels` from the flags."""
    return dict(label=args.label, target_vertices=args.target_vertices,
                smoothing_iterations=args.smoothing_iterations, pass_band=args.pass_band,
                largest_component=not args.all_components, extractor=args.extractor)
