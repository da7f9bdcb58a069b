"""The ``modalmorph`` command: ``match``, ``morph`` and ``demo``.

Exit codes: 0 success; 1 a batch with failed rows (see its summary.csv); 2 bad input, parameters
or output place (one line on stderr naming the problem; argparse's own errors included); 128 + N
when stopped by signal N (130 SIGINT, 143 SIGTERM), the previous outputs then unchanged.
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
import typing
import warnings
from dataclasses import fields
from pathlib import Path

from ..errors import ModalMorphError, ModalMorphWarning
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
    """Progress on stderr (silent when ``quiet``): on a terminal a one-line bar redrawn in place;
    otherwise (a log file, a pipe, a CI job) one plain line per stage, without the carriage
    returns that would pile every redraw onto one line of the log."""

    def __init__(self, quiet: bool = False, width: int = 30,
                 stream: typing.Optional[typing.TextIO] = None) -> None:
        self.quiet, self.width = quiet, width
        self.stream = sys.stderr if stream is None else stream
        isatty = getattr(self.stream, "isatty", None)
        self.redraw = bool(isatty()) if callable(isatty) else False
        self.stage: typing.Optional[str] = None
        self.open = False                        # a bar is drawn and its line not ended yet

    def __call__(self, fraction: float, message: str) -> None:
        if self.quiet:
            return
        if not self.redraw:
            if message != self.stage:
                self.stage = message
                self.stream.write(f"modalmorph: {100 * fraction:3.0f}% {message}\n")
                self.stream.flush()
            return
        filled = int(round(self.width * min(max(fraction, 0.0), 1.0)))
        line = f"\r[{'#' * filled}{' ' * (self.width - filled)}] {100 * fraction:3.0f}% {message:<20}"
        self.stream.write(line)
        self.open = fraction < 1.0
        if not self.open:
            self.stream.write("\n")
        self.stream.flush()

    def end_line(self) -> None:
        """End the bar's line if one is drawn, so that a message can follow on its own line."""
        if self.open:
            self.stream.write("\n")
            self.open = False


class ArgumentParser(argparse.ArgumentParser):
    """argparse's parser, its usage errors one line on stderr with exit code 2 (argparse prints
    the whole usage first).  Sub-command parsers are of the same class (argparse's default), so
    every sub-command gets this."""

    def error(self, message: str) -> typing.NoReturn:
        sys.stderr.write(f"modalmorph: error: {' '.join(message.split())} "
                         f"({self.prog} -h lists the options)\n")
        sys.exit(2)


class Interrupted(Exception):
    """Raised in the main thread by SIGTERM (and SIGHUP), so clean-up code runs as for SIGINT."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _interrupted(signum: int, frame) -> None:
    raise Interrupted(signum)


def _error(message: str, progress: ProgressBar) -> int:
    progress.end_line()
    sys.stderr.write(f"modalmorph: error: {' '.join(message.split())}\n")
    return 2


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``modalmorph`` command."""
    parser = ArgumentParser(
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
    q = sub.add_parser("sequence", help="one morph through keyframes K0 K1 ... Kn on K0's mesh",
                       description="One morph through keyframes K0 K1 ... Kn (e.g. cardiac phases), "
                       "on K0's mesh throughout; keyframe i is at time i (OUT.json: keyframe_times).")
    q.add_argument("keyframes", type=Path, nargs="+", help="keyframe shapes (.vtp .vtk .stl .ply .obj "
                   ".csv .txt) or label images (.nii .nii.gz .nrrd .nhdr .mha .mhd .vti), at least 2")
    q.add_argument("-o", "--output", type=Path, required=True, help="output collection (.pvd)")
    q.add_argument("--periodic", action="store_true", help="return from the last keyframe to K0")
    q.add_argument("--frames-per-segment", type=int, default=None, metavar="N",
                   help="frames each segment adds (keyframe i is frame i N) [default: frames - 1]")
    q.add_argument("--quiet", action="store_true", help="no progress bar")
    add_label_options(q)
    add_engine_options(q)
    d = sub.add_parser("demo", help="morph the embedded Sunnybrook LV contours and draw pictures")
    d.add_argument("-o", "--output", type=Path, default=Path("modalmorph-demo"),
                   help="output folder [default: modalmorph-demo]")
    d.add_argument("--quiet", action="store_true", help="no progress bar")
    add_engine_options(d)
    add_batch_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command; returns the exit code.  ModalMorph warnings (e.g. frames that fold) are
    printed after a successful command, one line on stderr each (a failed command wrote nothing
    they could be about: its one line is the error)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ModalMorphWarning)
        code = _run(argv)
    for w in caught:
        if not issubclass(w.category, ModalMorphWarning):
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
        elif code == 0:
            sys.stderr.write(f"modalmorph: warning: {w.message}\n")
    return code


def _run(argv: list[str] | None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # -h (0) or a usage error (2), already printed
        return exc.code if isinstance(exc.code, int) else 2
    progress = ProgressBar(args.quiet)
    handlers = {}
    if threading.current_thread() is threading.main_thread():
        handlers = {s: signal.signal(s, _interrupted) for s in (signal.SIGTERM, getattr(signal, "SIGHUP", None))
                    if s is not None and signal.getsignal(s) is not None}
    try:
        from . import commands
        if args.command == "match":
            commands.run_match(args.source, args.target, args.output, engine_kwargs(args), progress,
                               label_kwargs(args))
        elif args.command == "morph":
            commands.run_morph(args.source, args.target, args.output, engine_kwargs(args), progress,
                               label_kwargs(args))
        elif args.command == "sequence":
            commands.run_sequence(args.keyframes, args.output, engine_kwargs(args), progress,
                                  args.periodic, args.frames_per_segment, label_kwargs(args))
        elif args.command == "batch":
            from .cohort import run_batch_command
            return run_batch_command(args, progress)
        else:
            commands.run_demo(args.output, engine_kwargs(args), progress)
    except ModalMorphError as exc:
        return _error(str(exc), progress)
    except ImportError as exc:
        return _error(f"{exc}; install the extras: pip install 'modalmorph[demo]'", progress)
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        return _error(f"{where}{exc.strerror or exc}", progress)
    except MemoryError:
        return _error("out of memory; try --scale reduced or fewer --nodes", progress)
    except KeyboardInterrupt:
        _error("interrupted (SIGINT); the previous outputs are unchanged", progress)
        return 128 + signal.SIGINT
    except Interrupted as exc:
        _error(f"interrupted ({exc}); the previous outputs are unchanged", progress)
        return 128 + exc.signum
    finally:
        for s, handler in handlers.items():
            signal.signal(s, handler)
    return 0


if __name__ == "__main__":
    sys.exit(main())
