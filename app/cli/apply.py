"""``python main.py apply``: one expression at an intensity on one model, as a mesh."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from app.cli.common import Command
from app.core.errors import InputError


def add_arguments(a) -> None:
    a.add_argument("--mesh", required=True, help="the model's mesh")
    a.add_argument("--landmarks", help="its landmarks (default: <mesh>.landmarks.json)")
    a.add_argument("--expression", required=True, help="expression name")
    a.add_argument(
        "--intensity", type=float, default=1.0, help="scales every zone's amount (default 1)"
    )
    a.add_argument(
        "--rules-only",
        action="store_true",
        help="evaluate the rules on the model without the cloning solve",
    )
    a.add_argument(
        "--out", required=True, help="output mesh (.obj, .ply, .glb, or .usda/.usdc/.usd)"
    )
    a.add_argument(
        "--drop-unused-vertices",
        action="store_true",
        help="drop the vertices no face uses (default: kept, as in the file)",
    )
    a.add_argument(
        "--normal-deltas", action="store_true", help="store normal deltas in a GLB's target"
    )
    a.add_argument(
        "--residuals",
        metavar="NPZ",
        help="add the expression's per-vertex residual from a capture (capture "
        "--residual), scaled by the intensity: not rules, off by default",
    )


def run(args) -> int:
    from app.io.meshes import write_glb, write_obj, write_ply
    from app.io.usd import SUFFIXES as USD_SUFFIXES
    from app.io.usd import write_usd
    from app.jobs import apply_to, load_character, load_default_or, unused_note

    if not math.isfinite(args.intensity):
        raise InputError(f"--intensity must be a finite number, got {args.intensity}")
    library = load_default_or(args.library)
    char = load_character(args.mesh, args.landmarks, drop_unused=args.drop_unused_vertices)
    unused = unused_note(char.mesh, args.drop_unused_vertices)
    if unused and not args.quiet:
        print(unused, file=sys.stderr)
    verts = apply_to(library, char, args.expression, args.intensity, not args.rules_only)
    note = ""
    if args.residuals:
        from app.model.capture import load_residuals, transfer_residual

        lms, fields = load_residuals(args.residuals)
        if args.expression not in fields:
            raise InputError(
                f"{args.residuals}: no residual for {args.expression!r} (it has "
                f"{', '.join(sorted(fields)) or 'none'})"
            )
        verts = verts + args.intensity * transfer_residual(fields[args.expression], lms, char)
        note = " (+ per-vertex residual, not rules)"
    out = Path(args.out)
    mesh = char.mesh.with_vertices(verts)
    ext = out.suffix.lower()
    if ext == ".obj":
        write_obj(out, mesh)
    elif ext == ".ply":
        write_ply(out, mesh)
    elif ext == ".glb":
        write_glb(out, char.mesh, [(args.expression, verts)], normal_deltas=args.normal_deltas)
    elif ext in USD_SUFFIXES:
        write_usd(out, char.mesh, [(args.expression, verts)])
    else:
        raise InputError(f"{out}: output must end in .obj, .ply, .glb, .usda, .usdc or .usd")
    if not args.quiet:
        print(f"{char.name}: {args.expression} at intensity {args.intensity:g}{note} -> {out}")
    return 0


COMMAND = Command(
    "apply",
    help="one expression at an intensity -> OBJ/PLY/GLB",
    add_arguments=add_arguments,
    run=run,
)
