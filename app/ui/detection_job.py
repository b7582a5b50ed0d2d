"""Landmark detection from the application: MediaPipe in a worker thread, renders on the GUI
thread.

:func:`app.detect.pipeline.detect` interleaves off-screen renders with MediaPipe and the maths.
Rendering with VTK in a worker while the viewports render on the GUI thread can deadlock
(seen under Xvfb: the GUI thread inside a VTK render holding Python's lock, the worker inside
its own render's screenshot waiting for it), and the application keeps every VTK call on the
GUI thread anyway (thumbnails, contact sheets). So the worker asks
:class:`GuiThreadRenderer` for each image; the request is served by the GUI thread's event
loop (a render takes 20-50 ms, so the window keeps answering between them) and the worker waits
for the answer, checking now and then whether the job was cancelled.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from PySide6.QtCore import QObject, Qt, Signal

from app.core.progress import Cancelled

#: How often (seconds) a waiting worker checks whether it should stop.
POLL = 0.05


class GuiThreadRenderer(QObject):
    """A :class:`app.render.detection.DetectionRenderer` that lives on the GUI thread and
    renders for a worker (``render(camera)`` is called from the worker).

    Create it on the GUI thread; :meth:`close` it there once the job has finished.
    """

    _requested = Signal()

    def __init__(self, vertices, faces, parent: QObject | None = None):
        super().__init__(parent)
        from app.render.detection import DetectionRenderer

        self._renderer = DetectionRenderer(vertices, faces)
        self._lock = threading.Lock()
        self._pending = None
        self._closed = False
        #: Called while the worker waits; returning True stops it (:class:`Cancelled`).
        self.should_stop: Callable[[], bool] = lambda: False
        self._requested.connect(self._serve, Qt.ConnectionType.QueuedConnection)

    def render(self, camera):
        """The image ``camera`` sees (called from the worker thread; blocks until the GUI
        thread has rendered it)."""
        done = threading.Event()
        box: dict = {}
        with self._lock:
            if self._closed:
                raise Cancelled()
            self._pending = (camera, done, box)
        self._requested.emit()
        while not done.wait(POLL):
            if self._closed or self.should_stop():
                raise Cancelled()
        if "error" in box:
            raise box["error"]
        return box["image"]

    def _serve(self) -> None:
        with self._lock:
            request, self._pending = self._pending, None
        if request is None:
            return
        camera, done, box = request
        try:
            if self._closed:
                raise Cancelled()
            box["image"] = self._renderer.render(camera)
        except BaseException as exc:  # handed to the worker, which raises it
            box["error"] = exc
        done.set()

    def close(self) -> None:
        with self._lock:
            self._closed = True
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def detection_work(mesh, renderer: GuiThreadRenderer) -> Callable:
    """A job ``fn(progress) -> Detection`` for :class:`app.ui.workers.Job`: detection of
    ``mesh``'s landmarks with renders from ``renderer``. Cancelling the job (or closing the
    renderer) stops it with :class:`app.core.progress.Cancelled`."""

    def work(progress):
        from app.detect.pipeline import detect

        last = [0, 1, "Detecting landmarks"]

        def tick(done, total, label=""):
            last[:] = [done, total, label]
            return progress(done, total, label)

        renderer.should_stop = lambda: progress(*last) is False
        return detect(mesh, renderer, progress=tick)

    return work
