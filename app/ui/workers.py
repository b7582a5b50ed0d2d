"""Long jobs off the GUI thread, with a progress dialog that can cancel them.

A job is a plain function ``fn(progress) -> result`` that calls
``progress(done, total, label)`` now and then; that call returns ``False`` once the user has
pressed Cancel, and :func:`app.jobs` functions then raise :class:`app.core.progress.Cancelled`. The
function runs in a ``QThread``; results and errors come back to the GUI thread through
signals, so the window keeps repainting and answering while the job works. The job must not
touch widgets or the document: give it immutable inputs (a library, a character snapshot).
"""

from __future__ import annotations

import threading
import traceback
from collections.abc import Callable

from PySide6.QtCore import QObject, Qt, QThread, Signal, Slot
from PySide6.QtWidgets import QProgressDialog, QWidget

from app.core.progress import Cancelled


class _Worker(QObject):
    progressed = Signal(int, int, str)
    succeeded = Signal(object)
    failed = Signal(object, str)  # exception, traceback text
    cancelled = Signal()

    def __init__(self, fn: Callable):
        super().__init__()
        self.fn = fn
        self._cancel = threading.Event()

    def progress(self, done: int, total: int, label: str = "") -> bool:
        self.progressed.emit(int(done), int(total), str(label))
        return not self._cancel.is_set()

    def cancel(self) -> None:
        """Ask the job to stop (thread-safe: it stops at its next progress report)."""
        self._cancel.set()

    def is_cancelled(self) -> bool:
        return self._cancel.is_set()

    @Slot()
    def run(self):
        try:
            result = self.fn(self.progress)
        except Cancelled:
            self.cancelled.emit()
        except Exception as exc:  # shown in a dialog by the caller
            self.failed.emit(exc, traceback.format_exc())
        else:
            if self._cancel.is_set():
                self.cancelled.emit()
            else:
                self.succeeded.emit(result)


class Job(QObject):
    """One running job. Keep a reference until :attr:`finished` (the window does)."""

    finished = Signal()

    def __init__(
        self,
        parent: QWidget,
        title: str,
        fn: Callable,
        on_done: Callable,
        on_error: Callable | None = None,
        on_cancel: Callable | None = None,
        dialog: bool = True,
        min_duration_ms: int = 300,
    ):
        super().__init__(parent)
        self.done = False
        self.outcome: str | None = None  # "ok", "error", "cancelled"
        self.result = None
        self.error: BaseException | None = None
        self._on_done, self._on_error, self._on_cancel = on_done, on_error, on_cancel
        self.thread = QThread()
        self.worker = _Worker(fn)
        self.worker.moveToThread(self.thread)
        self.dialog: QProgressDialog | None = None
        if dialog:
            d = QProgressDialog(title, "Cancel", 0, 0, parent)
            d.setWindowTitle(title)
            d.setWindowModality(Qt.WindowModality.WindowModal)
            d.setMinimumDuration(min_duration_ms)
            d.setAutoClose(False)
            d.setAutoReset(False)
            d.canceled.connect(self.cancel)
            d.setMinimumWidth(420)
            self.dialog = d
        self.thread.started.connect(self.worker.run)
        self.worker.progressed.connect(self._progress)
        self.worker.succeeded.connect(self._succeeded)
        self.worker.failed.connect(self._failed)
        self.worker.cancelled.connect(self._cancelled)
        self.thread.start()

    def cancel(self) -> None:
        self.worker.cancel()
        if self.dialog is not None:
            self.dialog.setLabelText("Cancelling…")

    def _progress(self, done: int, total: int, label: str) -> None:
        d = self.dialog
        if d is None or self.done or self.worker.is_cancelled():
            return
        if label:
            d.setLabelText(label)
        d.setMaximum(max(total, 1))
        # last: a modal dialog's setValue runs the event loop, which may finish the job
        d.setValue(min(done, max(total, 1)))

    def _finish(self) -> None:
        self.thread.quit()
        self.thread.wait()
        if self.dialog is not None:
            self.dialog.canceled.disconnect(self.cancel)
            self.dialog.close()
            self.dialog.deleteLater()
            self.dialog = None
        self.done = True
        self.finished.emit()

    def _succeeded(self, result) -> None:
        self.outcome, self.result = "ok", result
        self._finish()
        self._on_done(result)

    def _failed(self, exc, tb: str) -> None:
        self.outcome, self.error = "error", exc
        self._finish()
        if self._on_error is not None:
            self._on_error(exc, tb)

    def _cancelled(self) -> None:
        self.outcome = "cancelled"
        self._finish()
        if self._on_cancel is not None:
            self._on_cancel()
