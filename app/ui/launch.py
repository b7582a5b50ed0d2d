"""Start the desktop application, or say in one line why it cannot start here."""

from __future__ import annotations

import os
import sys

HEADLESS_HINT = (
    "the headless commands work without a display: python main.py clone | apply | "
    "measure | record | render | validate (see --help)"
)


def display_problem() -> str | None:
    """Why no window can be opened here, or ``None`` if one can."""
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        return "no display (DISPLAY is not set)"
    return None


def launch(args) -> int:
    problem = display_problem()
    if problem:
        print(f"cannot open the application window: {problem}; {HEADLESS_HINT}", file=sys.stderr)
        return 2
    try:
        from app.ui.main_window import run
    except ImportError:
        print(
            "the desktop application is not part of this build yet; " + HEADLESS_HINT,
            file=sys.stderr,
        )
        return 2
    return run(getattr(args, "project", None))
