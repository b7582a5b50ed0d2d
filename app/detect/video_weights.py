"""A video of a face turned into ARKit weights: MediaPipe's face landmarker, frame by frame.

The bundled face landmarker (``resources/models/face_landmarker.task``) carries a blendshape
model: with ``output_face_blendshapes`` it scores, per image, ``_neutral`` and 51 of ARKit's
52 shapes by their ARKit names (no ``tongueOut``). This runs it in its video mode (tracking
from frame to frame) on every frame of a file OpenCV can read (the headless OpenCV already
pinned for MediaPipe), and returns a :class:`~app.model.performance.Performance` at the
video's frame rate. A frame where no face is found holds the previous frame's weights (zeros
before the first face); how many did is in the performance's notes.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from app.core.errors import InputError
from app.core.progress import Cancelled
from app.detect.landmarker import MODEL_PATH, DetectorUnavailable, _quiet_stderr, import_mediapipe
from app.model.arkit import ARKIT_NAMES, arkit_name
from app.model.performance import DEFAULT_FPS, Performance


def _open(path: Path):
    import cv2

    if not path.is_file():
        raise InputError(f"{path}: no such file")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputError(f"{path}: not a video OpenCV can read")
    return cap


def video_info(path) -> tuple[int, float]:
    """``(frames, fps)`` of a video file (frames as its header says; may be an estimate)."""
    import cv2

    cap = _open(Path(path))
    try:
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        fps = float(cap.get(cv2.CAP_PROP_FPS)) or DEFAULT_FPS
    finally:
        cap.release()
    return n, fps


def weights_from_video(
    path,
    progress: Callable[[int, int], object] | None = None,
    model_path=None,
) -> Performance:
    """ARKit weights per frame of a video.

    Parameters
    ----------
    progress : callable(done, total), optional
        Called after every frame; returning ``False`` stops with :class:`Cancelled`.

    Returns
    -------
    Performance
        Names: ARKit's, in :data:`ARKIT_NAMES` order, of the shapes the model scores.
    """
    import cv2

    p = Path(path)
    cap = _open(p)
    mp = import_mediapipe()
    from mediapipe.tasks.python import vision
    from mediapipe.tasks.python.core.base_options import BaseOptions

    model = Path(model_path) if model_path is not None else MODEL_PATH
    if not model.is_file():
        raise DetectorUnavailable(f"{model}: the face landmarker model is missing")
    options = vision.FaceLandmarkerOptions(
        base_options=BaseOptions(model_asset_path=str(model)),
        running_mode=vision.RunningMode.VIDEO,
        num_faces=1,
        output_face_blendshapes=True,
        min_face_detection_confidence=0.5,
        min_face_presence_confidence=0.5,
    )
    fps = float(cap.get(cv2.CAP_PROP_FPS)) or DEFAULT_FPS
    total = max(int(cap.get(cv2.CAP_PROP_FRAME_COUNT)), 0)
    with _quiet_stderr():
        task = vision.FaceLandmarker.create_from_options(options)
    rows: list[np.ndarray] = []
    names: list[str] | None = None
    missed = 0
    try:
        while True:
            ok, bgr = cap.read()
            if not ok:
                break
            rgb = np.ascontiguousarray(bgr[:, :, ::-1])
            image = mp.Image(image_format=mp.ImageFormat.SRGB, data=rgb)
            stamp = int(round(1000.0 * len(rows) / fps))
            result = task.detect_for_video(image, stamp)
            if result.face_blendshapes:
                scores = {
                    arkit_name(c.category_name): float(c.score)
                    for c in result.face_blendshapes[0]
                    if arkit_name(c.category_name)
                }
                if names is None:
                    names = [n for n in ARKIT_NAMES if n in scores]
                rows.append(np.array([scores.get(n, 0.0) for n in names]))
            else:
                missed += 1
                rows.append(rows[-1] if rows else None)  # type: ignore[arg-type]
            if progress is not None and progress(len(rows), max(total, len(rows))) is False:
                raise Cancelled()
    finally:
        task.close()
        cap.release()
    if not rows:
        raise InputError(f"{p}: the video has no frames")
    if names is None:
        raise InputError(f"{p}: no face found in any of its {len(rows)} frames")
    zero = np.zeros(len(names))
    w = np.stack([zero if r is None else r for r in rows])
    notes = (
        (f"no face in {missed} of {len(rows)} frames (the previous weights held)",)
        if missed
        else ()
    )
    return Performance(tuple(names), w, np.arange(len(rows)) / fps, fps, str(p), notes=notes)


def write_video(path, frames, fps: float) -> None:
    """Write RGB frames ``(h, w, 3) uint8`` as a video OpenCV (and so this module) reads:
    ``.avi`` as Motion-JPEG, ``.mp4`` as MPEG-4 part 2."""
    import cv2

    frames = list(frames)
    if not frames:
        raise InputError("no frames to write")
    h, w = frames[0].shape[:2]
    codec = "MJPG" if Path(path).suffix.lower() == ".avi" else "mp4v"
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*codec), float(fps), (w, h))
    if not out.isOpened():
        raise InputError(f"{path}: OpenCV cannot write a {codec} video there")
    try:
        for f in frames:
            out.write(np.ascontiguousarray(np.asarray(f, dtype=np.uint8)[:, :, 2::-1]))
    finally:
        out.release()
