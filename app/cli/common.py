"""What the commands share: their description, the error handling, the progress bar, the
common options, and the targets and residuals read from them.

Every error a user can cause ends in one line on stderr and exit status 2; an unexpected
failure says it is a bug, in one line, with exit status 1 (``--debug`` shows the traceback).
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass

from app.core.errors import InputError

EXIT_USAGE = 2
EXIT_BUG = 1
EXIT_INTERRUPTED = 130


@dataclass(frozen=True)
class Command:
    """One subcommand of ``python main.py`` (the list is :data:`app.cli.COMMANDS`).

    Parameters
    ----------
    name : str
        The subcommand's name on the command line.
    help : str
        Its line in ``python main.py --help``.
    add_arguments : callable
        ``add_arguments(parser)`` adds its own options, after the common ones.
    run : callable
        ``run(args) -> int``: does the work and returns the exit status; raises
        :class:`~app.core.errors.InputError` for what the user can fix.
    description : str, optional
        The text under its usage line in ``python main.py NAME --help``.
    common : bool
        Whether it takes ``--library`` and ``--quiet`` (:func:`add_common`).
    targets : bool
        Whether it also takes several ``--mesh`` and ``--landmarks`` (:func:`read_targets`).
    """

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    description: str | None = None
    common: bool = True
    targets: bool = False


def add_common(sp: argparse.ArgumentParser, targets: bool = False) -> argparse.ArgumentParser:
    """Add ``--library`` and ``--quiet`` (and, with ``targets``, ``--mesh`` and
    ``--landmarks`` for several targets) to a command's parser."""
    sp.add_argument(
        "--library",
        help="expression library JSON, or a bundled library by name: default, arkit (ARKit's "
        "52 shapes), ict (default: the bundled default library)",
    )
    sp.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    if targets:
        sp.add_argument(
            "--mesh",
            nargs="+",
            metavar="MESH",
            help="target mesh(es): OBJ, PLY, STL, OFF, VTK, VTP, glTF, GLB "
            "(default: the bundled characters)",
        )
        sp.add_argument(
            "--landmarks",
            nargs="+",
            metavar="JSON",
            help="landmark file per mesh (default: <mesh>.landmarks.json)",
        )
    return sp


def run_command(args: argparse.Namespace) -> int:
    """Run ``args.func(args)`` and turn what it raises into one line and an exit status.

    Warnings (numpy's ``RuntimeWarning`` and the like) are held back while the command runs:
    a command that fails prints its one line and nothing else; one that succeeds shows each
    distinct warning afterwards, one line each.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        status = _run(args)
    if status == 0:
        seen = set()
        for w in caught:
            line = " ".join(f"warning: {w.category.__name__}: {w.message}".split())
            if line not in seen:
                seen.add(line)
                print(line, file=sys.stderr)
    return status


def _run(args: argparse.Namespace) -> int:
    try:
        return args.func(args)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:  # a bug: one line, unless asked for the traceback
        if args.debug:
            raise
        print(
            f"internal error ({type(exc).__name__}: {exc}); rerun with --debug and report it",
            file=sys.stderr,
        )
        return EXIT_BUG


def progress_bar(total: int, desc: str, quiet: bool):
    """A progress bar on stderr, counting expressions: only on a terminal (a log or a pipe
    gets no ``\\r`` lines; the commands print plain lines there), none when quiet or for one.
    Its ``write`` prints a line either way."""
    from tqdm import tqdm

    return tqdm(
        total=total,
        desc=desc,
        unit="expr",
        file=sys.stderr,
        disable=quiet or total <= 1 or not _is_terminal(sys.stderr),
        leave=False,
    )


def _is_terminal(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def read_targets(args) -> list:
    """(mesh, landmarks) pairs from the command line, or the bundled characters."""
    from app.core.resources import default_target_meshes

    meshes = args.mesh or default_target_meshes()
    if not meshes:
        raise InputError("no target mesh given and no bundled characters found")
    lms = args.landmarks or []
    if lms and len(lms) != len(meshes):
        raise InputError(
            f"got {len(meshes)} meshes but {len(lms)} landmark files: give one "
            "landmark file per mesh, or none to use <mesh>.landmarks.json"
        )
    return [(m, lms[i] if lms else None) for i, m in enumerate(meshes)]


def read_residuals(args, library):
    """``--residuals NPZ``: the capture's per-vertex residuals, ``(base landmarks, fields)``,
    or ``None``; a file with none for the library's expressions is an error."""
    if not args.residuals:
        return None
    from app.model.capture import load_residuals

    residuals = load_residuals(args.residuals)
    known = residuals.names(library)
    if not known:
        raise InputError(
            f"{args.residuals}: no residual for any expression of the library "
            f"(it has {', '.join(sorted(residuals.fields)) or 'none'})"
        )
    if not args.quiet:
        print(f"per-vertex residual (not rules) added to: {', '.join(known)}", file=sys.stderr)
    return residuals
