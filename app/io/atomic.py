"""Atomic file writes: a reader sees either the old file or the complete new one, never half.

The data goes to a temporary file in the target's directory (same file system, so the final
``os.replace`` is an atomic rename), is flushed and fsynced, then renamed onto the target. If
anything fails before the rename, the temporary file is removed and the old target is untouched.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from app.core.errors import InputError


def _current_umask() -> int:
    # os.umask can only be read by setting it; done once at import, before threads exist.
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _current_umask()


def _oserror_message(path: Path, err: OSError) -> str:
    reason = err.strerror or str(err) or type(err).__name__
    return " ".join(f"{path}: cannot write: {reason}".split())


@contextlib.contextmanager
def atomic_writer(path: str | os.PathLike, *, text: bool = False) -> Iterator[IO]:
    """Open a temporary file that replaces ``path`` when the ``with`` block ends without error.

    Parameters
    ----------
    path : str or path-like
        The target file. Missing parent directories are created.
    text : bool
        Open in text mode (UTF-8, ``\\n`` line endings) instead of binary.

    Yields
    ------
    file object
        Write the whole content to it. If the block raises, the temporary file is deleted, the
        target is left as it was and the exception propagates.

    Raises
    ------
    InputError
        If the directory cannot be created or the file cannot be written or renamed; the
        message names ``path``.
    """
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    except OSError as err:
        raise InputError(_oserror_message(target, err)) from err
    tmp = Path(tmp_name)
    handle: IO[Any] | None = None
    try:
        # mkstemp makes the file 0600; give the result the mode a plain open() would have
        # (or keep the mode of the file being replaced).
        if hasattr(os, "fchmod"):
            try:
                mode = stat.S_IMODE(target.stat().st_mode)
            except OSError:
                mode = 0o666 & ~_UMASK
            os.fchmod(fd, mode)
        if text:
            handle = open(fd, "w", encoding="utf-8", newline="\n")
        else:
            handle = open(fd, "wb")
        with handle as out:
            yield out
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, target)
    except BaseException as err:
        if handle is None:  # the fd is not owned by a file object yet
            with contextlib.suppress(OSError):
                os.close(fd)
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(err, OSError):
            raise InputError(_oserror_message(target, err)) from err
        raise
    _fsync_directory(target.parent)


def _fsync_directory(directory: Path) -> None:
    # Makes the rename itself durable on POSIX; not possible (nor needed) on Windows.
    with contextlib.suppress(OSError, AttributeError):
        dir_fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically.

    Parameters
    ----------
    path : str or path-like
        The target file; parent directories are created.
    data : bytes
        The complete new content.

    Raises
    ------
    InputError
        On any OS error (message names ``path``); the old file, if any, is unchanged.
    """
    with atomic_writer(path) as handle:
        handle.write(data)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """:func:`atomic_write_bytes` for ``text``, UTF-8 encoded with ``\\n`` line endings."""
    with atomic_writer(path, text=True) as handle:
        handle.write(text)
