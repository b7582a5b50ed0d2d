"""Progress reporting and cancellation for long work, the same for every job.

A long function takes an optional ``progress(done, total, label)`` callback; a callback that
returns ``False`` asks the work to stop, and the work then raises :class:`Cancelled`.
"""

from __future__ import annotations

from collections.abc import Callable

#: ``progress(done, total, label)``; returning ``False`` cancels.
Progress = Callable[[int, int, str], bool | None]


class Cancelled(Exception):
    """The user (through the progress callback) asked a long job to stop."""


def report(progress: Progress | None, done: int, total: int, label: str = "") -> None:
    """Call ``progress`` if there is one, and raise :class:`Cancelled` when it says stop."""
    if progress is not None and progress(done, total, label) is False:
        raise Cancelled()
