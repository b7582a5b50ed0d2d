"""MediaPipe and OpenCV are loaded only when a detector is created, not by importing the
detection and proposal code (the command line and the application start without them).

Which floor may import which is the import-linter contracts' job (``pyproject.toml``); this
checks what a real import loads at run time, which no static contract can see.
"""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).parents[2]


def loaded_after(imports: str) -> list[str]:
    code = (
        f"import sys\nimport {imports}\n"
        "print(','.join(sorted(m for m in sys.modules if m.split('.')[0] in "
        "('mediapipe', 'cv2', 'vtk', 'vtkmodules', 'pyvista', 'PySide6'))))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    return [m for m in out.stdout.strip().split(",") if m]


def test_detection_and_proposals_load_no_mediapipe_opencv_or_vtk():
    assert loaded_after("app.detect.pipeline, app.detect.landmarker, app.model.proposals") == []


def test_the_check_sees_a_loaded_module():
    assert "vtkmodules" in {m.split(".")[0] for m in loaded_after("vtkmodules.vtkCommonCore")}
