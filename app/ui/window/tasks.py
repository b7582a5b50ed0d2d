"""The window's worker jobs (held until they end, cancelled at shutdown) and error dialogs."""

from __future__ import annotations

import sys

from PySide6.QtCore import QEventLoop, QObject, Qt
from PySide6.QtWidgets import QMessageBox

from app.core.errors import InputError
from app.ui.modal import run_loop
from app.ui.workers import Job


class Tasks(QObject):
    """The running jobs of one window (:attr:`jobs`) and how their failures are shown.

    Parameters
    ----------
    win : QMainWindow
        Parent of the progress and error dialogs; its status bar says what happened.
    """

    def __init__(self, win):
        super().__init__(win)
        self.win = win
        self.jobs: list[Job] = []
        self.last_error: QMessageBox | None = None  # the last error dialog (tests read it)

    def _hold(self, job: Job) -> None:
        self.jobs.append(job)
        job.finished.connect(lambda j=job: self.jobs.remove(j) if j in self.jobs else None)

    def start_job(self, title: str, fn, on_done, dialog: bool = True) -> Job:
        """Run ``fn(progress)`` in a worker thread, then ``on_done(result)`` here; a failure
        is shown in an error dialog, a cancel in the status bar."""
        job = Job(
            self.win,
            title,
            fn,
            on_done,
            on_error=lambda e, tb: self._job_failed(title, e, tb),
            on_cancel=lambda: self.win.statusBar().showMessage(f"{title}: cancelled", 5000),
            dialog=dialog,
        )
        self._hold(job)
        return job

    def keep_job(self, job: Job) -> None:
        """Hold a panel's job until it ends (and cancel it at shutdown)."""
        if job.done:
            return
        self._hold(job)

    def _job_failed(self, title: str, exc: BaseException, tb: str) -> None:
        if isinstance(exc, InputError):
            text = str(exc)
        else:
            text = f"internal error ({type(exc).__name__}: {exc})"
            print(tb, file=sys.stderr)
        self.error_dialog(title, text)

    def error_dialog(self, title: str, text: str) -> None:
        self.win.statusBar().showMessage(f"{title}: {text}", 10000)
        box = QMessageBox(
            QMessageBox.Icon.Critical, title, text, QMessageBox.StandardButton.Ok, self.win
        )
        box.setObjectName("error_dialog")
        box.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        box.open()  # not a modal loop: it would block tests and the autosave
        self.last_error = box

    def wait_for(self, title: str, fn) -> dict:
        """Run ``fn()`` in a worker while the window keeps running (a local event loop, as a
        modal dialog has); returns ``{"result": ...}``, ``{"error": exc}`` or ``{}``."""
        got: dict = {}
        loop = QEventLoop(self.win)

        def finish(**kw):
            got.update(kw)
            loop.quit()

        job = Job(
            self.win,
            title,
            lambda _p: fn(),
            on_done=lambda r: finish(result=r),
            on_error=lambda e, _tb: finish(error=e),
            on_cancel=lambda: finish(),
            min_duration_ms=500,
        )
        self._hold(job)
        if not job.done:
            run_loop(loop)
        return got

    def stop(self) -> None:
        """Cancel every job and wait for its thread (at shutdown)."""
        for job in list(self.jobs):
            job.cancel()
            job.thread.quit()
            job.thread.wait(10000)
