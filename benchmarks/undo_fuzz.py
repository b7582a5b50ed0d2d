"""1,000 seeded random undo/redo sequences (the test runs 300): document, landmarks, proposals
and preview compared exactly after undo-all and redo-all.

    xvfb-run -a .venv/bin/python benchmarks/undo_fuzz.py [--sequences 1000] [--seed 17]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sequences", type=int, default=1000)
    p.add_argument("--seed", type=int, default=17)
    args = p.parse_args()
    from PySide6.QtWidgets import QApplication

    app = QApplication.instance() or QApplication([])
    from tests.ui.conftest import DATA, make_project
    from tests.ui.undo_fuzz import fuzz_document, run

    with tempfile.TemporaryDirectory() as tmp:
        doc, preview = fuzz_document(make_project(Path(tmp) / "models"))
        start = time.perf_counter()
        failures, steps, clones = run(
            doc, preview, DATA / "mediapipe_canonical_face_model.obj", args.sequences, args.seed
        )
        seconds = time.perf_counter() - start
        preview.close()
    for line in failures:
        print(line)
    print(
        f"{args.sequences} sequences, {steps} steps, {clones} clones stored: "
        f"{len(failures)} differences after undo-all / redo-all ({seconds:.1f} s)"
    )
    del app
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
