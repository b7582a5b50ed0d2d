"""300 seeded random edit sequences: undo-all and redo-all restore the document, the landmarks
and the preview exactly (``tests/ui/undo_fuzz.py``; 1,000 in ``benchmarks/undo_fuzz.py``)."""

from __future__ import annotations

import os

from tests.ui.conftest import DATA
from tests.ui.undo_fuzz import fuzz_document, run

SEQUENCES = int(os.environ.get("UNDO_FUZZ_SEQUENCES", "300"))


def test_undo_all_and_redo_all_restore_everything(qapp, project):
    doc, preview = fuzz_document(project)
    failures, steps, clones = run(
        doc, preview, DATA / "mediapipe_canonical_face_model.obj", SEQUENCES
    )
    assert steps > 3 * SEQUENCES and clones > SEQUENCES // 10  # they did edit, and clone
    assert not failures, "\n".join(failures[:10])
