"""``python main.py capture``: turn example meshes (blendshapes) into a rule-based library.

    python main.py capture --base neutral.obj --landmarks neutral.landmarks.json \\
        --examples shapes/ --out captured.json [--library measures.json] [--steps 10]

``--examples`` is a folder with one mesh per expression (named by the file name; a file called
``neutral`` is skipped) or one GLB/glTF whose morph targets are the expressions (names kept).
Every example must have the base's vertex count and order. The output is an ordinary
expression library (the chosen library's measures plus one expression per example, with its
proportions recorded on the base); a JSON report beside it gives, per expression, the mean and
maximum vertex error divided by the inter-ocular distance and the share of the example's
displacement the zones reproduce.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from app.cli.common import Command
from app.core.errors import InputError

REPORT_FORMAT = "expression-cloning/capture-report"


def add_arguments(p) -> None:
    """Add the ``capture`` command's own options (see :data:`COMMAND`)."""
    p.add_argument(
        "--base",
        help="the base's neutral mesh (default: the GLB's neutral, or the folder's neutral.* mesh)",
    )
    p.add_argument("--landmarks", help="the base's landmarks (default: <base>.landmarks.json)")
    p.add_argument(
        "--examples",
        required=True,
        metavar="DIR|FILE.glb",
        help="a folder of meshes named after their expressions, or a GLB/glTF with morph targets",
    )
    p.add_argument("--out", required=True, help="the captured library JSON")
    p.add_argument("--report", help="quality report JSON (default: <out>.report.json)")
    p.add_argument(
        "--steps",
        type=int,
        default=10,
        help="playback step count N the zones are fitted for (default 10)",
    )
    p.add_argument(
        "--max-zones",
        type=int,
        default=None,
        help="at most this many zones per expression (default 48)",
    )
    p.add_argument("--expression", nargs="+", metavar="NAME", help="capture only these examples")
    p.add_argument("--name", default=None, help="library name (default: the output's stem)")
    p.add_argument(
        "--residual",
        action="store_true",
        help="also keep what the zones leave over as a per-vertex residual, "
        "written beside the library as <out>.residuals.npz (not a rule; "
        "off by default)",
    )
    p.add_argument(
        "--jobs",
        type=int,
        default=1,
        metavar="N",
        help="fit the examples in N worker processes (default 1; the same library and "
        "report, faster on a machine with cores to spare)",
    )
    p.add_argument(
        "--symmetry",
        choices=("auto", "on", "off"),
        default="auto",
        help="tie left and right zones as mirror images: 'auto' (default) for the "
        "examples that are their own mirror image on a symmetric base, 'on' "
        "for all, 'off' for none",
    )


def _load_base(args, neutral_from_examples):
    """The base character: --base with its landmarks, or the GLB's own neutral."""
    from app.core.resources import landmarks_beside
    from app.jobs import load_character
    from app.model.character import Character
    from app.model.landmarks import load_landmarks

    if args.base:
        return load_character(args.base, args.landmarks)
    if neutral_from_examples is None:
        raise InputError(
            "--base is required unless --examples is a GLB/glTF (or a folder with a neutral mesh)"
        )
    examples = Path(args.examples)
    beside = examples / neutral_from_examples.name if examples.is_dir() else examples
    lpath = Path(args.landmarks) if args.landmarks else landmarks_beside(beside)
    if not lpath.exists():
        raise InputError(
            f"{args.examples}: no landmark file (looked for {lpath}); pass one with --landmarks"
        )
    lms = load_landmarks(lpath, mesh=neutral_from_examples)
    return Character(
        neutral_from_examples,
        lms,
        Path(neutral_from_examples.name).stem if examples.is_dir() else examples.stem,
    )


def cmd_capture(args) -> int:
    from tqdm import tqdm

    from app.jobs import load_default_or
    from app.model.capture import (
        CaptureOptions,
        capture_library,
        check_examples,
        read_examples,
    )
    from app.model.library import load_library, save_library

    if args.steps < 1:
        raise InputError(f"--steps must be >= 1, got {args.steps}")
    if args.jobs < 1:
        raise InputError(f"--jobs must be >= 1, got {args.jobs}")
    if args.max_zones is not None and args.max_zones < 1:
        raise InputError(f"--max-zones must be >= 1, got {args.max_zones}")
    out = Path(args.out)
    if out.suffix.lower() != ".json":
        raise InputError(f"{out}: the library must be a .json file")
    measures = load_default_or(args.library)
    neutral, examples = read_examples(args.examples)
    if args.expression:
        known = {n for n, _ in examples}
        missing = [n for n in args.expression if n not in known]
        if missing:
            raise InputError(
                f"no example named {', '.join(missing)} in {args.examples} (it "
                f"has: {', '.join(sorted(known))})"
            )
        examples = [(n, v) for n, v in examples if n in set(args.expression)]
    base = _load_base(args, neutral if not args.base else None)
    # every example, and with --base the examples' own neutral, must be of the base's mesh
    # (without --base the base is that neutral)
    check_examples(base, args.examples, neutral if args.base else None, examples)
    opts = dict(steps=args.steps, residual=args.residual, symmetry=args.symmetry)
    if args.max_zones is not None:
        opts["max_zones"] = args.max_zones
    options = CaptureOptions(**opts)

    bar = tqdm(
        total=len(examples),
        desc="capturing",
        unit="expr",
        file=sys.stderr,
        disable=args.quiet,
        leave=False,
        bar_format="{l_bar}{bar}| {n:.1f}/{total} [{elapsed}<{remaining}] {postfix}",
    )

    def progress(done, total, label):
        bar.n = done / max(total, 1) * len(examples)
        bar.set_postfix_str(label, refresh=True)

    try:
        lib, results = capture_library(
            base, examples, measures, options, progress, name=args.name or out.stem, jobs=args.jobs
        )
    finally:
        bar.close()
    save_library(out, lib)
    load_library(out)  # what was written must read back and validate
    residuals = None
    if args.residual:
        from app.model.capture import save_residuals

        residuals = out.with_name(out.stem + ".residuals.npz")
        save_residuals(residuals, base, {r.quality.expression: r.residual for r in results})
    report = Path(args.report) if args.report else out.with_name(out.stem + ".report.json")
    doc = report_document(base, lib, results, options, out)
    if residuals is not None:
        doc["residuals"] = {
            "file": str(residuals),
            "note": "per-vertex residual (not rules): what the zones leave over, carried onto "
            "targets through the landmarks (python main.py clone --residuals); "
            "the shares above are the zones' alone",
        }
    from app.io.atomic import atomic_write_text

    atomic_write_text(report, json.dumps(doc, indent=1) + "\n")
    if not args.quiet:
        print(format_table(results, base.frame.scale))
        extra = f"; per-vertex residual (not rules): {residuals}" if residuals else ""
        print(f"{len(results)} expressions -> {out}; report: {report}{extra}")
    return 0


def report_document(base, lib, results, options, out) -> dict:
    """The JSON quality report of a capture."""
    shares = [r.quality.share for r in results]
    return {
        "format": REPORT_FORMAT,
        "version": 1,
        "base": base.name,
        "vertices": base.mesh.n_vertices,
        "iod": base.frame.scale,
        "library": str(out),
        "steps": options.steps,
        "max_zones": options.max_zones,
        "units": "errors are divided by the base's inter-ocular distance |ex_r - ex_l|; "
        "share = 1 - |fit - example| / |example - neutral| over all vertices",
        "summary": {
            "expressions": len(results),
            "mean_share": float(np.mean(shares)) if shares else None,
            "min_share": float(np.min(shares)) if shares else None,
            "seconds": float(sum(r.quality.seconds for r in results)),
        },
        "symmetry": options.symmetry,
        "expressions": [
            dict(r.quality.to_dict(), refused_measures=sorted(r.refused), symmetric=r.symmetric)
            for r in results
        ],
    }


def format_table(results, iod: float) -> str:
    """The per-expression table printed by the command (and pasted into the docs)."""
    lines = [
        f"{'expression':<16} {'zones':>5} {'share':>6} {'mean err':>9} {'max err':>8} "
        f"{'time':>6}  symmetric",
        f"{'':<16} {'':>5} {'':>6} {'(iod)':>9} {'(iod)':>8} {'(s)':>6}",
    ]
    for r in results:
        q = r.quality
        lines.append(
            f"{q.expression:<16} {q.zones:>5d} {q.share:>6.3f} {q.mean_error:>9.4f} "
            f"{q.max_error:>8.4f} {q.seconds:>6.1f}  {'yes' if r.symmetric else 'no'}"
        )
    if results:
        shares = [r.quality.share for r in results]
        lines.append(f"{'mean':<16} {'':>5} {np.mean(shares):>6.3f}   (lowest {min(shares):.3f})")
    return "\n".join(lines)


COMMAND = Command(
    "capture",
    help="capture expressions from example meshes (blendshapes) as rules",
    description="Fit moving influence zones to each example expression of the base and "
    "write them as a library of rule-based expressions (with proportions "
    "recorded on the base), plus a JSON quality report.",
    add_arguments=add_arguments,
    run=cmd_capture,
)
