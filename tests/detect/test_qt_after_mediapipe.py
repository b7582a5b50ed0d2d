"""Importing MediaPipe must not break a PySide6 window afterwards (OpenCV's bundled Qt)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("mediapipe")
ROOT = Path(__file__).parents[2]

SCRIPT = """
import os, sys
before = {k: os.environ.get(k) for k in ("QT_QPA_PLATFORM_PLUGIN_PATH", "QT_QPA_FONTDIR")}
from app.detect.landmarker import import_mediapipe
import_mediapipe()
import cv2
after = {k: os.environ.get(k) for k in before}
assert after == before, (before, after)
assert "headless" in cv2.__file__ or not os.path.isdir(os.path.join(
    os.path.dirname(cv2.__file__), "qt")), "a GUI OpenCV with its own Qt is installed"
from PySide6.QtWidgets import QApplication, QMainWindow
app = QApplication([])
w = QMainWindow(); w.resize(200, 100); w.show(); app.processEvents()
print(app.platformName())
"""


@pytest.mark.skipif(not os.environ.get("DISPLAY"), reason="needs an X server (make test runs Xvfb)")
def test_qapplication_works_after_importing_mediapipe():
    env = {k: v for k, v in os.environ.items() if k != "QT_QPA_PLATFORM"}
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "xcb"
