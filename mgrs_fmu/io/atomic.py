"""Atomic files: built under a hidden temporary name beside the target, renamed onto it at the end.

A file being written is ``.NAME.PID.TOKEN.part`` in the target's directory (PID: the writing
process, TOKEN: random hex). When the writing block ends cleanly the file is renamed onto
``NAME`` in one step (``os.replace``); an exception, KeyboardInterrupt included, removes it and
leaves whatever was at ``NAME`` untouched. A process killed outright (SIGKILL, a SIGTERM that
no handler turns into an exception, a power cut) leaves its ``.part`` file behind, never a
partial ``NAME``: the next writer of the same ``NAME`` removes the ``.part`` files of writers
that no longer run.

Nothing here touches signal handlers: a library user's process keeps its own. The ``mgrs``
command turns SIGTERM into KeyboardInterrupt while it runs (:mod:`mgrs_fmu.cli.interrupts`),
so a terminated command cleans up as a Ctrl-C does.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
from collections.abc import Iterator, Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import h5py

from models.validation import InputTypeError, InputValueError

__all__ = ["PART_SUFFIX", "AtomicH5Writer", "atomic_path", "part_path", "remove_stale_parts", "stale_parts"]

PART_SUFFIX = ".part"
"""Ending of the hidden temporary file of an atomic write."""


def part_path(path: str | os.PathLike[str]) -> Path:
    """A fresh hidden temporary name beside ``path``: ``.NAME.PID.TOKEN.part``."""
    path = Path(path)
    return path.parent / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}{PART_SUFFIX}"


def _running(pid: int) -> bool:
    """Whether a process ``pid`` exists (one of another user counts as running)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, OSError):
        return True
    return True


def stale_parts(path: str | os.PathLike[str]) -> list[Path]:
    """The ``.part`` files beside ``path`` left by writers of ``path`` that no longer run.

    Only names of the form :func:`part_path` makes count; a file whose writer's process is
    still there (this one included) is not stale.
    """
    path = Path(path)
    pattern = re.compile(rf"\.{re.escape(path.name)}\.(\d+)\.[0-9a-f]+{re.escape(PART_SUFFIX)}")
    try:
        names = os.listdir(path.parent)
    except OSError:
        return []
    found = []
    for name in sorted(names):
        match = pattern.fullmatch(name)
        if match and not _running(int(match.group(1))):
            found.append(path.parent / name)
    return found


def remove_stale_parts(path: str | os.PathLike[str]) -> list[Path]:
    """Remove :func:`stale_parts` of ``path``; return the files removed."""
    removed = []
    for part in stale_parts(path):
        with contextlib.suppress(FileNotFoundError):
            part.unlink()
            removed.append(part)
    return removed


def _check_target(path: Path) -> None:
    if path.is_dir():
        raise IsADirectoryError(f"output path {path} is a directory")
    if not path.parent.is_dir():
        raise FileNotFoundError(f"output directory {path.parent} does not exist")


def _commit(tmp: Path, path: Path) -> None:
    """Rename ``tmp`` onto ``path``; ``tmp`` is gone whatever happens."""
    try:
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """A hidden temporary path to write, renamed onto ``path`` when the block ends cleanly.

    Parameters
    ----------
    path : str or path-like
        The file to write; its directory must exist.

    Yields
    ------
    pathlib.Path
        Where to write (nothing is created there beforehand).

    Raises
    ------
    FileNotFoundError, IsADirectoryError
        ``path``'s directory is missing, or ``path`` is a directory.

    Examples
    --------
    >>> with atomic_path("table.csv") as tmp:
    ...     tmp.write_text(text)
    """
    path = Path(path)
    _check_target(path)
    remove_stale_parts(path)
    tmp = part_path(path)
    try:
        yield tmp
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _commit(tmp, path)


class AtomicH5Writer:
    """An HDF5 file built under a :func:`part_path` beside ``path``, renamed onto ``path``
    only when the ``with`` block ends cleanly; single use.

    Subclasses lay out the file in :meth:`_create` and check it in :meth:`_finish`; an
    exception in either, or in the block, discards the file.

    Parameters
    ----------
    path : str or path-like
        The file to write.
    attrs : mapping, optional
        Root attributes (str, int, float, bool or numeric arrays), not those of
        ``_reserved_attrs``.
    """

    _reserved_attrs: tuple[str, ...] = ("format", "format_version")

    def __init__(self, path: str | os.PathLike[str], attrs: Mapping[str, Any] | None) -> None:
        self.path = Path(path)
        self.attrs = dict(attrs or {})
        self._refuse_reserved(self.attrs)
        self._file: h5py.File | None = None
        self._tmp: Path | None = None
        self._entered = False

    def _refuse_reserved(self, names: Mapping[str, Any]) -> None:
        reserved = sorted(set(names) & set(self._reserved_attrs))
        if reserved:
            raise InputValueError("attrs", f"none of the format's own attributes {list(self._reserved_attrs)}",
                                  str(reserved))

    def _create(self, f: h5py.File) -> None:
        raise NotImplementedError

    def _finish(self) -> None:
        """Last checks before the commit; raise to discard the file."""

    def set_attrs(self, **values: Any) -> None:
        """Add or replace root attributes while the file is open (not the format's own)."""
        f = self._opened()
        self._refuse_reserved(values)
        for name, value in values.items():
            f.attrs[name] = value

    def _opened(self) -> h5py.File:
        if self._file is None:
            name = type(self).__name__
            raise RuntimeError(f"{name} is not open: use it as `with {name}(...) as out:`")
        return self._file

    def __enter__(self):
        if self._entered:
            raise RuntimeError(f"{type(self).__name__} for {self.path} was used already")
        self._entered = True
        _check_target(self.path)
        remove_stale_parts(self.path)
        try:
            self._tmp = part_path(self.path)
            self._file = h5py.File(self._tmp, "x")
            for name, value in self.attrs.items():
                try:
                    self._file.attrs[name] = value
                except TypeError:
                    raise InputTypeError(f"attrs[{name!r}]", "str, int, float, bool or a numeric array",
                                         type(value).__name__) from None
            self._create(self._file)
        except BaseException:
            self._close(commit=False)
            raise
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._close(commit=exc_type is None)

    def _close(self, *, commit: bool) -> None:
        """Commit (run :meth:`_finish`, close, rename onto ``path``) or discard the file; the
        temporary file is gone afterwards whatever is raised on the way."""
        tmp, self._tmp = self._tmp, None
        try:
            if commit:
                self._finish()
                self._opened().close()
                _commit(tmp, self.path)
        finally:
            try:
                if self._file is not None:
                    with contextlib.suppress(Exception):
                        self._file.close()
                    self._file = None
            finally:
                if tmp is not None:
                    tmp.unlink(missing_ok=True)
