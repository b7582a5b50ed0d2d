"""Every undoable edit of the application, as a ``QUndoCommand``.

A command stores just the change: the old and the new value of what it edits (surface
points, libraries and model entries are immutable or replaced whole, so keeping references is
cheap and exact). ``redo()`` sets the new value and ``undo()`` the old one through the
document's ``apply_*`` mutators, so running ``redo()`` twice is harmless. Only
:class:`app.ui.document.Document` creates and pushes them.

Landmark commands may also carry the entry's proposals (old and new dicts): confirming a
landmark removes its proposal and refines the proposals carried from picks, in the same step.

Drags: successive moves of one landmark during one drag share a ``drag_id`` and merge into
one command; a drag that ends where it began makes the command obsolete (Qt then drops it).
Edits typed into one field of the rule or measure editor merge the same way while the field
keeps focus (``merge_key``).
"""

from __future__ import annotations

from PySide6.QtGui import QUndoCommand

from app.model.landmarks import SurfacePoint
from app.model.library import Library

LANDMARK_ID = 1001
LIBRARY_ID = 1002


def _same_point(a: SurfacePoint | None, b: SurfacePoint | None) -> bool:
    return (a is None and b is None) or (a is not None and b is not None and a == b)


class SetLandmark(QUndoCommand):
    """Place, move or remove one landmark of one model (``new=None`` removes it).

    ``proposals``, if given, replaces the entry's proposals in the same step (the old ones
    are kept for undo)."""

    def __init__(
        self,
        doc,
        entry,
        code: str,
        new: SurfacePoint | None,
        text: str = "",
        drag_id: int | None = None,
        proposals: dict | None = None,
    ):
        self.doc = doc
        self.entry = entry
        self.code = code
        self.old = entry.landmarks.get(code)
        self.new = new
        self.drag_id = drag_id
        self.old_proposals = None if proposals is None else dict(entry.proposals)
        self.new_proposals = None if proposals is None else dict(proposals)
        if not text:
            verb = "Delete" if new is None else ("Move" if self.old is not None else "Place")
            text = f"{verb} {code} on {entry.name}"
        super().__init__(text)

    def redo(self):
        self.doc.apply_review(self.entry, {self.code: self.new}, self.new_proposals)

    def undo(self):
        self.doc.apply_review(self.entry, {self.code: self.old}, self.old_proposals)

    def id(self) -> int:
        return LANDMARK_ID if self.drag_id is not None else -1

    def mergeWith(self, other) -> bool:
        if not (
            isinstance(other, SetLandmark)
            and other.drag_id == self.drag_id
            and other.entry is self.entry
            and other.code == self.code
        ):
            return False
        self.new = other.new
        if other.new_proposals is not None:
            if self.old_proposals is None:  # this drag's first moves left them alone
                self.old_proposals = other.old_proposals
            self.new_proposals = other.new_proposals
        self.setObsolete(
            _same_point(self.old, self.new) and self.old_proposals == self.new_proposals
        )
        return True


class SetReview(QUndoCommand):
    """Change several landmarks of one model and its proposals at once: accepting one or
    all proposals, rejecting them, adding detected or carried ones, mirroring a side.

    ``landmarks`` maps codes to their new point (``None`` removes); ``proposals`` is the
    entry's whole new proposal dict (``None`` leaves it alone)."""

    def __init__(
        self, doc, entry, text: str, landmarks: dict | None = None, proposals: dict | None = None
    ):
        super().__init__(text)
        self.doc = doc
        self.entry = entry
        self.new = dict(landmarks or {})
        self.old = {c: entry.landmarks.get(c) for c in self.new}
        self.new_proposals = None if proposals is None else dict(proposals)
        self.old_proposals = None if proposals is None else dict(entry.proposals)

    def redo(self):
        self.doc.apply_review(self.entry, self.new, self.new_proposals)

    def undo(self):
        self.doc.apply_review(self.entry, self.old, self.old_proposals)


class SetLibrary(QUndoCommand):
    """Replace the project's library (every library edit: expressions, zones, measures,
    recorded proportions). ``hint`` tells the panels what to select after redo / undo."""

    def __init__(
        self,
        doc,
        new: Library,
        text: str,
        hint: dict | None = None,
        undo_hint: dict | None = None,
        merge_key: str | None = None,
    ):
        super().__init__(text)
        self.doc = doc
        self.old = doc.project.library
        self.new = new
        self.hint = dict(hint or {})
        self.undo_hint = dict(undo_hint if undo_hint is not None else self.hint)
        self.merge_key = merge_key

    def redo(self):
        self.doc.apply_library(self.new, self.hint)

    def undo(self):
        self.doc.apply_library(self.old, self.undo_hint)

    def id(self) -> int:
        return LIBRARY_ID if self.merge_key else -1

    def mergeWith(self, other) -> bool:
        if not (isinstance(other, SetLibrary) and other.merge_key == self.merge_key):
            return False
        self.new = other.new
        self.hint = other.hint
        self.setObsolete(self.new == self.old)
        return True


class AddTarget(QUndoCommand):
    """Add a target model (an imported mesh) at ``index`` and make it current."""

    def __init__(self, doc, entry, index: int | None = None):
        super().__init__(f"Add target {entry.name}")
        self.doc = doc
        self.entry = entry
        self.index = len(doc.project.targets) if index is None else index
        self.old_current = doc.project.current_target

    def redo(self):
        self.doc.apply_insert_target(self.index, self.entry)
        self.doc.apply_current_target(self.index)

    def undo(self):
        self.doc.apply_remove_target(self.index)
        self.doc.apply_current_target(self.old_current)


class RemoveTarget(QUndoCommand):
    """Remove the target at ``index`` from the project."""

    def __init__(self, doc, index: int):
        self.doc = doc
        self.index = index
        self.entry = doc.project.targets[index]
        self.old_current = doc.project.current_target
        super().__init__(f"Remove target {self.entry.name}")

    def redo(self):
        self.doc.apply_remove_target(self.index)
        n = len(self.doc.project.targets)
        self.doc.apply_current_target(min(self.old_current, max(n - 1, 0)))

    def undo(self):
        self.doc.apply_insert_target(self.index, self.entry)
        self.doc.apply_current_target(self.old_current)


class ReplaceBase(QUndoCommand):
    """Make another model the base (an imported mesh)."""

    def __init__(self, doc, entry):
        super().__init__(f"Replace base with {entry.name}")
        self.doc = doc
        self.old = doc.project.base
        self.new = entry

    def redo(self):
        self.doc.apply_base(self.new)

    def undo(self):
        self.doc.apply_base(self.old)


class ReplaceModel(QUndoCommand):
    """Replace one model's mesh and landmarks together (cutting a closed character's eyes
    and mouth open): the old and new mesh, landmarks, proposals and mesh file are kept,
    so undo restores exactly what was there. The mesh and landmark values are never
    changed in place (a :class:`~app.core.mesh.TriMesh` is replaced whole, the landmark sets
    are copies)."""

    def __init__(self, doc, entry, mesh, landmarks, text: str, mesh_path=None):
        super().__init__(text)
        self.doc = doc
        self.entry = entry
        self.old = (entry.mesh, entry.landmarks.copy(), dict(entry.proposals), entry.mesh_path)
        self.new = (mesh, landmarks.copy(), {}, mesh_path or entry.mesh_path)

    def redo(self):
        self.doc.apply_model(self.entry, *self.new)

    def undo(self):
        self.doc.apply_model(self.entry, *self.old)
