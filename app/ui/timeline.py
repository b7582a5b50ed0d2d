"""The timeline: a performance (weights per frame) played on the base and the current target.

Load a Live Link Face CSV, a weights CSV/JSON, or a video of a face (MediaPipe's blendshape
scores, read in a worker thread); play, pause, scrub. Each frame sets the preview's weights
(:class:`app.ui.preview.Preview`), so both viewports show the mix: on the target, its clones
where they were computed (Clone all, Ctrl+Shift+K), else the rules applied. Playback keeps the
track's own frame rate against the wall clock (a slow frame is skipped, never slowed down).
**Export animation…** writes the current target with one morph target per expression the
track moves and the track as a glTF weight animation (:func:`app.jobs.export_performance`).

The timeline never edits the document: playing is a view, not an undoable change.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PySide6.QtCore import QElapsedTimer, Qt, QTimer, Signal
from PySide6.QtWidgets import (
    QCheckBox,
    QFileDialog,
    QHBoxLayout,
    QLabel,
    QPushButton,
    QSlider,
    QVBoxLayout,
    QWidget,
)

from app.core.errors import InputError
from app.model.performance import Performance, library_weights, read_performance
from app.ui.document import Document
from app.ui.preview import Preview

VIDEO_FILTER = "Videos (*.mp4 *.mov *.avi *.mkv *.webm)"
WEIGHTS_FILTER = "Weights (*.csv *.json)"


def _import_here(load) -> None:
    """Import a heavy module on the GUI thread before a worker needs it: an import in the
    worker allocates enough to run the garbage collector there, which can finalise a closed
    viewport's VTK objects off the GUI thread and hang (seen in the tests)."""
    import gc

    load()
    gc.collect()


class TimelinePanel(QWidget):
    """Play a performance on the previews (see the module's docstring)."""

    frame_changed = Signal(int)
    message = Signal(str)

    def __init__(self, doc: Document, preview: Preview, start_job=None, parent=None):
        super().__init__(parent)
        self.doc = doc
        self.preview = preview
        self.start_job = start_job  # (title, work(progress), done) -> Job, or None: run here
        self.performance: Performance | None = None
        self.frame = 0
        self._names: list[str] = []
        self._weights = np.zeros((0, 0))
        self._start_time = 0.0
        self._clock = QElapsedTimer()
        self._timer = QTimer(self)
        self._timer.setTimerType(Qt.TimerType.PreciseTimer)
        self._timer.timeout.connect(self._tick)
        self.last_export: Path | None = None

        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        row = QHBoxLayout()
        self.load_button = QPushButton("Load weights…")
        self.load_button.setToolTip("A Live Link Face CSV, a CSV of weights or a weights JSON")
        self.load_button.clicked.connect(self.load_dialog)
        self.video_button = QPushButton("From video…")
        self.video_button.setToolTip(
            "A video of a face: MediaPipe's face landmarker turns each frame into ARKit weights"
        )
        self.video_button.clicked.connect(self.video_dialog)
        self.play_button = QPushButton("Play")
        self.play_button.setCheckable(True)
        self.play_button.toggled.connect(self.set_playing)
        self.loop = QCheckBox("Loop")
        self.loop.setChecked(True)
        self.export_button = QPushButton("Export animation…")
        self.export_button.setToolTip(
            "The current target as a GLB: a morph target per expression the track moves, "
            "and the track as their weight animation"
        )
        self.export_button.clicked.connect(self.export_dialog)
        for w in (self.load_button, self.video_button, self.play_button, self.loop):
            row.addWidget(w)
        row.addStretch(1)
        row.addWidget(self.export_button)
        lay.addLayout(row)
        self.slider = QSlider(Qt.Orientation.Horizontal)
        self.slider.setRange(0, 0)
        self.slider.valueChanged.connect(self.show_frame)
        lay.addWidget(self.slider)
        self.label = QLabel("No performance: load weights or a video.")
        self.label.setWordWrap(True)
        lay.addWidget(self.label)
        doc.library_changed.connect(lambda _h: self._match())
        doc.project_replaced.connect(self._match)
        self._enable()

    # -- the track ---------------------------------------------------------------------------
    def set_performance(self, perf: Performance) -> None:
        """Show ``perf`` from its first frame (stops playing)."""
        self.set_playing(False)
        self.performance = perf
        self._match()
        self.slider.blockSignals(True)
        self.slider.setRange(0, perf.n_frames - 1)
        self.slider.setValue(0)
        self.slider.blockSignals(False)
        self.show_frame(0)
        self._enable()
        self.message.emit(f"Performance: {perf.n_frames} frames at {perf.fps:g} fps")

    def _match(self) -> None:
        """Which expressions the track drives, by name (ARKit's in any spelling)."""
        if self.performance is None:
            return
        self._names, self._weights, self._unmatched = library_weights(
            self.performance, self.doc.library.expression_names()
        )
        if self.performance is not None and 0 <= self.frame < self.performance.n_frames:
            self.show_frame(self.frame)

    def frame_weights(self, frame: int) -> dict[str, float]:
        """The preview weights of one frame: ``{expression: weight}``."""
        return {n: float(w) for n, w in zip(self._names, self._weights[frame], strict=True)}

    def show_frame(self, frame: int) -> None:
        perf = self.performance
        if perf is None:
            return
        frame = min(max(int(frame), 0), perf.n_frames - 1)
        self.frame = frame
        if self.slider.value() != frame:
            self.slider.blockSignals(True)
            self.slider.setValue(frame)
            self.slider.blockSignals(False)
        self.preview.set_weights(self.frame_weights(frame))
        t = perf.times[frame]
        text = (
            f"Frame {frame + 1} / {perf.n_frames} · {t:.2f} s of {perf.duration:.2f} s · "
            f"{perf.fps:g} fps · drives {len(self._names)} expressions"
        )
        if self._unmatched:
            text += f" ({len(self._unmatched)} shapes have none: {', '.join(self._unmatched[:4])}"
            text += "…)" if len(self._unmatched) > 4 else ")"
        self.label.setText(text)
        self.frame_changed.emit(frame)

    # -- playing ------------------------------------------------------------------------------
    def set_playing(self, on: bool) -> None:
        perf = self.performance
        on = bool(on) and perf is not None and perf.n_frames > 1
        if self.play_button.isChecked() != on:
            self.play_button.blockSignals(True)
            self.play_button.setChecked(on)
            self.play_button.blockSignals(False)
        self.play_button.setText("Pause" if on else "Play")
        if not on:
            self._timer.stop()
            return
        if self.frame >= perf.n_frames - 1:
            self.frame = 0
        self._start_time = float(perf.times[self.frame])
        self._clock.start()
        self._timer.start(max(1, int(round(1000.0 / perf.fps))))

    def playing(self) -> bool:
        return self._timer.isActive()

    def _tick(self) -> None:
        perf = self.performance
        if perf is None:
            self.set_playing(False)
            return
        t = self._start_time + self._clock.elapsed() / 1000.0
        if t > perf.duration:
            if not self.loop.isChecked():
                self.show_frame(perf.n_frames - 1)
                self.set_playing(False)
                return
            t = t % (perf.duration + 1.0 / perf.fps)
            self._start_time, t = t, t
            self._clock.start()
        frame = perf.frame_at(t)
        if frame != self.frame:
            self.show_frame(frame)

    # -- loading and export -------------------------------------------------------------------
    def load_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Load weights", "", WEIGHTS_FILTER)
        if path:
            self.load(path)

    def load(self, path) -> bool:
        try:
            self.set_performance(read_performance(path))
        except InputError as exc:
            self._error(str(exc))
            return False
        return True

    def video_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Performance from a video", "", VIDEO_FILTER)
        if path:
            self.load_video(path)

    def load_video(self, path):
        """Read a video's ARKit weights in a worker (MediaPipe), then show them."""
        from app.detect.landmarker import import_mediapipe
        from app.detect.video_weights import weights_from_video

        try:
            _import_here(import_mediapipe)
        except InputError as exc:
            self._error(str(exc))
            return None

        def work(progress):
            return weights_from_video(path, lambda d, t: progress(d, t, f"frame {d} of {t}"))

        return self._run(f"Reading the face in {Path(path).name}", work, self.set_performance)

    def export_dialog(self) -> None:
        target = self.doc.target
        if self.performance is None or target is None:
            self._error("Load a performance and add a target first.")
            return
        path, _ = QFileDialog.getSaveFileName(
            self, "Export animation", f"{target.name}_performance.glb", "GLB (*.glb)"
        )
        if path:
            self.export(path)

    def export(self, path, step: bool = False):
        """Write the current target with the track as a weight animation (a worker job)."""
        from app.jobs import export_performance

        _import_here(lambda: __import__("pygltflib"))
        target = self.doc.target
        if self.performance is None or target is None:
            self._error("Load a performance and add a target first.")
            return None
        lib, char, perf = self.doc.library, self.doc.character(target), self.performance

        def work(progress):
            return export_performance(lib, char, perf, path, "STEP" if step else "LINEAR", progress)

        def done(result):
            self.last_export = Path(path)
            self.message.emit(
                f"Exported {perf.n_frames} frames, {len(result.names)} morph targets: {path}"
            )

        return self._run(f"Exporting the performance on {target.name}", work, done)

    def _run(self, title, work, done):
        if self.start_job is not None:
            return self.start_job(title, work, done)
        try:
            done(work(lambda *_a: True))
        except InputError as exc:
            self._error(str(exc))
        return None

    def _error(self, text: str) -> None:
        self.label.setText(f"<span style='color:#a00'>{text}</span>")
        self.message.emit(text)

    def _enable(self) -> None:
        has = self.performance is not None
        self.play_button.setEnabled(has and self.performance.n_frames > 1)
        self.slider.setEnabled(has)
        self.export_button.setEnabled(has)

    def close_timeline(self) -> None:
        self._timer.stop()
