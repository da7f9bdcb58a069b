"""Publishing a result's files: the complete new set is written beside the old one, then switched in.

A result is a few names in one folder: ``OUT.pvd``, ``OUT.json`` and the folder ``OUT_frames/`` of a
morph, or one ``.vtp`` of a match.  An :class:`OutputSet`

1. when opened, before any computation: checks that every name can be written (no folder where a
   file goes, no file of the user's in a folder it replaces, none of the inputs), creates the
   missing parent folders, removes the staging folders of killed runs, and creates its own staging
   folder ``.<name>.staging-<pid>-<random>`` beside the outputs -- so an unwritable place is
   reported before the work, not after it;
2. lets the caller write the new files into the staging folder (:meth:`OutputSet.path`);
3. on :meth:`OutputSet.commit`, under an exclusive lock on the folder (a concurrent writer of the
   same names waits) and with SIGINT, SIGTERM and SIGHUP held back: exchanges the new folder with
   the old in one rename (Linux ``renameat2(RENAME_EXCHANGE)``; elsewhere two renames), replaces
   each file with one ``os.replace``, and only then deletes the old set from the staging folder.

An error, SIGINT or SIGTERM before the switch removes the staging folder and leaves the old set
untouched.  A staging folder whose writer was killed (SIGKILL, power loss) is recognised by its
free lock and removed by the next run that writes there.  Everything is created with the process's
umask (``tempfile`` would create 0600 files and 0700 folders).
"""
from __future__ import annotations

import ctypes
import errno
import os
import re
import secrets
import shutil
import signal
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Optional, Sequence

from ..errors import ModalMorphError

try:
    import fcntl
except ImportError:  # pragma: no cover -- Windows: no advisory locks; writers are not serialised
    fcntl = None

_HELD_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP")
                      if hasattr(signal, name))


class OutputSet:
    """The files of one result, staged beside the old ones and switched in by :meth:`commit`.

    Parameters
    ----------
    files : sequence of path
        Output files, all in one folder.
    folder : path, optional
        An output folder in the same folder as ``files``, replaced as a whole.
    folder_entries : str, optional
        Regular expression every name already in ``folder`` must match (the names this program
        writes there); anything else is the user's and the output is refused rather than deleted.
    inputs : sequence of path
        Files the result is computed from: an output that is one of them is refused.

    Use it as a context manager; leaving the block without :meth:`commit` discards the staging.
    """

    def __init__(self, files: Sequence[os.PathLike], folder: Optional[os.PathLike] = None,
                 folder_entries: Optional[str] = None, inputs: Sequence[os.PathLike] = ()) -> None:
        self.files = [Path(f) for f in files]
        self.folder = None if folder is None else Path(folder)
        members = self.files + ([self.folder] if self.folder is not None else [])
        if not members:
            raise ValueError("an OutputSet needs at least one file or folder")
        self.parent = members[0].parent
        if any(m.parent != self.parent for m in members):
            raise ValueError("the outputs of one set must share a folder")
        self.main = members[0]
        self._entries = re.compile(folder_entries) if folder_entries else None
        self._inputs = [Path(p) for p in inputs]
        self._stage: Optional[Path] = None
        self._stage_fd: Optional[int] = None
        self._made: list[Path] = []

    # --- opening ---------------------------------------------------------------------------------

    def __enter__(self) -> "OutputSet":
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.discard()

    def open(self) -> None:
        """Check the outputs, create the missing parent folders and the staging folder."""
        for f in self.files:
            if f.is_dir():
                raise ModalMorphError(f"{f} is a folder; remove it or choose another output name")
        if self.folder is not None:
            self._check_folder(self.folder)
        self._check_inputs()
        self._make_parent()
        if not os.access(self.parent, os.W_OK | os.X_OK):
            self._undo_parent()
            raise ModalMorphError(f"{self.main}: the folder {self.parent} is not writable; choose "
                                  "another output place")
        remove_stale_staging(self.parent, self.main.name)
        stage = self.parent / f".{self.main.name}.staging-{os.getpid()}-{secrets.token_hex(4)}"
        try:
            os.mkdir(stage)
            self._stage = stage
            self._stage_fd = _locked_fd(stage, blocking=True)
            if self.folder is not None:
                os.mkdir(stage / self.folder.name)
        except OSError as exc:
            self.discard()
            raise ModalMorphError(f"{self.main}: cannot write in {self.parent} ({_reason(exc)}); "
                                  "choose another output place") from None

    def _check_folder(self, folder: Path) -> None:
        if folder.exists() and not folder.is_dir():
            raise ModalMorphError(f"{folder} is a file, where the output's folder goes; remove it or "
                                  "choose another output name")
        if folder.is_dir():
            foreign = sorted(e.name for e in folder.iterdir()
                             if self._entries is None or not self._entries.fullmatch(e.name))
            if foreign:
                raise ModalMorphError(f"{folder} holds {foreign[0]!r}"
                                      f"{f' and {len(foreign) - 1} more' if len(foreign) > 1 else ''}, "
                                      "which ModalMorph did not write; move it away or choose another "
                                      "output name")

    def _check_inputs(self) -> None:
        inputs = [p.resolve() for p in self._inputs if p.exists()]
        for f in self.files:
            for p in inputs:
                if f.resolve() == p or (f.exists() and os.path.samefile(f, p)):
                    raise ModalMorphError(f"the output {f} is the input {p}; choose another output "
                                          "name (the input would be overwritten)")
        if self.folder is not None:
            top = self.folder.resolve()
            for p in inputs:
                if top == p or top in p.parents:
                    raise ModalMorphError(f"the input {p} is inside the output folder {self.folder}, "
                                          "which is replaced; choose another output name")

    def _make_parent(self) -> None:
        missing = []
        p = self.parent
        while not p.exists() and p != p.parent:
            missing.append(p)
            p = p.parent
        for p in reversed(missing):
            try:
                os.mkdir(p)
            except OSError as exc:
                self._undo_parent()
                raise ModalMorphError(f"{self.main}: cannot create the folder {p} ({_reason(exc)}); "
                                      "choose another output place") from None
            self._made.append(p)

    def _undo_parent(self) -> None:
        for p in reversed(self._made):
            try:
                p.rmdir()
            except OSError:
                break
        self._made = []

    # --- writing and publishing ------------------------------------------------------------------

    def path(self, name: str | os.PathLike) -> Path:
        """Where to write the output ``name`` (a file of the set, or a file in its folder, given
        as ``folder_name/file_name``) while it is staged."""
        if self._stage is None:
            raise RuntimeError("the OutputSet is not open")
        return self._stage / name

    def commit(self) -> None:
        """Switch the staged set in (see the module's description) and delete the old one."""
        if self._stage is None:
            raise RuntimeError("the OutputSet is not open")
        stage = self._stage
        try:
            with _directory_lock(self.parent), _signals_held():
                if self.folder is not None:
                    _exchange(stage / self.folder.name, self.folder)
                for f in self.files:
                    os.replace(stage / f.name, f)
        except OSError as exc:
            raise ModalMorphError(f"{self.main}: could not put the output in place ({_reason(exc)})") from None
        self._made = []
        self.discard()

    def discard(self) -> None:
        """Remove the staging folder (and the parent folders this set created, if still empty)."""
        if self._stage is not None:
            shutil.rmtree(self._stage, ignore_errors=True)
            self._stage = None
        if self._stage_fd is not None:
            os.close(self._stage_fd)
            self._stage_fd = None
        self._undo_parent()


def remove_stale_staging(folder: Path, name: str) -> list[Path]:
    """Remove the staging folders for output ``name`` in ``folder`` whose writer is gone (their lock
    is free); returns them."""
    pattern = re.compile(rf"\.{re.escape(name)}\.staging-\d+-[0-9a-f]+")
    removed = []
    try:
        entries = list(folder.iterdir())
    except OSError:
        return removed
    for entry in entries:
        if not pattern.fullmatch(entry.name) or not entry.is_dir():
            continue
        try:
            fd = _locked_fd(entry, blocking=False)
        except OSError:
            continue
        try:
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry)
        finally:
            os.close(fd)
    return removed


def _locked_fd(folder: Path, blocking: bool) -> int:
    """An open descriptor of ``folder`` holding an exclusive flock (BlockingIOError when taken)."""
    fd = os.open(folder, os.O_RDONLY)
    if fcntl is not None:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except OSError:
            os.close(fd)
            raise
    return fd


@contextmanager
def _directory_lock(folder: Path) -> Iterator[None]:
    """Exclusive lock on ``folder`` for the switch: concurrent writers there take turns."""
    fd = _locked_fd(folder, blocking=True)
    try:
        yield
    finally:
        os.close(fd)


@contextmanager
def _signals_held() -> Iterator[None]:
    """Defer SIGINT, SIGTERM and SIGHUP until the block is done, then deliver them.

    Python-level handlers are swapped rather than the thread's signal mask blocked: a signal the
    kernel hands to another thread (BLAS workers) would otherwise still interrupt the block.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    # A handler installed from C (pvpython's, Slicer's) reads as None and cannot be put back from
    # Python: such signals are left alone.
    held = [s for s in _HELD_SIGNALS if signal.getsignal(s) is not None]
    previous = {s: signal.signal(s, lambda number, frame: pending.append(number)) for s in held}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        for s in dict.fromkeys(pending):
            signal.raise_signal(s)


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _renameat2():
    try:
        function = ctypes.CDLL(None, use_errno=True).renameat2
    except (AttributeError, OSError):
        return None
    function.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    function.restype = ctypes.c_int
    return function


_RENAMEAT2 = _renameat2()


def _exchange(new: Path, old: Path) -> None:
    """Put folder ``new`` at ``old``'s place in one rename; the previous ``old`` ends at ``new``."""
    if not old.exists():
        os.rename(new, old)
        return
    if _RENAMEAT2 is not None:
        if _RENAMEAT2(_AT_FDCWD, os.fsencode(new), _AT_FDCWD, os.fsencode(old), _RENAME_EXCHANGE) == 0:
            return
        code = ctypes.get_errno()
        if code not in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EOPNOTSUPP):
            raise OSError(code, os.strerror(code), str(old))
    # No exchange on this system or filesystem: two renames, the old folder kept until both are done.
    aside = new.with_name(new.name + ".old")
    os.rename(old, aside)
    os.rename(new, old)
    os.rename(aside, new)


def _reason(exc: OSError) -> str:
    """The OS's reason for a failure, without the (possibly hidden staging) path it names."""
    return exc.strerror or type(exc).__name__
