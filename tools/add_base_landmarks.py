"""Add the base's landmarks to a recorded library without recording it again.

    .venv/bin/python tools/add_base_landmarks.py LIBRARY --mesh BASE [--landmarks L] [--out OUT]

A library recorded before it carried ``base.landmarks`` places its zones on a target by the
rules alone (``app.model.cloning.placement``). Given the base it was recorded on, this writes
the base's landmarks into it (each in the base's face frame, iod units) and changes nothing
else: no zone is refitted, no proportion recorded again. The base is checked first: its
neutral measures must be the library's ``base.neutral`` (within 1e-6 relative), so landmarks
of another model are never written in.

The captured ICT library was given its base landmarks this way (the ICT generic face,
``benchmarks/data/ict/ict_generic.glb``, with ``resources/blendshapes/ict_generic.landmarks.json``);
re-capturing it would give the same (``docs/capture/make_evidence.py`` records them too).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.jobs import load_character  # noqa: E402
from app.model.cloning import NeutralValues, base_landmarks  # noqa: E402
from app.model.library import load_library, save_library  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("library", type=Path)
    ap.add_argument("--mesh", type=Path, required=True, help="the base it was recorded on")
    ap.add_argument("--landmarks", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=None, help="default: overwrite LIBRARY")
    args = ap.parse_args(argv)
    lib = load_library(args.library)
    base = load_character(args.mesh, args.landmarks, lib.base_name or None)
    values = NeutralValues(base, lib)
    worst = 0.0
    for name, stored in lib.base_neutral.items():
        worst = max(worst, abs(values[name] - stored) / max(abs(stored), 1e-12))
    if not lib.base_neutral or worst > 1e-6:
        print(
            f"{args.mesh}: not the base {args.library} was recorded on "
            f"(neutral measures differ by {worst:.2e} relative)",
            file=sys.stderr,
        )
        return 2
    out = args.out or args.library
    save_library(out, replace(lib, base_landmarks=base_landmarks(base)))
    print(
        f"{out}: {len(base.landmarks)} base landmarks added (neutral measures agree to {worst:.1e})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
