"""``python main.py measure``: the library's measures on a landmarked model at neutral."""

from __future__ import annotations

import json
import math

from app.cli.common import Command
from app.core.errors import InputError


def add_arguments(m) -> None:
    m.add_argument("--mesh", required=True)
    m.add_argument("--landmarks", help="default: <mesh>.landmarks.json")
    m.add_argument("--json", action="store_true", help="print JSON")


def run(args) -> int:
    from app.deform.measures import is_length
    from app.jobs import load_character, load_default_or
    from app.model.cloning import NeutralValues

    library = load_default_or(args.library)
    char = load_character(args.mesh, args.landmarks)
    values = NeutralValues(char, library)
    rows, problems = [], {}
    for m in library.measures:
        missing = char.missing(m.landmarks)
        if missing:
            problems[m.name] = f"missing landmarks {', '.join(missing)}"
            continue
        try:
            rows.append((m, values[m.name]))
        except InputError as exc:
            problems[m.name] = str(exc)
    if args.json:
        doc = {
            "model": char.name,
            "iod": char.frame.scale,
            "measures": {m.name: v for m, v in rows},
            "unavailable": problems,
        }
        print(json.dumps(doc, indent=1))
        return 0
    print(f"{char.name}: {len(rows)} measures (inter-ocular distance {char.frame.scale:.4g})")
    for m, v in rows:
        unit = (
            f"{v / char.frame.scale:8.3f} iod"
            if is_length(m.kind)
            else f"{math.degrees(v):8.2f} deg"
        )
        print(f"  {m.name:<28} {m.kind:<11} {' '.join(m.landmarks):<18} {v:12.5g} {unit}")
    for name, why in problems.items():
        print(f"  {name:<28} unavailable: {why}")
    return 0


COMMAND = Command(
    "measure", help="neutral measures of a landmarked model", add_arguments=add_arguments, run=run
)
