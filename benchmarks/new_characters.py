"""Characters nobody tuned for, landmarked as a new user would: do the clones hold?

    .venv/bin/python benchmarks/new_characters.py [--only NAME ...] [--sheets DIR] [--json OUT]

A script, not a test. For each head in ``benchmarks/data/new_characters/`` (the cow head,
Spot, the stuffed toy's head and full body, the Fran scan, the full cat; none of them is
bundled) it does what a new user does in the application:

1. the eight picks of ``picks.json`` (eye corners, nose tip, mouth corners, chin; clicked on a
   rendered view of the mesh), snapped onto the surface;
2. **Propose from picks** (:func:`app.model.proposals.propose_from_picks`, the bundled base as
   the template) and **Accept all**;
3. the clone checklist's diagnosis (:func:`app.model.diagnosis.diagnose`) and, when it offers
   the cure, **Cut openings...** with the dialog's defaults (the openings it found closed);
4. every expression of the default library and of the captured ICT library cloned
   (:func:`app.jobs.clone_to_target`), each with its verdict, and every pair of expressions
   mixed at full weight (the neutral plus both displacements);
5. folded and self-intersecting triangles counted for each clone and each mix
   (:func:`app.model.cloning.clone.surface_damage`: turned over from the neutral; crossing a
   triangle they did not cross in the neutral, and of those how many lie at the lips or lids);
6. with ``--sheets DIR``, a contact sheet per character and library, to look at cell by cell.

It prints one table (and writes ``--json``); ``benchmarks/new_characters.md`` keeps the last
run's table, which the README quotes.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.core.errors import InputError  # noqa: E402
from app.core.resources import DEFAULT_LIBRARY  # noqa: E402
from app.io.meshes import read_mesh  # noqa: E402
from app.jobs import clone_to_target  # noqa: E402
from app.model.character import Character  # noqa: E402
from app.model.cloning.clone import surface_damage  # noqa: E402
from app.model.cloning.verdicts import verdict  # noqa: E402
from app.model.diagnosis import diagnose  # noqa: E402
from app.model.landmarks import LandmarkSet, snap_to_surface  # noqa: E402
from app.model.library import load_library  # noqa: E402
from app.model.openings import open_character  # noqa: E402
from app.model.proposals import Review, bundled_template, propose_from_picks  # noqa: E402

DATA = ROOT / "benchmarks" / "data" / "new_characters"
LIBRARIES = {
    "default": DEFAULT_LIBRARY,
    "ict": ROOT / "resources" / "blendshapes" / "ict_captured_library.json",
}


def landmark_as_new_user(name: str, entry: dict) -> tuple[Character, dict]:
    """The character after picks, Propose, Accept all, and the cure when offered."""
    mesh = read_mesh(DATA / entry["mesh"])
    codes = list(entry["picks"])
    sps = snap_to_surface(mesh, np.array([entry["picks"][c] for c in codes], float))
    picks = LandmarkSet(points=dict(zip(codes, sps, strict=True)), mesh_name=mesh.name)
    template = bundled_template()
    proposals = propose_from_picks(mesh, picks, template)
    review = Review(picks).with_proposals(proposals).accept_all()
    char = Character(mesh, review.confirmed, name)
    steps = {"picks": len(codes), "proposed": len(proposals), "cure": ""}
    library = load_library(DEFAULT_LIBRARY)
    findings = diagnose(char, library)
    steps["findings"] = [f"{f.severity}: {f.message}" for f in findings]
    cut = sorted({f.opening for f in findings if f.cure and f.opening})
    if cut:
        opened = open_character(mesh, review.confirmed, cut=tuple(cut))
        char = Character(opened.mesh, opened.landmarks, name)
        steps["cure"] = "cut " + " + ".join(cut)
        if opened.subdivisions:
            steps["cure"] += f" (subdivided {opened.subdivisions}x first)"
        steps["subdivisions"] = opened.subdivisions
        steps["after_cure"] = [f"{f.severity}: {f.message}" for f in diagnose(char, library)]
    return char, steps


def mixes(char: Character, clones) -> dict:
    """Damage of every pair mixed at full weight."""
    neutral = char.mesh.vertices
    worst = (0, 0, "")
    folded = crossing = bad = 0
    for a, b in itertools.combinations(clones, 2):
        v = a.vertices + b.vertices - neutral
        f, x, at = surface_damage(char, v)
        folded += f
        crossing += x
        bad += int(f > 0 or x > at)
        if (f, x) > worst[:2]:
            worst = (f, x, f"{a.expression} + {b.expression}")
    n = len(clones) * (len(clones) - 1) // 2
    return {"pairs": n, "folded": folded, "crossing": crossing, "broken_pairs": bad, "worst": worst}


def run_character(name: str, entry: dict, sheets: Path | None) -> dict:
    t0 = time.perf_counter()
    out: dict = {"character": name}
    try:
        char, steps = landmark_as_new_user(name, entry)
    except InputError as exc:
        out["error"] = str(exc)
        return out
    out.update(steps)
    out["libraries"] = {}
    for lib_name, path in LIBRARIES.items():
        library = load_library(path)
        try:
            res = clone_to_target(library, char)
        except InputError as exc:
            out["libraries"][lib_name] = {"error": str(exc)}
            continue
        verdicts = [verdict(c, c.options) for c in res.clones]
        words = [v.word for v in verdicts]
        row = {
            "expressions": len(res.clones),
            "reads": words.count("reads"),
            "weak": words.count("weak"),
            "broken": words.count("broken"),
            "folded": sum(c.folded_triangles for c in res.clones),
            "folded_at_openings": sum(c.folds_at_openings for c in res.clones),
            "crossing": sum(c.intersecting_triangles for c in res.clones),
            "crossing_at_openings": sum(c.crossings_at_openings for c in res.clones),
            "verdicts": {c.expression: v.text() for c, v in zip(res.clones, verdicts, strict=True)},
            "squeezed_relaxed": sum(c.squeezed_triangles for c in res.clones),
            "damage": {
                c.expression: [c.folded_triangles, c.intersecting_triangles]
                for c in res.clones
                if c.folded_triangles or c.intersecting_triangles
            },
            "mixes": mixes(char, res.clones),
        }
        out["libraries"][lib_name] = row
        if sheets is not None:
            from app.render.sheets import render_contact_sheet  # VTK only when asked

            base = _base()
            render_contact_sheet(
                library,
                base,
                [char],
                [e.name for e in library.expressions],
                sheets / f"{name}_{lib_name}.png",
                per_model=False,
                quiet=True,
            )
    out["seconds"] = round(time.perf_counter() - t0, 1)
    return out


_BASE: list = []


def _base() -> Character:
    if not _BASE:
        from app.core.resources import DEFAULT_BASE_MESH
        from app.jobs import load_character

        _BASE.append(load_character(DEFAULT_BASE_MESH))
    return _BASE[0]


def table(rows: list[dict]) -> str:
    head = (
        "| character | cure | library | reads / weak / broken | folded (at lips/lids) | crossing "
        "(at lips/lids) | pairs mixed: folded, crossing, broken pairs | worst pair |\n"
        "|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['character']} | error: {r['error']} | | | | | | |")
            continue
        for lib, s in r["libraries"].items():
            if "error" in s:
                cure = r["cure"] or "-"
                lines.append(f"| {r['character']} | {cure} | {lib} | error: {s['error']} |||||")
                continue
            m = s["mixes"]
            worst = f"{m['worst'][2]} ({m['worst'][0]}, {m['worst'][1]})" if m["worst"][2] else "-"
            lines.append(
                f"| {r['character']} | {r['cure'] or '-'} | {lib} | "
                f"{s['reads']} / {s['weak']} / {s['broken']} | "
                f"{s['folded']} ({s.get('folded_at_openings', 0)}) | "
                f"{s['crossing']} ({s['crossing_at_openings']}) | "
                f"{m['folded']}, {m['crossing']}, {m['broken_pairs']} of {m['pairs']} | {worst} |"
            )
    return head + "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", help="characters to run (default: all)")
    ap.add_argument("--sheets", type=Path, help="write contact sheets into this folder")
    ap.add_argument("--json", type=Path, help="write the figures as JSON")
    ap.add_argument("--md", type=Path, help="write the table as Markdown")
    args = ap.parse_args(argv)
    doc = json.loads((DATA / "picks.json").read_text())
    rows = []
    for name, entry in doc["characters"].items():
        if args.only and name not in args.only:
            continue
        row = run_character(name, entry, args.sheets)
        rows.append(row)
        print(
            f"{name}: {row.get('error') or row['cure'] or 'no cure'}; "
            f"{row.get('seconds', 0)} s; findings: {row.get('findings')}",
            flush=True,
        )
    text = table(rows)
    print(text)
    if args.md:
        args.md.write_text(text)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
