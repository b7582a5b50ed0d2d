"""``python main.py [ui [PROJECT]]``: start the desktop application (the default)."""

from __future__ import annotations

from app.cli.common import Command


def add_arguments(u) -> None:
    u.add_argument("project", nargs="?", help="a project file to open")


def run(args) -> int:
    from app.ui.launch import launch

    return launch(args)


COMMAND = Command(
    "ui",
    help="start the desktop application (the default)",
    add_arguments=add_arguments,
    run=run,
    common=False,
)
