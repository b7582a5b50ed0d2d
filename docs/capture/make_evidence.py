"""Reproduce the capture evidence in docs/capture/README.md.

    .venv/bin/python docs/capture/make_evidence.py --ict ICT_GENERIC_DIR
    .venv/bin/python docs/capture/make_evidence.py --ict ICT_GENERIC_DIR --sheet-only  # step 3

``ICT_GENERIC_DIR`` is the ICT-FaceKit generic face (``neutral.obj`` and one OBJ per
expression; not shipped). ``--sheet-only`` renders step 3 alone, from the stored library.

1. Captures the 17 ICT-FaceKit expressions (default options) with the landmarks of
   ``resources/blendshapes/ict_generic.landmarks.json``; writes the library to
   ``resources/blendshapes/ict_captured_library.json`` and the report to
   ``docs/capture/ict_report.json``; measures the blink's lid gaps (example vs. capture).
2. Round trip: every expression of the bundled default library applied to the bundled base
   and captured back (at the expression's own step count): ``docs/capture/round_trip.json``.
3. Renders the captured ICT library on the ICT base and cloned onto the bundled characters:
   ``docs/capture/ict_contact_sheet.png``, and the mouths close up:
   ``docs/capture/ict_contact_sheet_mouth.png``, also with the optional per-vertex residual
   added (``..._mouth_residual.png``, not rules).
4. Writes the tables as Markdown: ``docs/capture/tables.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(ROOT))

from app.cli.capture import report_document  # noqa: E402
from app.core.resources import DEFAULT_BASE_MESH, default_target_meshes  # noqa: E402
from app.io.atomic import atomic_write_text  # noqa: E402
from app.jobs import load_character, load_default_or  # noqa: E402
from app.model.capture import (  # noqa: E402
    CaptureOptions,
    CaptureSetup,
    capture_expression,
    capture_library,
    library_residuals,
    opening_gap,
    read_examples,
)
from app.model.cloning import apply_expression  # noqa: E402
from app.model.library import load_library, save_library  # noqa: E402

ICT_LANDMARKS = ROOT / "resources" / "blendshapes" / "ict_generic.landmarks.json"
ICT_LIBRARY = ROOT / "resources" / "blendshapes" / "ict_captured_library.json"


def capture_ict(ict: Path, lines: list[str]):
    base = load_character(ict / "neutral.obj", ICT_LANDMARKS, "ict_generic")
    _, examples = read_examples(ict)
    measures = load_default_or(None)
    opts = CaptureOptions()
    t0 = time.perf_counter()
    lib, results = capture_library(base, examples, measures, opts, name="ict_captured")
    wall = time.perf_counter() - t0
    save_library(ICT_LIBRARY, lib)
    doc = report_document(base, lib, results, opts, ICT_LIBRARY.relative_to(ROOT))
    ex = dict(examples)
    blink = [r for r in results if r.quality.expression == "blink"]
    gaps = {}
    if blink:
        for s in "rl":
            gaps[s] = {
                "neutral": opening_gap(base, base.mesh.vertices, f"en_{s}", f"ex_{s}"),
                "example": opening_gap(base, ex["blink"], f"en_{s}", f"ex_{s}"),
                "captured": opening_gap(base, blink[0].vertices, f"en_{s}", f"ex_{s}"),
            }
        doc["blink_lid_gap_iod"] = {
            s: {k: {"smallest": v[0], "open": v[1]} for k, v in g.items()} for s, g in gaps.items()
        }
    atomic_write_text(HERE / "ict_report.json", json.dumps(doc, indent=1) + "\n")
    lines += [
        f"ICT-FaceKit generic face, {base.mesh.n_vertices} vertices, "
        f"{len(results)} expressions, N = {opts.steps} steps, at most "
        f"{opts.max_zones} zones; {wall:.0f} s in all.",
        "",
        "| expression | zones | share | mean error (iod) | max error (iod) | time (s) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in results:
        q = r.quality
        lines.append(
            f"| {q.expression} | {q.zones} | {q.share:.3f} | {q.mean_error:.4f} | "
            f"{q.max_error:.4f} | {q.seconds:.1f} |"
        )
    shares = [r.quality.share for r in results]
    lines += [
        f"| **mean** | {np.mean([r.quality.zones for r in results]):.0f} | "
        f"**{np.mean(shares):.3f}** | | | |",
        "",
        f"Lowest share: {min(shares):.3f} ({results[int(np.argmin(shares))].quality.expression}).",
        "",
    ]
    if gaps:
        lines += [
            "Blink, gap between the lid margins (iod; smallest over the margin band, "
            "and largest along the closest ring):",
            "",
            "| eye | neutral | example | captured |",
            "|---|---|---|---|",
        ]
        for s, g in gaps.items():
            cells = [f"{g[k][0]:+.4f} / {g[k][1]:.4f}" for k in ("neutral", "example", "captured")]
            lines.append(f"| {s} | " + " | ".join(cells) + " |")
        lines.append("")
    return base, lib


def round_trip(lines: list[str]):
    library = load_default_or(None)
    base = load_character(DEFAULT_BASE_MESH)
    setup = CaptureSetup(base, library)
    rows = []
    lines += [
        f"Round trip on the bundled default library ({len(library.expressions)} "
        f"expressions on {base.name}, {base.mesh.n_vertices} vertices):",
        "",
        "| expression | its zones | captured zones | share |",
        "|---|---:|---:|---:|",
    ]
    for e in library.expressions:
        moved = apply_expression(e, base, library)
        res = capture_expression(setup, e.name, moved, CaptureOptions(steps=e.steps))
        rows.append(
            {
                "expression": e.name,
                "zones": len(e.zones),
                "captured_zones": res.quality.zones,
                "share": res.quality.share,
            }
        )
        lines.append(
            f"| {e.name} | {len(e.zones)} | {res.quality.zones} | {res.quality.share:.3f} |"
        )
    shares = [r["share"] for r in rows]
    lines += ["", f"Lowest share {min(shares):.3f}, mean {np.mean(shares):.3f}.", ""]
    atomic_write_text(HERE / "round_trip.json", json.dumps(rows, indent=1) + "\n")


def contact_sheet(base, lib, ict: Path):
    from app.render.sheets import render_contact_sheet

    targets = [load_character(m) for m in default_target_meshes()]
    names = lib.expression_names()
    files = render_contact_sheet(
        lib, base, targets, names, HERE / "ict_contact_sheet.png", per_model=False, size=180
    )
    # The mouths close up: the cat's is small under its muzzle in a face-sized cell; and the
    # same with the optional per-vertex residual (not rules) added after the zones.
    files += render_contact_sheet(
        lib,
        base,
        targets,
        names,
        HERE / "ict_contact_sheet_mouth.png",
        per_model=False,
        size=180,
        region="mouth",
    )
    residuals = library_residuals(base, lib, read_examples(ict)[1])
    return files + render_contact_sheet(
        lib,
        base,
        targets,
        names,
        HERE / "ict_contact_sheet_mouth_residual.png",
        per_model=False,
        size=180,
        region="mouth",
        residuals=residuals,
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--ict",
        type=Path,
        required=True,
        metavar="ICT_GENERIC_DIR",
        help="the ICT-FaceKit generic face (neutral.obj and the expressions)",
    )
    ap.add_argument("--no-render", action="store_true")
    ap.add_argument(
        "--sheet-only",
        action="store_true",
        help="only re-render the contact sheet from the stored captured library "
        "(after a change to cloning or to the targets)",
    )
    args = ap.parse_args(argv)
    if args.sheet_only:
        base = load_character(args.ict / "neutral.obj", ICT_LANDMARKS, "ict_generic")
        for f in contact_sheet(base, load_library(ICT_LIBRARY), args.ict):
            print(f)
        return 0
    lines: list[str] = []
    base, lib = capture_ict(args.ict, lines)
    round_trip(lines)
    atomic_write_text(HERE / "tables.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    if not args.no_render:
        for f in contact_sheet(base, lib, args.ict):
            print(f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
