"""VTK's own messages, kept off the terminal and turned into one line of ours.

VTK reports a reader's or writer's trouble through its output window and its logger, several lines
each (file, line number, object address), in colour on a terminal.  :func:`vtk_messages` collects
them for the duration of a block instead, and :func:`first_error` picks the sentence worth showing.
"""
from __future__ import annotations

import re
from contextlib import contextmanager
from typing import Iterator

from vtkmodules.vtkCommonCore import vtkLogger, vtkOutputWindow, vtkStringOutputWindow


class Messages:
    """The VTK messages collected by :func:`vtk_messages` (text, as VTK printed it)."""

    def __init__(self, window: vtkStringOutputWindow) -> None:
        self._window = window

    @property
    def text(self) -> str:
        """Everything VTK said inside the block."""
        return self._window.GetOutput() or ""

    def error(self) -> str | None:
        """The first error's sentence, or None when VTK reported no error."""
        return first_error(self.text)


@contextmanager
def vtk_messages() -> Iterator[Messages]:
    """Collect VTK's output-window and logger messages instead of printing them.

    The previous output window and the logger's terminal verbosity are restored afterwards.
    """
    window = vtkStringOutputWindow()
    previous = vtkOutputWindow.GetInstance()
    verbosity = vtkLogger.GetCurrentVerbosityCutoff()
    vtkOutputWindow.SetInstance(window)
    vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_OFF)
    try:
        yield Messages(window)
    finally:
        vtkOutputWindow.SetInstance(previous)
        vtkLogger.SetStderrVerbosity(verbosity)


_LOCATION = re.compile(r"^(ERROR|Warning|Generic Warning): In .*, line \d+\s*$")
_OBJECT = re.compile(r"^\s*\w+ \(0x[0-9a-fA-F]+\): ")


def first_error(text: str) -> str | None:
    """The first ERROR's message from VTK's output, without its source location and object address
    (``"Cannot read points array from Points in piece 0."``); None when there is no error."""
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.startswith("ERROR"):
            rest = [ln for ln in lines[i + 1:i + 4] if ln.strip()] if _LOCATION.match(line) else [line]
            if not rest:
                return "VTK reported an error"
            message = _OBJECT.sub("", rest[0]).removeprefix("ERROR: ").strip()
            return " ".join(message.split()).rstrip(".") or "VTK reported an error"
    return None
