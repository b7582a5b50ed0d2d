"""Starting the application where no display can be opened says so in one line."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_no_display_prints_one_line_and_names_the_headless_commands():
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("DISPLAY", "WAYLAND_DISPLAY", "QT_QPA_PLATFORM")
    }
    proc = subprocess.run(
        [sys.executable, "main.py"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert "cannot open the application window" in lines[0]
    assert "python main.py clone" in lines[0]
    assert "xcb" not in proc.stderr  # not Qt's misleading plugin message


def test_the_window_module_is_what_launch_starts():
    from app.ui import launch, main_window

    assert callable(main_window.run)
    assert launch.display_problem() is None  # under Xvfb a display is there
