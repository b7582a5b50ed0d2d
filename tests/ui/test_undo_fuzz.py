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


def test_undoing_a_rename_gives_the_same_blend_bit_for_bit(qapp, project):
    """The two differing sequences of the issue: a rename moved the renamed weight to the end
    of the mix, so after undo the targets were added in another order."""
    import numpy as np

    doc, preview = fuzz_document(project)
    preview.set_weights({"smile": 1.0, "brow_up_r": 0.5, "jaw_open": 0.25})
    base = doc.base
    before = [np.empty_like(base.mesh.vertices) for _ in range(2)]
    preview.blend_into(base, *before)
    doc.rename_expression("smile", "grin")
    assert list(preview.weights) == ["grin", "brow_up_r", "jaw_open"]
    doc.stack.undo()
    after = [np.empty_like(base.mesh.vertices) for _ in range(2)]
    preview.blend_into(base, *after)
    assert list(preview.weights) == ["smile", "brow_up_r", "jaw_open"]
    assert all(np.array_equal(a, b) for a, b in zip(before, after, strict=True))


def test_a_stored_clone_is_shown_again_after_undoing_a_landmark_edit(qapp, project):
    from app.model.cloning import clone_expression
    from app.model.landmarks import SurfacePoint

    doc, preview = fuzz_document(project)
    target = doc.target
    preview.set_weights({"smile": 1.0})
    key = preview.clone_key(target, "smile")
    char = doc.character(target)
    preview.store_clone(target, key, clone_expression(doc.library.expression("smile"),
                                                      doc.library, char))  # fmt: skip
    assert preview.source(target, "smile") == "clone"
    code = next(iter(target.landmarks))
    sp = target.landmarks[code]
    doc.place_landmark(target, code, SurfacePoint(sp.point + 1e-3, None, None))
    assert preview.source(target, "smile") == "rules"  # the clone is stale
    doc.stack.undo()
    assert preview.source(target, "smile") == "clone"  # and current again
