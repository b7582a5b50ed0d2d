"""Atomic file writes: a reader sees either the old file or the complete new one, never half.

The data goes to a temporary file in the target's directory (same file system, so the final
``os.replace`` is an atomic rename), is flushed and fsynced, then renamed onto the target. If
anything fails before the rename, the temporary file is removed and the old target is untouched.

A process killed before the rename leaves its temporary behind. Temporaries are named
``.<name>.<host>-<pid>.<random>.tmp`` so that :func:`remove_stale_temporaries` can tell a dead
writer's from a live one's: the next write of the same file removes them, and the application
and ``clone`` sweep their folders at start (``docs/DESIGN-DECISIONS.md``, "Crash and batch
safety").
"""

from __future__ import annotations

import contextlib
import os
import re
import socket
import stat
import tempfile
import time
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

#: A temporary written on another machine (a shared folder) is stale after this many seconds.
FOREIGN_STALE_SECONDS = 24 * 3600


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9_]", "_", socket.gethostname()) or "host"


def writer_tag() -> str:
    """``<host>-<pid>``: who writes a temporary (part of its name)."""
    return f"{_host()}-{os.getpid()}"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True  # exists (another user's), or cannot tell: keep it
    return True


def tag_is_stale(tag: str, mtime: float) -> bool:
    """Whether the writer ``<host>-<pid>`` of a file modified at ``mtime`` is gone.

    A writer on this machine is gone when its process is; one on another machine (a shared
    folder) after :data:`FOREIGN_STALE_SECONDS`; a name without a tag (older versions wrote
    ``.<name>.<random>.tmp``) is always stale.
    """
    host, _, pid = tag.rpartition("-")
    if not host or not pid.isdigit():
        return True
    if host == _host():
        return int(pid) != os.getpid() and not _pid_alive(int(pid))
    return time.time() - mtime > FOREIGN_STALE_SECONDS


def _temporary_tag(name: str) -> str | None:
    """The writer tag of a temporary's file name, ``""`` for an untagged one, ``None`` if the
    name is not one of this module's temporaries."""
    if not (name.startswith(".") and name.endswith(".tmp")):
        return None
    parts = name[1:-4].rsplit(".", 2)
    if len(parts) < 2 or not re.fullmatch(r"[a-z0-9_]{8}", parts[-1]):
        return None  # not mkstemp's random part: someone else's file
    if len(parts) == 3 and re.fullmatch(r"[A-Za-z0-9_]+-\d+", parts[1]):
        return parts[1]
    return ""


def remove_stale_temporaries(directory: str | os.PathLike, name: str | None = None) -> list[Path]:
    """Remove the temporaries that killed writers left in ``directory``.

    Parameters
    ----------
    directory : str or path-like
        The folder to sweep (a missing folder has none).
    name : str, optional
        Only the temporaries of this file name (what :func:`atomic_writer` does before it
        writes); default: every temporary of this module.

    Returns
    -------
    list of Path
        The files removed. A temporary of a writer that is still running is kept.
    """
    folder = Path(directory)
    pattern = f".{glob_escape(name)}.*.tmp" if name else ".*.tmp"
    removed: list[Path] = []
    try:
        candidates = list(folder.glob(pattern))
    except OSError:
        return removed
    for f in candidates:
        tag = _temporary_tag(f.name)
        if tag is None:
            continue
        try:
            st = f.lstat()
            if not stat.S_ISREG(st.st_mode) or not tag_is_stale(tag, st.st_mtime):
                continue
            f.unlink()
        except OSError:
            continue
        removed.append(f)
    return removed


def glob_escape(text: str) -> str:
    """``text`` with the glob's special characters escaped (``glob.escape`` for a name)."""
    return re.sub(r"([*?\[])", r"[\1]", text)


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
        remove_stale_temporaries(target.parent, target.name)
        fd, tmp_name = tempfile.mkstemp(
            dir=target.parent, prefix=f".{target.name}.{writer_tag()}.", suffix=".tmp"
        )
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
