"""``python main.py record``: record the library's proportions on a base."""

from __future__ import annotations

import sys

from app.cli.common import Command


def add_arguments(r) -> None:
    r.add_argument("--mesh", required=True, help="the base mesh")
    r.add_argument("--landmarks", help="default: <mesh>.landmarks.json")
    r.add_argument("--out", required=True, help="the recorded library JSON")


def run(args) -> int:
    from app.jobs import load_character, load_default_or
    from app.model.cloning import record_library
    from app.model.library import save_library

    library = load_default_or(args.library)
    base = load_character(args.mesh, args.landmarks)
    lib, refused = record_library(library, base)
    save_library(args.out, lib)
    if not args.quiet:
        for why in refused.values():
            print(f"refused: {why}", file=sys.stderr)
        print(f"recorded {len(lib.expressions)} expressions on {base.name} -> {args.out}")
    return 0


COMMAND = Command(
    "record",
    help="record the library's proportions on a base",
    add_arguments=add_arguments,
    run=run,
)
