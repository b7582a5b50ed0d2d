"""``python main.py render``: an off-screen contact sheet of every expression."""

from __future__ import annotations

from pathlib import Path

from app.cli.common import Command, read_residuals, read_targets
from app.core.errors import InputError


def add_arguments(s) -> None:
    s.add_argument("--out", default="docs/expressions.png", help="the sheet PNG")
    s.add_argument("--base", help="base mesh (default: the bundled base face)")
    s.add_argument("--base-landmarks", help="base landmarks (default: beside the mesh)")
    s.add_argument("--base-only", action="store_true", help="render only the base")
    s.add_argument("--expression", nargs="+", metavar="NAME", help="only these expressions")
    s.add_argument("--cell", type=int, default=220, help="cell size in pixels")
    s.add_argument("--no-per-model", action="store_true", help="skip the per-model images")
    s.add_argument(
        "--region",
        choices=("face", "mouth", "eyes"),
        default="face",
        help="frame every cell on the whole face (default) or a close-up of the mouth or the eyes",
    )
    s.add_argument(
        "--residuals",
        metavar="NPZ",
        help="add a capture's per-vertex residuals (capture --residual) after the "
        "zones, as clone --residuals does; the rows say '+ residual'",
    )


def run(args) -> int:
    from app.core.resources import DEFAULT_BASE_MESH
    from app.jobs import load_character, load_default_or

    try:
        from app.render.sheets import render_contact_sheet
    except ImportError as exc:  # VTK missing its system libraries
        raise InputError(f"off-screen rendering is not available: {exc}") from None
    library = load_default_or(args.library)
    base = load_character(args.base or DEFAULT_BASE_MESH, args.base_landmarks)
    targets = [load_character(m, lm) for m, lm in read_targets(args)] if not args.base_only else []
    names = args.expression or library.expression_names()
    residuals = read_residuals(args, library)
    files = render_contact_sheet(
        library,
        base,
        targets,
        names,
        Path(args.out),
        per_model=not args.no_per_model,
        size=args.cell,
        quiet=args.quiet,
        region=args.region,
        residuals=residuals,
    )
    if not args.quiet:
        for f in files:
            print(f)
    return 0


COMMAND = Command(
    "render",
    help="contact sheet of every expression (off-screen)",
    add_arguments=add_arguments,
    run=run,
    targets=True,
)
