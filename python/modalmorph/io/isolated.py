"""Run a VTK file reader where a crash cannot take the calling process down.

VTK's readers trust their files: a truncated binary .ply made ``vtkPLYReader`` write past its
buffers and the whole process died with SIGSEGV.  Checking every format's every field by hand would
mean writing a second reader per format, so instead the reader runs in a forked child: the child
reads, and hands the polydata back as a VTK XML string (which our own writer produced, so the
parent's XML reader can trust it); a child killed by a signal, or one that reports an error, becomes
a :class:`~modalmorph.errors.ModalMorphError` in the parent.  The child's terminal output goes to
/dev/null, and its VTK messages are sent back and summarised in one line.  Where ``os.fork`` does
not exist (Windows) the reader runs in-process, its messages still collected.
"""
from __future__ import annotations

import faulthandler
import os
import signal
from typing import Callable, Optional

from vtkmodules.vtkCommonDataModel import vtkPolyData
from vtkmodules.vtkIOXML import vtkXMLPolyDataReader, vtkXMLPolyDataWriter

from ..errors import ModalMorphError
from .messages import vtk_messages

#: A function that reads one file and returns (its output, VTK's error text or None).
Read = Callable[[], "tuple[Optional[vtkPolyData], Optional[str]]"]


def _checked(read: Read) -> tuple[Optional[vtkPolyData], Optional[str]]:
    """Run ``read`` with VTK's messages collected; the error text is VTK's first error, if any."""
    with vtk_messages() as messages:
        out, error = read()
    return out, messages.error() or error


def read_isolated(read: Read, what: str) -> vtkPolyData:
    """The polydata ``read()`` returns, read in a child process when the platform can fork.

    Parameters
    ----------
    read : callable
        Builds and runs the VTK reader; returns its output and an error text (or None).
    what : str
        The file, for messages.

    Raises
    ------
    ModalMorphError
        When the reader crashed (the child died of a signal), reported an error, or read nothing.
    """
    if not hasattr(os, "fork"):
        out, error = _checked(read)
        return _result(out, error, what)
    rfd, wfd = os.pipe()
    pid = os.fork()
    if pid == 0:  # pragma: no cover -- the child; its coverage is the parent's result
        status = 1
        try:
            os.close(rfd)
            faulthandler.disable()  # its crash report would reach the terminal through its own fd
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, 1)
            os.dup2(null, 2)
            out, error = _checked(read)
            payload = b"E" + error.encode("utf-8", "replace") if error else b"K" + _to_xml(out)
            with os.fdopen(wfd, "wb") as pipe:
                pipe.write(payload)
            status = 0
        finally:
            os._exit(status)
    os.close(wfd)
    with os.fdopen(rfd, "rb") as pipe:
        payload = pipe.read()
    _, status = os.waitpid(pid, 0)
    if os.WIFSIGNALED(status):
        sig = os.WTERMSIG(status)
        name = _signal_name(sig)
        raise ModalMorphError(f"{what}: the VTK reader crashed on this file ({name}); it is truncated "
                              "or corrupt: export it again")
    if os.WEXITSTATUS(status) != 0 or not payload:
        raise ModalMorphError(f"{what}: the VTK reader failed on this file; it is truncated or "
                              "corrupt: export it again")
    if payload[:1] == b"E":
        return _result(None, payload[1:].decode("utf-8", "replace"), what)
    return _result(_from_xml(payload[1:]), None, what)


def _result(out: Optional[vtkPolyData], error: Optional[str], what: str) -> vtkPolyData:
    if error:
        raise ModalMorphError(f"{what}: not a readable file of its type ({error}); export it again")
    if out is None or not out.IsA("vtkPolyData") or out.GetNumberOfPoints() == 0:
        raise ModalMorphError(f"{what}: could not read a non-empty polydata from it")
    return out


def _to_xml(pd: vtkPolyData) -> bytes:
    """The polydata as VTK XML with inline base64 data (plain ASCII on every VTK version)."""
    writer = vtkXMLPolyDataWriter()
    writer.SetInputData(pd)
    writer.SetDataModeToBinary()
    writer.WriteToOutputStringOn()
    writer.Write()
    text = writer.GetOutputString()
    return text if isinstance(text, bytes) else text.encode("ascii")


def _from_xml(data: bytes) -> vtkPolyData:
    with vtk_messages():
        reader = vtkXMLPolyDataReader()
        reader.ReadFromInputStringOn()
        reader.SetInputString(data.decode("ascii"))
        reader.Update()
    out = vtkPolyData()
    out.ShallowCopy(reader.GetOutput())
    return out


def _signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"
