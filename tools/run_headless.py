"""What ``make run`` does on a machine without a display: the main job on the bundled content.

The default library is cloned onto the bundled characters (one GLB per character with a
named morph target per expression, and ``clone_report.json`` with each expression's
verdict), and the contact sheet of every expression on the base and each character is
rendered off-screen. Everything goes into ``out/run/`` (``--out`` to change it); the last
lines say where. Usage: ``python tools/run_headless.py [--out DIR]``.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "run")
    args = ap.parse_args(argv)
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    from app.cli import main as cli

    out = args.out.resolve()
    morphs, sheet = out / "morphs", out / "expressions.png"
    print(
        "No display here, so instead of the window: the bundled library cloned onto the "
        "bundled characters, and its contact sheet.",
        flush=True,
    )
    status = cli(["clone", "--out", str(morphs), "-q"])
    if status:
        return status
    status = cli(["render", "--out", str(sheet), "--no-per-model", "-q"])
    if status:
        return status
    glbs = sorted(morphs.glob("*.glb"))
    print(f"Morph targets (GLB, one per character): {', '.join(str(g) for g in glbs)}")
    print(f"Clone report (verdict per expression):  {morphs / 'clone_report.json'}")
    print(f"Contact sheet:                          {sheet}")
    print("With a display, `make run` opens the application instead.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
