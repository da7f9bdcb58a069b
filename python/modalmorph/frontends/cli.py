"""The ``modalmorph`` command: ``match``, ``morph`` and ``demo``.

Exit codes: 0 success, 1 a batch with failed rows (see its summary.csv), 2 bad input or parameters (one
line on stderr naming the problem).
"""
from __future__ import annotations

import argparse
import sys
import typing
from dataclasses import fields
from pathlib import Path

from ..errors import ModalMorphError
from ..options import CHOICES, DEFAULTS, Options, option_help
from .cohort import add_batch_parser
from .labelargs import add_label_options, label_kwargs

#: Flags that do not follow the option's name with dashes.
_FLAG_NAMES = {"E": "--E", "nu": "--nu", "rho": "--rho", "k": "--k"}


def _flag(name: str) -> str:
    return _FLAG_NAMES.get(name, "--" + name.replace("_", "-"))


def _scalar_type(annotation) -> type:
    text = str(annotation)
    if "int" in text and "float" not in text:
        return int
    if "float" in text:
        return float
    return str


def add_engine_options(parser: argparse.ArgumentParser) -> None:
    """One flag per engine option, typed and documented from :class:`Options`."""
    hints = typing.get_type_hints(Options)
    helps = option_help()
    group = parser.add_argument_group("method options (defaults are the engine's)")
    for f in fields(Options):
        kwargs = dict(dest=f.name, default=None, help=f"{helps.get(f.name, '')} "
                      f"[default: {getattr(DEFAULTS, f.name)}]".replace("%", "%%"))
        if f.name == "damping":
            kwargs.update(nargs=2, type=float, metavar=("Z1", "Z2"))
        elif f.name in CHOICES:
            kwargs.update(choices=CHOICES[f.name])
        elif f.name == "dim":
            kwargs.update(type=int, choices=(2, 3))
        else:
            kwargs.update(type=_scalar_type(hints[f.name]))
        group.add_argument(_flag(f.name), **kwargs)


def engine_kwargs(args: argparse.Namespace) -> dict:
    """The options the user gave (the rest keep the engine's defaults)."""
    return {f.name: getattr(args, f.name) for f in fields(Options) if getattr(args, f.name) is not None}


class ProgressBar:
    """A one-line text progress bar on stderr (silent when ``quiet``)."""

    def __init__(self, quiet: bool = False, width: int = 30) -> None:
        self.quiet, self.width = quiet, width

    def __call__(self, fraction: float, message: str) -> None:
        if self.quiet:
            return
        filled = int(round(self.width * min(max(fraction, 0.0), 1.0)))
        line = f"\r[{'#' * filled}{' ' * (self.width - filled)}] {100 * fraction:3.0f}% {message:<20}"
        sys.stderr.write(line)
        if fraction >= 1.0:
            sys.stderr.write("\n")
        sys.stderr.flush()


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``modalmorph`` command."""
    parser = argparse.ArgumentParser(
        prog="modalmorph",
        description="Physics-based morphing of 2D contours and 3D surfaces (FEM modal matching and "
                    "Lagrange's equation).")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, what, suffix in (("match", "match two shapes' nodes", ".vtp"),
                               ("morph", "transitional shapes from SOURCE to TARGET", ".pvd")):
        p = sub.add_parser(name, help=what, description=what)
        p.add_argument("source", type=Path, help="source shape (.vtp .vtk .stl .ply .obj .csv .txt) or label "
                       "image (.nii .nii.gz .nrrd .nhdr .mha .mhd .vti)")
        p.add_argument("target", type=Path, help="target shape, same formats")
        p.add_argument("-o", "--output", type=Path, required=True, help=f"output file ({suffix})")
        p.add_argument("--quiet", action="store_true", help="no progress bar")
        add_label_options(p)
        add_engine_options(p)
    d = sub.add_parser("demo", help="morph the embedded Sunnybrook LV contours and draw pictures")
    d.add_argument("-o", "--output", type=Path, default=Path("modalmorph-demo"),
                   help="output folder [default: modalmorph-demo]")
    d.add_argument("--quiet", action="store_true", help="no progress bar")
    add_engine_options(d)
    add_batch_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command; returns the exit code."""
    args = build_parser().parse_args(argv)
    progress = ProgressBar(args.quiet)
    try:
        from . import commands
        if args.command == "match":
            commands.run_match(args.source, args.target, args.output, engine_kwargs(args), progress,
                               label_kwargs(args))
        elif args.command == "morph":
            commands.run_morph(args.source, args.target, args.output, engine_kwargs(args), progress,
                               label_kwargs(args))
        elif args.command == "batch":
            from .cohort import run_batch_command
            return run_batch_command(args, progress)
        else:
            commands.run_demo(args.output, engine_kwargs(args), progress)
    except ModalMorphError as exc:
        sys.stderr.write(("\n" if not args.quiet else "") + f"modalmorph: error: {exc}\n")
        return 2
    except ImportError as exc:
        sys.stderr.write(f"modalmorph: error: {exc}; install the extras: pip install 'modalmorph[demo]'\n")
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
