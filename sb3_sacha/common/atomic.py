"""Writing outputs safely: checked before the work starts, written through a temporary name next to the target and
renamed into place on success, and kept in a temporary file (whose name is printed) when the target still fails."""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

__all__ = ["OutputError", "atomic_dir", "atomic_file", "check_writable", "keep_in_temp"]


class OutputError(OSError):
    """An output that cannot be written; the message names the user's path, never a temporary one."""

    def __init__(self, path: str | os.PathLike, reason: str) -> None:
        super().__init__(f"cannot write {path}: {reason}")
        self.path = Path(path)
        self.reason = reason

    def __str__(self) -> str:
        return str(self.args[0])


def _reason(error: OSError) -> str:
    return error.strerror or str(error)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _existing_ancestor(path: Path) -> Path:
    """The nearest folder above ``path`` (or ``path`` itself) that exists."""
    current = path
    while not current.exists():
        if current.parent == current:
            break
        current = current.parent
    return current


def check_writable(path: str | os.PathLike, option: str, folder: bool = False) -> None:
    """ValueError (one line, naming ``option`` and ``path``) unless ``path`` can be written now.

    A file (``folder=False``) must not be a folder; a folder must not be a file; the nearest existing folder above it
    must be a folder in which a file can really be created (a probe file is made and removed, so read-only file
    systems and permissions are both seen). Missing folders in between are created later by the writers.
    """
    path = Path(path)
    if folder and path.exists() and not path.is_dir():
        raise ValueError(f"{option} {path}: exists and is not a folder")
    if not folder and path.is_dir():
        raise ValueError(f"{option} {path}: is a folder, expected a file name")
    start = path if folder else path.parent
    anchor = _existing_ancestor(start if str(start) else Path("."))
    if not anchor.is_dir():
        raise ValueError(f"{option} {path}: {anchor} is a file, not a folder")
    try:
        handle, probe = tempfile.mkstemp(dir=anchor, prefix=".sb3-sacha-probe-")
    except OSError as error:
        reason = "it accepts no new files" if error.errno == errno.ENOENT else _reason(error)  # e.g. /proc
        raise ValueError(f"{option} {path}: cannot write in {anchor} ({reason})") from None
    os.close(handle)
    os.unlink(probe)


@contextlib.contextmanager
def _reported_as(path: Path) -> Iterator[None]:
    """An OS error inside becomes an :class:`OutputError` naming ``path`` (an OutputError passes as it is)."""
    try:
        yield
    except OutputError:
        raise
    except OSError as error:
        raise OutputError(path, _reason(error)) from None


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path (same folder and suffix as ``path``) to write; it replaces ``path`` on success.

    An OS error while making, writing or renaming the temporary file is an :class:`OutputError` naming ``path``.
    """
    path = Path(path)
    with _reported_as(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        handle, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}")
    os.close(handle)
    temporary = Path(name)
    try:
        with _reported_as(path):
            yield temporary
            os.chmod(temporary, 0o666 & ~_umask())
            os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a staging folder; on success its files move into ``path`` (created if missing, other files kept)."""
    path = Path(path)
    with _reported_as(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.partial-"))
    try:
        with _reported_as(path):
            yield staging
            os.chmod(staging, 0o777 & ~_umask())
            if not path.exists():
                os.replace(staging, path)
            else:
                for file in staging.iterdir():
                    os.replace(file, path / file.name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def keep_in_temp(write: Callable[[Path], None], name: str | os.PathLike, prefix: str = "sb3-sacha-") -> Path:
    """Write with ``write(path)`` into a new file in the system's temporary folder, named after ``name``; its path.

    The fallback of an output that could not be written where asked, so that finished work is never lost.
    """
    name = Path(name)
    handle, temporary = tempfile.mkstemp(prefix=f"{prefix}{name.stem}-", suffix=name.suffix)
    os.close(handle)
    write(Path(temporary))
    return Path(temporary)
