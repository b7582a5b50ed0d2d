"""Output folders written by groups: every group's files arrive together, or not at all.

A batch (``clone`` over many targets) writes each target's files into a group folder of its
own, ``OUT/.staging-<host>-<pid>-<random>/<group>/``, on the output's file system. Once a
group is complete, :func:`commit_group` writes a ``READY`` note (atomically: the files to
move, the files of an older run to remove, and an opaque payload) and then finishes the group:
moves each file into ``OUT`` (``os.replace``) and removes the older files; the group folder,
with its note, stays until the caller has recorded the payload (``clone`` merges the target's
report entry) and releases it.

A process killed at any point leaves either a group without ``READY`` (its files never reached
``OUT``: :func:`recover_folder` deletes it) or one with ``READY`` (some files may be in place
already: :func:`recover_folder` does the same steps again, all idempotent, and hands the
payloads to the caller). So after
the next start every group is wholly the old run's or wholly the new one's, and no temporary
is left. :func:`folder_lock` keeps two batches from writing into one folder at once (and from
sweeping each other's groups).
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from app.core.errors import InputError
from app.io.atomic import (
    _fsync_directory,
    atomic_write_text,
    remove_stale_temporaries,
    tag_is_stale,
    writer_tag,
)

#: The note that makes a group committed.
READY = "READY"
STAGING_PREFIX = ".staging-"

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no lock, a single writer is assumed
    fcntl = None  # type: ignore[assignment]


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike) -> Iterator[Path]:
    """Hold an exclusive lock on ``folder`` (created if missing) while the block runs.

    Raises
    ------
    InputError
        If another process holds it ("another run is writing into ...") or the folder cannot
        be created.
    """
    path = Path(folder)
    made = [p for p in (path, *path.parents) if not p.exists()][::-1]  # outermost first
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError as err:
        raise InputError(f"{path}: cannot write: {err.strerror or err}") from err
    try:
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError as err:
                raise InputError(
                    f"{path}: another run is writing into this folder; wait for it or "
                    "choose another --out"
                ) from err
            except OSError:
                pass  # a file system without locks (some network mounts): one writer assumed
        yield path
    finally:
        os.close(fd)  # closing the descriptor releases the lock
        for p in reversed(made):  # a run that wrote nothing leaves no folder behind
            try:
                p.rmdir()
            except OSError:
                break  # not empty (or not ours to remove): keep it and its parents


def new_staging_area(folder: str | os.PathLike) -> Path:
    """A fresh ``.staging-<host>-<pid>-<random>`` folder inside ``folder``."""
    area = Path(folder) / f"{STAGING_PREFIX}{writer_tag()}-{secrets.token_hex(4)}"
    try:
        area.mkdir(parents=True)
    except OSError as err:
        raise InputError(f"{area.parent}: cannot write: {err.strerror or err}") from err
    return area


def group_folder(area: Path, group: str) -> Path:
    """The (created) folder where ``group``'s files are written before they are committed."""
    g = area / group
    g.mkdir(parents=True, exist_ok=True)
    return g


def commit_group(
    group: Path,
    out: str | os.PathLike,
    files: list[str],
    remove: list[str] | None = None,
    payload: Any = None,
) -> None:
    """Move ``group``'s ``files`` (names) into ``out`` together, after a ``READY`` note.

    The group folder stays, holding the note and its ``payload``, until the caller has
    recorded the payload (``clone``: the target's report entry) and calls
    :func:`release_group`; :func:`recover_folder` hands the payloads of the groups a killed
    run did not release to its ``finish``.

    Parameters
    ----------
    group : Path
        The group's folder (:func:`group_folder`); every file of ``files`` is complete in it.
    out : path-like
        The destination folder (on the same file system).
    files : list of str
        The names to move.
    remove : list of str, optional
        Names in ``out`` that an older run wrote for this group and this one does not.
    payload : JSON-able, optional
        What the caller records once the files are in place.
    """
    note = {"files": list(files), "remove": list(remove or []), "payload": payload}
    missing = [f for f in files if not (group / f).is_file()]
    if missing:
        raise FileNotFoundError(f"{group}: {missing[0]} was not written")
    _fsync_directory(group)
    atomic_write_text(group / READY, json.dumps(note) + "\n")
    _move_group(group, Path(out), note)


def _move_group(group: Path, out: Path, note: dict) -> None:
    # Every step is idempotent: a recovery may run it again on a half-moved group.
    for name in note["files"]:
        src = group / name
        if src.exists():
            os.replace(src, out / name)
    for name in note["remove"]:
        if name not in note["files"]:
            (out / name).unlink(missing_ok=True)
    _fsync_directory(out)


def release_group(group: Path) -> None:
    """Delete a committed group's folder once its payload is recorded."""
    shutil.rmtree(group, ignore_errors=True)


def discard_area(area: Path) -> None:
    """Delete a staging area and whatever groups it still holds (call it once every
    committed group is released)."""
    shutil.rmtree(area, ignore_errors=True)


def recover_folder(
    folder: str | os.PathLike, finish: Callable[[list], None] | None = None
) -> dict[str, int]:
    """Bring ``folder`` back to whole groups after a killed run: finish every committed group
    (``READY``: its moves and removals again, then ``finish(payloads)`` once for all of them),
    delete the uncommitted ones, and remove stale atomic-write temporaries.

    Call it with :func:`folder_lock` held. Staging areas of a writer that may still be
    running (this machine's live process; another machine's, younger than a day) are left.

    Returns
    -------
    dict
        ``{"finished": n, "discarded": n, "temporaries": n}``.
    """
    out = Path(folder)
    counts = {"finished": 0, "discarded": 0, "temporaries": 0}
    if not out.is_dir():
        return counts
    areas: list[Path] = []
    committed: list[Path] = []
    payloads: list = []
    for area in sorted(out.glob(f"{STAGING_PREFIX}*")):
        tag = area.name[len(STAGING_PREFIX) :].rpartition("-")[0]
        try:
            if not area.is_dir() or not tag_is_stale(tag, area.stat().st_mtime):
                continue
        except OSError:
            continue
        areas.append(area)
        for group in sorted(p for p in area.iterdir() if p.is_dir()):
            note = _read_note(group / READY)
            if note is None:
                shutil.rmtree(group, ignore_errors=True)
                counts["discarded"] += 1
            else:
                _move_group(group, out, note)
                committed.append(group)
                payloads.append(note["payload"])
    if finish is not None and payloads:
        finish(payloads)
    counts["finished"] = len(committed)
    for area in areas:
        discard_area(area)
    counts["temporaries"] = len(remove_stale_temporaries(out))
    return counts


def _read_note(path: Path) -> dict | None:
    try:
        note = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None  # none, or (impossible with the atomic write) unreadable: not committed
    if not isinstance(note, dict) or not isinstance(note.get("files"), list):
        return None
    note.setdefault("remove", [])
    note.setdefault("payload", None)
    return note
