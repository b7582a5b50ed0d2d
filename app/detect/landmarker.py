"""The MediaPipe Face Landmarker (Tasks API) on an image, with the bundled model.

MediaPipe is imported lazily, and carefully:

- The model bundle ships with the application (``resources/models/face_landmarker.task``,
  Apache-2.0, see the licence note beside it); nothing is downloaded at run time.
- ``import mediapipe`` imports OpenCV. The PyPI ``mediapipe`` wheel asks for
  ``opencv-contrib-python``, the GUI build that bundles its own Qt 5 and points
  ``QT_QPA_PLATFORM_PLUGIN_PATH`` at it, which breaks a PySide6 window created afterwards. The
  project installs ``mediapipe`` without its dependencies and ``opencv-python-headless`` instead
  (see ``requirements.txt`` and ``docs/landmarking/README.md``); in case a GUI OpenCV is
  installed anyway, the Qt variables it sets are put back as they were after the import.
- MediaPipe's native code logs to the process's stderr; that is silenced while the model loads.
"""

from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path

import numpy as np

from app.core.errors import InputError
from app.core.resources import MODELS

MODEL_PATH = MODELS / "face_landmarker.task"
#: Environment variables a GUI build of OpenCV sets on import and that Qt reads.
_QT_VARIABLES = ("QT_QPA_PLATFORM_PLUGIN_PATH", "QT_QPA_FONTDIR", "QT_PLUGIN_PATH")

_mp = None


class DetectorUnavailable(InputError):
    """MediaPipe or its model cannot be loaded (the message says why, in one line)."""


@contextlib.contextmanager
def _quiet_stderr():
    """Silence native stderr output (fd 2) for the duration; Python's own messages too."""
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # no real stderr (e.g. captured)
        yield
        return
    saved = os.dup(fd)
    try:
        with open(os.devnull, "wb") as null:
            sys.stderr.flush()
            os.dup2(null.fileno(), fd)
            try:
                yield
            finally:
                sys.stderr.flush()
                os.dup2(saved, fd)
    finally:
        os.close(saved)


def import_mediapipe():
    """``mediapipe`` imported with the Qt environment preserved; raises DetectorUnavailable."""
    global _mp
    if _mp is not None:
        return _mp
    before = {k: os.environ.get(k) for k in _QT_VARIABLES}
    os.environ.setdefault("GLOG_minloglevel", "2")
    try:
        import mediapipe as mp
        from mediapipe.tasks.python import vision  # noqa: F401  (loads the native library)
    except Exception as exc:  # ImportError, or OSError from the native library
        raise DetectorUnavailable(
            f"automatic detection is not available: mediapipe cannot "
            f"be imported ({type(exc).__name__}: {exc})"
        ) from None
    finally:
        for k, v in before.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    _mp = mp
    return mp


class FaceLandmarker:
    """A loaded face landmarker: :meth:`detect` an RGB image, get MediaPipe's landmarks.

    Parameters
    ----------
    model_path : path, optional
        Default: the bundled model.

    Use as a context manager, or call :meth:`close` (MediaPipe's own finaliser fails at
    interpreter exit).
    """

    def __init__(self, model_path: Path | str | None = None):
        mp = import_mediapipe()
        from mediapipe.tasks.python import vision
        from mediapipe.tasks.python.core.base_options import BaseOptions

        path = Path(model_path) if model_path is not None else MODEL_PATH
        if not path.is_file():
            raise DetectorUnavailable(f"{path}: the face landmarker model is missing")
        self._mp = mp
        options = vision.FaceLandmarkerOptions(
            base_options=BaseOptions(model_asset_path=str(path)),
            num_faces=1,
            min_face_detection_confidence=0.5,
            min_face_presence_confidence=0.5,
        )
        try:
            with _quiet_stderr():
                self._task = vision.FaceLandmarker.create_from_options(options)
        except Exception as exc:
            raise DetectorUnavailable(
                f"{path}: cannot load the face landmarker model ({type(exc).__name__}: {exc})"
            ) from None

    def detect(self, rgb: np.ndarray) -> np.ndarray | None:
        """MediaPipe's landmarks on one image, or ``None`` when it finds no face.

        Parameters
        ----------
        rgb : (h, w, 3) uint8

        Returns
        -------
        (478, 3) float or None
            Normalised ``x`` (of the width), ``y`` (of the height) and MediaPipe's relative
            depth ``z``; rows 0-467 are the Face Mesh points (vertex ``i`` of MediaPipe's
            canonical face), 468-477 the irises.
        """
        if self._task is None:
            raise RuntimeError("the face landmarker is closed")
        img = np.ascontiguousarray(np.asarray(rgb, dtype=np.uint8)[:, :, :3])
        image = self._mp.Image(image_format=self._mp.ImageFormat.SRGB, data=img)
        result = self._task.detect(image)
        if not result.face_landmarks:
            return None
        return np.array([[p.x, p.y, p.z] for p in result.face_landmarks[0]], dtype=np.float64)

    def close(self) -> None:
        task, self._task = getattr(self, "_task", None), None
        if task is not None:
            task.close()

    def __enter__(self) -> FaceLandmarker:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
