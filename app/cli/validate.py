"""``python main.py validate``: check a library or landmark JSON document."""

from __future__ import annotations

from app.cli.common import Command
from app.core.errors import InputError


def add_arguments(v) -> None:
    v.add_argument("file")


def run(args) -> int:
    from app.model.landmarks import load_landmarks
    from app.model.library import load_library
    from app.model.schema import read_json

    doc = read_json(args.file)
    fmt = doc.get("format") if isinstance(doc, dict) else None
    if fmt == "expression-cloning/library":
        lib = load_library(args.file)
        print(
            f"{args.file}: library '{lib.name}' with {len(lib.measures)} measures and "
            f"{len(lib.expressions)} expressions: valid"
        )
    elif fmt == "expression-cloning/landmarks":
        lms = load_landmarks(args.file)
        print(f"{args.file}: {len(lms)} landmarks: valid")
    else:
        raise InputError(
            f"{args.file}: $.format: not a library or landmark document (format is {fmt!r})"
        )
    return 0


COMMAND = Command(
    "validate",
    help="check a library or landmark JSON document",
    add_arguments=add_arguments,
    run=run,
    common=False,
)
