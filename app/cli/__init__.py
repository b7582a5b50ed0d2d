"""Command line: ``python main.py COMMAND ...`` (``--help`` on each command).

:data:`COMMANDS` is the one list of the subcommands: each is a module of this package with a
:class:`~app.cli.common.Command` (name, help, its options, what it runs). With no command the
desktop application starts. Every error a user can cause ends in one line on stderr and exit
status 2; an unexpected failure says it is a bug, in one line, with exit status 1 (``--debug``
shows the traceback); see :mod:`app.cli.common`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from app import __version__
from app.cli import (
    apply,
    capture,
    clone,
    landmarks,
    measure,
    openings,
    perform,
    record,
    render,
    ui,
    validate,
)
from app.cli.common import EXIT_BUG, EXIT_USAGE, Command, add_common, run_command

__all__ = ["COMMANDS", "EXIT_BUG", "EXIT_USAGE", "build_parser", "main"]

# In the order ``python main.py --help`` lists them.
COMMANDS: tuple[Command, ...] = (
    clone.COMMAND,
    apply.COMMAND,
    measure.COMMAND,
    record.COMMAND,
    render.COMMAND,
    validate.COMMAND,
    capture.COMMAND,
    landmarks.COMMAND,
    openings.COMMAND,
    perform.COMMAND,
    ui.COMMAND,
)


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``python main.py``, with one subparser per command of :data:`COMMANDS`."""
    p = argparse.ArgumentParser(
        prog="main.py",
        description="Expression cloning by anthropometric proportions and moving influence "
        "zones. With no command, starts the desktop application.",
    )
    p.add_argument("--debug", action="store_true", help="show tracebacks of internal errors")
    p.add_argument("--version", action="version", version=f"expression-cloning {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for command in COMMANDS:
        sp = sub.add_parser(command.name, help=command.help, description=command.description)
        if command.common:
            add_common(sp, targets=command.targets)
        command.add_arguments(sp)
        sp.set_defaults(func=command.run)
    return p


def _with_ui_for_a_project(argv: list[str]) -> list[str]:
    """``main.py PROJECT.json`` means ``main.py ui PROJECT.json``: a first word that is not a
    command but a project file (an existing file, or a name ending in ``.json``) opens it."""
    names = {c.name for c in COMMANDS}
    for i, word in enumerate(argv):
        if word.startswith("-"):
            continue
        if word not in names and (word.lower().endswith(".json") or Path(word).is_file()):
            return [*argv[:i], "ui", *argv[i:]]
        break
    return argv


def main(argv=None) -> int:
    """Run ``python main.py`` with ``argv`` (default: ``sys.argv[1:]``); the exit status."""
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(_with_ui_for_a_project(argv))
    if args.command is None:
        args.command, args.func, args.project = "ui", ui.run, None
    return run_command(args)
