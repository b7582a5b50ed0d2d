"""``python main.py validate``: check a library, landmark or project document, or a residual
file, and say where it is wrong."""

from __future__ import annotations

from pathlib import Path

from app.cli.common import Command
from app.core.errors import InputError


def add_arguments(v) -> None:
    v.add_argument("file", help="a library, landmarks or project JSON, or a residuals .npz")


def run(args) -> int:
    from app.model.landmarks import load_landmarks
    from app.model.library import load_library
    from app.model.schema import LIBRARY_FORMAT, PROJECT_FORMAT, read_json

    if Path(args.file).suffix.lower() == ".npz":
        from app.model.capture.residuals import read_residuals

        got = read_residuals(args.file)
        count = len(got.fields) if hasattr(got, "fields") else len(got)
        print(f"{args.file}: {count} residuals: valid")
        return 0
    doc = read_json(args.file)
    fmt = doc.get("format") if isinstance(doc, dict) else None
    if fmt == LIBRARY_FORMAT:
        lib = load_library(args.file)
        print(
            f"{args.file}: library '{lib.name}' with {len(lib.measures)} measures and "
            f"{len(lib.expressions)} expressions: valid"
        )
    elif fmt == "expression-cloning/landmarks":
        lms = load_landmarks(args.file)
        print(f"{args.file}: {len(lms)} landmarks: valid")
    elif fmt == PROJECT_FORMAT:
        from app.model.project import load_project

        project = load_project(args.file)  # its meshes, landmarks, proposals and residuals too
        print(
            f"{args.file}: project with {len(project.targets)} targets and "
            f"{len(project.library.expressions)} expressions: valid"
        )
    else:
        raise InputError(
            f"{args.file}: $.format: not a library, landmark or project document "
            f"(format is {fmt!r})"
        )
    return 0


COMMAND = Command(
    "validate",
    help="check a library, landmark or project document, or a residuals file",
    add_arguments=add_arguments,
    run=run,
    common=False,
)
