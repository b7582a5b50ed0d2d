"""Build the bundled ARKit library, ``resources/library/arkit_library.json``.

    .venv/bin/python tools/build_arkit_library.py            # ~2-4 min on two cores
    .venv/bin/python tools/build_arkit_library.py --check    # are the inputs the recorded ones?

Source: the ICT Face Model's generic face with its 53 ARKit blendshapes,
``tools/data/ict_arkit/ict_generic_arkit53.glb`` (MIT, README and licence beside it), with the
landmarks of ``resources/blendshapes/ict_generic.landmarks.json`` (the same mesh).

What it does, and why (docs/DESIGN-DECISIONS.md, "The ARKit library"):

1. Captures (``app.model.capture``, default options) the subject's **left** side of every
   left/right pair (``eyeBlink_L`` -> ``eyeBlinkLeft``) and every midline shape
   (``jawOpen``, ...). ``browInnerUp`` and ``cheekPuff`` are one shape in ARKit and two halves
   in the ICT model: their halves are summed into one example, captured as one.
2. Makes each **right** shape the mirror image of its left one (``app.model.mirror``), then
   records its proportions on the base, so the two are mirror images by construction.
3. ``tongueOut`` has nothing to capture (neither the model nor the characters have a tongue):
   it is an expression with no zones, so the set carries all 52 names.
4. Writes the library in ARKit's order, a report (``docs/arkit/arkit_report.json``: the share
   of each shape's ICT example the capture, or its mirror image, reproduces) and the inputs'
   hashes (``resources/library/arkit_library.inputs.json``), which the test of the bundled
   content compares with the files of today.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.io.atomic import atomic_write_text  # noqa: E402
from app.jobs import load_default_or  # noqa: E402
from app.model.arkit import ARKIT_NAMES, arkit_name, is_left  # noqa: E402
from app.model.capture import CaptureOptions, capture_library, read_examples  # noqa: E402
from app.model.character import Character  # noqa: E402
from app.model.cloning import apply_expression, record_expression  # noqa: E402
from app.model.landmarks import load_landmarks  # noqa: E402
from app.model.library import save_library  # noqa: E402
from app.model.mirror import mirror_expression, mirror_name  # noqa: E402
from app.model.rules import Expression  # noqa: E402

SOURCE = ROOT / "tools" / "data" / "ict_arkit" / "ict_generic_arkit53.glb"
LANDMARKS = ROOT / "resources" / "blendshapes" / "ict_generic.landmarks.json"
OUT = ROOT / "resources" / "library" / "arkit_library.json"
INPUTS = OUT.with_name("arkit_library.inputs.json")
REPORT = ROOT / "docs" / "arkit" / "arkit_report.json"
TABLE = ROOT / "docs" / "arkit" / "table.md"
# Two halves in the ICT model, one shape in ARKit.
SUMMED = {
    "browInnerUp": ("browInnerUp_L", "browInnerUp_R"),
    "cheekPuff": ("cheekPuff_L", "cheekPuff_R"),
}
NO_SOURCE = {
    "tongueOut": "ARKit's tongueOut: neither the ICT model nor the bundled characters have a "
    "tongue, so it has no zones; it is here so that the set has all 52 names."
}
OPTIONS = CaptureOptions()


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def inputs() -> dict:
    """What the library is made from: the files' hashes and the capture's options. The
    generator's code is hashed too (this script, the mirror), so an edit makes it stale."""
    files = [
        SOURCE,
        LANDMARKS,
        ROOT / "resources" / "library" / "default_library.json",  # its measures
        Path(__file__).resolve(),
        ROOT / "app" / "model" / "mirror.py",
        ROOT / "app" / "model" / "arkit.py",
    ]
    return {
        "format": "expression-cloning/build-inputs",
        "version": 1,
        "output": str(OUT.relative_to(ROOT)),
        "command": "python tools/build_arkit_library.py",
        "files": {str(p.relative_to(ROOT)): _sha256(p) for p in files},
        "capture_options": json.loads(json.dumps(vars(OPTIONS))),
    }


def examples_to_capture(examples: list[tuple[str, np.ndarray]], neutral: np.ndarray):
    """``[(arkit name, vertices)]``: the left shapes, the midline ones, the summed halves."""
    by_name = dict(examples)
    out = []
    for name in ARKIT_NAMES:
        if name in SUMMED:
            a, b = SUMMED[name]
            out.append((name, by_name[a] + by_name[b] - neutral))
        elif name in NO_SOURCE or name.endswith("Right") and is_left(mirror_name(name)):
            continue
        else:
            out.append((name, by_name[_example_of(name)]))
    return out


def share(base, verts: np.ndarray, example: np.ndarray) -> float:
    d = example - base.mesh.vertices
    return float(1.0 - np.linalg.norm(verts - example) / np.linalg.norm(d))


def build(out: Path = OUT, report: Path = REPORT, table: Path = TABLE) -> None:
    t0 = time.perf_counter()
    neutral, examples = read_examples(SOURCE)
    ict = {arkit_name(n): v for n, v in examples if arkit_name(n)}
    base = Character(neutral, load_landmarks(LANDMARKS, mesh=neutral), "ict_generic")
    measures = load_default_or(None)
    todo = examples_to_capture(examples, neutral.vertices)
    print(f"capturing {len(todo)} shapes of {SOURCE.name} ...", flush=True)

    def progress(done, total, label):
        print(f"\r  {label:<20} {100 * done / total:5.1f} %", end="", file=sys.stderr, flush=True)

    lib, results = capture_library(base, todo, measures, OPTIONS, progress, name="arkit")
    print(file=sys.stderr)
    rows = {}
    for r in results:
        q = r.quality
        rows[q.expression] = dict(
            q.to_dict(), source="captured", symmetric=r.symmetric, example=_example_of(q.expression)
        )
    captured = {e.name: e for e in lib.expressions}
    exprs: list[Expression] = []
    for name in ARKIT_NAMES:
        if name in captured:
            exprs.append(captured[name])
        elif name in NO_SOURCE:
            e = Expression(name, (), OPTIONS.steps, NO_SOURCE[name])
            exprs.append(record_expression(e, base, lib).expression)
            rows[name] = {"expression": name, "source": "none", "share": None, "zones": 0}
        else:
            left = captured[mirror_name(name)]
            m = mirror_expression(left, lib, name=name)
            lib = m.library(lib)
            e = record_expression(m.expression, base, lib).expression
            e = replace(e, description=f"The mirror image of {left.name}. " + e.description)
            exprs.append(e)
            verts = apply_expression(e, base, lib)
            rows[name] = {
                "expression": name,
                "source": f"mirror of {left.name}",
                "share": share(base, verts, ict[name]),
                "zones": len(e.zones),
                "example": _example_of(name),
            }
    lib = replace(lib, expressions=tuple(exprs), name="arkit")
    out.parent.mkdir(parents=True, exist_ok=True)
    save_library(out, lib)
    atomic_write_text(INPUTS if out == OUT else out.with_suffix(".inputs.json"),
                      json.dumps(inputs(), indent=1) + "\n")  # fmt: skip
    wall = time.perf_counter() - t0
    doc = {
        "format": "expression-cloning/arkit-report",
        "version": 1,
        "source": str(SOURCE.relative_to(ROOT)),
        "library": str(OUT.relative_to(ROOT)),
        "units": "share = 1 - |shape - example| / |example - neutral| over all vertices of "
        "the ICT base; a mirrored shape is compared with the ICT model's own right shape",
        "seconds": wall,
        "expressions": [rows[n] for n in ARKIT_NAMES],
    }
    report.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(report, json.dumps(doc, indent=1) + "\n")
    atomic_write_text(table, markdown_table(doc))
    print(f"wrote {out} ({len(exprs)} expressions, {wall:.0f} s)")


def _example_of(name: str) -> str:
    if name in SUMMED:
        return " + ".join(SUMMED[name])
    if name in ("jawLeft", "jawRight", "mouthLeft", "mouthRight"):  # the same in both
        return name
    if name.endswith("Left"):
        return name[: -len("Left")] + "_L"
    if name.endswith("Right"):
        return name[: -len("Right")] + "_R"
    return name


def markdown_table(doc: dict) -> str:
    lines = [
        "| ARKit shape | made by | ICT example | zones | share |",
        "|---|---|---|---:|---:|",
    ]
    for r in doc["expressions"]:
        s = "–" if r["share"] is None else f"{r['share']:.3f}"
        lines.append(
            f"| `{r['expression']}` | {r['source']} | {r.get('example', '–')} | "
            f"{r['zones']} | {s} |"
        )
    shares = [r["share"] for r in doc["expressions"] if r["share"] is not None]
    cap = [r["share"] for r in doc["expressions"] if r["source"] == "captured"]
    mir = [r["share"] for r in doc["expressions"] if r["source"].startswith("mirror")]
    lines += [
        "",
        f"Mean share: {np.mean(shares):.3f} over {len(shares)} shapes "
        f"(captured {np.mean(cap):.3f} over {len(cap)}, mirrored {np.mean(mir):.3f} over "
        f"{len(mir)}); lowest {min(shares):.3f}.",
        "",
    ]
    return "\n".join(lines)


def check() -> list[str]:
    """The recorded inputs that differ from today's files (empty: the library is current)."""
    recorded = json.loads(INPUTS.read_text())
    now = inputs()
    out = [f for f, h in now["files"].items() if recorded["files"].get(f) != h]
    if recorded["capture_options"] != now["capture_options"]:
        out.append("capture options")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="only compare the recorded inputs")
    args = ap.parse_args(argv)
    if args.check:
        stale = check()
        print("current" if not stale else "stale: " + ", ".join(stale))
        return 1 if stale else 0
    build()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
