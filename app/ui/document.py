"""The open project and the one undo stack: the controller between views and model.

Views and panels read the project from here and subscribe to its signals; they change it
only by calling the methods below, which push a command (:mod:`app.ui.undo`) on
:attr:`Document.stack`. The commands call back the ``apply_*`` mutators, which change
the model and emit the signals, so redo, undo and the first do all take the same path.

Landmark review: each entry holds its confirmed landmarks and the proposals awaiting the
artist (:attr:`app.model.project.ModelEntry.proposals`). Proposing (detection, picks) only
ever changes proposals; accepting, rejecting, placing or dragging a proposed landmark are
commands like any other edit. Whenever the confirmed set changes, the proposals that were
carried from picks are carried again from the new set (about 10 ms), in the same step.
What each review step does to the landmarks and proposals is decided by the model's
:class:`app.model.proposals.Review`; the document only names the step and pushes it.
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import QObject, Signal
from PySide6.QtGui import QUndoStack

from app.core.errors import InputError
from app.model.catalog import default_catalog
from app.model.character import Character
from app.model.landmarks import LandmarkSet, SurfacePoint
from app.model.library import Library
from app.model.project import ModelEntry, Project
from app.model.proposals import (
    MIN_PICKS,
    Proposal,
    Review,
    proposals_from_detection,
    propose_from_picks,
)
from app.ui import edits, undo


class Document(QObject):
    """A project being edited."""

    landmarks_changed = Signal(object, str)  # entry, code ("" for several)
    proposals_changed = Signal(object)  # entry
    library_changed = Signal(object)  # hint: {"expression": name, "measure": name, ...}
    models_changed = Signal()  # base replaced, targets added or removed
    current_target_changed = Signal()
    project_replaced = Signal()

    def __init__(self, project: Project, parent: QObject | None = None):
        super().__init__(parent)
        self.stack = QUndoStack(self)
        self.project = project
        self.catalog = default_catalog()
        self._versions: dict[int, int] = {}
        self._chars: dict[int, tuple[int, Character]] = {}
        self._drag = 0
        self._bundled_template: LandmarkSet | None = None
        self._propose_check: tuple | None = None
        #: ``f(old, new, hint) -> new``, run on every library edit before it is pushed, so a
        #: follow-up (e.g. "edit both sides") lands in the same undo step.
        self.edit_filters: list = []

    # -- reading ------------------------------------------------------------------------------
    @property
    def library(self) -> Library:
        return self.project.library

    @property
    def base(self) -> ModelEntry:
        return self.project.base

    @property
    def target(self) -> ModelEntry | None:
        t = self.project.targets
        return t[min(max(self.project.current_target, 0), len(t) - 1)] if t else None

    def entries(self) -> list[ModelEntry]:
        return [self.project.base, *self.project.targets]

    def version(self, entry: ModelEntry) -> int:
        """Incremented whenever the entry's landmarks change (a cache key)."""
        return self._versions.get(id(entry), 0)

    def character(self, entry: ModelEntry) -> Character:
        """A :class:`Character` snapshot of ``entry`` (cached until its landmarks change)."""
        v = self.version(entry)
        cached = self._chars.get(id(entry))
        if cached is not None and cached[0] == v and cached[1].mesh is entry.mesh:
            return cached[1]
        char = Character(entry.mesh, entry.landmarks.copy(), entry.name)
        if cached is not None and cached[1].mesh is entry.mesh:
            # what depends on the mesh alone survives a landmark edit
            for key in ("geodesics", "_edge_graph", "_boundary_loops"):
                if key in cached[1].__dict__:
                    char.__dict__[key] = cached[1].__dict__[key]
        self._chars[id(entry)] = (v, char)
        return char

    # -- replacing the whole project (not undoable: the stack starts afresh) ------------------
    def set_project(self, project: Project) -> None:
        self.stack.clear()
        self.project = project
        self._versions.clear()
        self._chars.clear()
        self._propose_check = None
        self.project_replaced.emit()
        self.stack.setClean()

    # -- mutators: called by the undo commands only (views call the operations below) --------
    def apply_review(self, entry: ModelEntry, landmarks: dict, proposals: dict | None) -> None:
        """Set landmarks (code -> point, ``None`` removes) and, unless ``None``, replace the
        entry's proposals; then tell the views once."""
        for code, sp in landmarks.items():
            if sp is None:
                if code in entry.landmarks:
                    entry.landmarks.remove(code)
            else:
                entry.landmarks.set(code, sp)
        changed_props = proposals is not None and proposals != entry.proposals
        if proposals is not None:
            entry.proposals = dict(proposals)
        if landmarks:
            self._versions[id(entry)] = self.version(entry) + 1
            self.landmarks_changed.emit(entry, next(iter(landmarks)) if len(landmarks) == 1 else "")
        if changed_props:
            self.proposals_changed.emit(entry)

    def apply_model(self, entry: ModelEntry, mesh, landmarks, proposals: dict, mesh_path) -> None:
        """Give ``entry`` another mesh with its landmarks (copied in) and proposals."""
        entry.mesh = mesh
        entry.mesh_path = Path(mesh_path)
        entry.landmarks = landmarks.copy()
        entry.proposals = dict(proposals)
        self._versions[id(entry)] = self.version(entry) + 1
        self._chars.pop(id(entry), None)
        self._propose_check = None
        self.models_changed.emit()
        self.landmarks_changed.emit(entry, "")
        self.proposals_changed.emit(entry)

    def apply_library(self, lib: Library, hint: dict) -> None:
        self.project.library = lib
        self.library_changed.emit(dict(hint))

    def apply_insert_target(self, index: int, entry: ModelEntry) -> None:
        self.project.targets.insert(index, entry)
        self.models_changed.emit()

    def apply_remove_target(self, index: int) -> None:
        del self.project.targets[index]
        n = len(self.project.targets)
        self.project.current_target = max(0, min(self.project.current_target, n - 1))
        self.models_changed.emit()

    def apply_base(self, entry: ModelEntry) -> None:
        self.project.base = entry
        self.models_changed.emit()

    def apply_current_target(self, index: int) -> None:
        self.project.current_target = max(0, min(index, max(len(self.project.targets) - 1, 0)))
        self.current_target_changed.emit()

    # -- controller operations ---------------------------------------------------------------
    def set_current_target(self, index: int) -> None:
        """Show another target (navigation, not an edit)."""
        if index != self.project.current_target:
            self.apply_current_target(index)

    def place_landmark(self, entry: ModelEntry, code: str, sp: SurfacePoint) -> None:
        """Place (or move) a landmark: it is confirmed there, its proposal (if any) goes."""
        text = ""
        if self.review(entry).is_proposed(code):
            text = f"Place {code} on {entry.name} (was proposed)"
        self.stack.push(
            undo.SetLandmark(
                self, entry, code, sp, text=text, proposals=self._proposals_after(entry, {code: sp})
            )
        )

    def begin_drag(self) -> int:
        self._drag += 1
        return self._drag

    def drag_landmark(self, entry: ModelEntry, code: str, sp: SurfacePoint, drag_id: int):
        """One move of a drag; all moves of one ``drag_id`` merge into one undo step.
        Dragging a proposed landmark confirms it where it is dropped."""
        review = self.review(entry)
        verb = "Confirm" if review.is_proposed(code) and not review.is_confirmed(code) else "Move"
        self.stack.push(
            undo.SetLandmark(
                self,
                entry,
                code,
                sp,
                text=f"{verb} {code} on {entry.name}",
                drag_id=drag_id,
                proposals=self._proposals_after(entry, {code: sp}),
            )
        )

    def delete_landmark(self, entry: ModelEntry, code: str) -> None:
        if code in entry.landmarks:
            self.stack.push(
                undo.SetLandmark(
                    self, entry, code, None, proposals=self._proposals_after(entry, {code: None})
                )
            )

    def mirror_plane(self, entry: ModelEntry):
        """The face's bilateral symmetry plane (:func:`app.model.proposals.mirror_plane`: from the
        landmark pairs and the midline, refined on the surface)."""
        from app.model.proposals import mirror_plane

        return mirror_plane(entry.mesh, entry.landmarks)

    def mirror_landmarks(self, entry: ModelEntry, from_side: str) -> int:
        """Copy every landmark of ``from_side`` ("right"/"left") onto its partner, reflected
        across the symmetry plane and snapped onto the surface (partners already placed are
        overwritten); one undo step. Returns the number of landmarks written."""
        from app.model.proposals import mirror_landmarks

        plane = self.mirror_plane(entry)
        proposals = mirror_landmarks(
            entry.mesh, entry.landmarks, plane, side=from_side, overwrite=True
        )
        if not proposals:
            return 0
        other = "left" if from_side == "right" else "right"
        changes = {code: prop.point for code, prop in proposals.items()}
        self.stack.push(
            undo.SetReview(
                self,
                entry,
                f"Mirror {from_side} landmarks to the {other} on {entry.name}",
                changes,
                self._proposals_after(entry, changes),
            )
        )
        return len(proposals)

    # -- landmark review (proposals) ---------------------------------------------------------
    def template_for(self, entry: ModelEntry):
        """The landmarked model proposals are carried from: the project's base for a target
        when it has at least as many landmarks as the bundled base face, else the bundled
        base face's (the template of ``python main.py landmarks``)."""
        if self._bundled_template is None:
            from app.model.proposals import bundled_template

            self._bundled_template = bundled_template()
            if self._bundled_template is None:
                raise InputError("the bundled base face's landmarks are missing")
        bundled = self._bundled_template
        base = self.project.base.landmarks
        if entry is not self.project.base and len(base) >= len(bundled):
            return base
        return bundled

    def propose_problem(self, entry: ModelEntry) -> str | None:
        """Why "propose from picks" cannot run on ``entry`` now (``None``: it can).

        It runs the same checks as the proposal itself (enough shared landmarks, not
        coplanar) on one code, about a millisecond; cached per landmark version."""
        template = self.template_for(entry)
        key = (
            id(entry),
            self.version(entry),
            len(entry.landmarks),
            id(template),
            self.version(self.project.base),
            id(entry.mesh),
        )
        if self._propose_check is not None and self._propose_check[0] == key:
            return self._propose_check[1]
        todo = [c for c in template if c not in entry.landmarks]
        if len(entry.landmarks) < MIN_PICKS:
            why = (
                f"confirm at least {MIN_PICKS} landmarks first (not all in one plane), "
                f"{len(entry.landmarks)} so far"
            )
        elif not todo:
            why = "every landmark of the template is confirmed"
        else:
            try:
                propose_from_picks(entry.mesh, entry.landmarks, template, codes=todo[:1])
                why = None
            except InputError as exc:
                why = str(exc)
        self._propose_check = (key, why)
        return why

    def review(self, entry: ModelEntry) -> Review:
        """The entry's confirmed landmarks and proposals, as the model's :class:`Review`."""
        return Review(entry.landmarks, entry.proposals)

    def _carried_again(self, entry: ModelEntry, review: Review) -> Review:
        """``review`` with its proposals carried from picks carried again from its confirmed
        landmarks (the template is only looked up when there are some)."""
        if not review.carried_codes():
            return review
        try:
            template = self.template_for(entry)
        except InputError:  # no template: keep them as they were
            return review
        return review.carried_again(entry.mesh, template)

    def _proposals_after(self, entry: ModelEntry, changes: dict) -> dict | None:
        """The entry's proposals once ``changes`` (code -> point or ``None``) are applied:
        confirmed codes lose their proposal, and proposals carried from picks are carried
        again from the new confirmed set. ``None`` when nothing would change."""
        if not entry.proposals:
            return None
        after = self._carried_again(entry, self.review(entry).with_landmarks(changes))
        return None if after.proposals == entry.proposals else after.proposals

    def propose_from_picks(self, entry: ModelEntry) -> int:
        """Propose every landmark not confirmed, carried from the template through the
        confirmed ones (replacing earlier proposals of those codes); one undo step.

        Raises
        ------
        InputError
            Fewer than 4 confirmed landmarks shared with the template, or coplanar ones.
        """
        props = propose_from_picks(entry.mesh, entry.landmarks, self.template_for(entry))
        return self.add_proposals(
            entry,
            props,
            f"Propose {len(props)} landmarks from {len(entry.landmarks)} on {entry.name}",
        )

    def add_detection(self, entry: ModelEntry, detection) -> int:
        """Add the proposals of a :class:`app.detect.pipeline.Detection` (none when it was
        not detected); returns how many were proposed."""
        props = proposals_from_detection(detection)
        return self.add_proposals(entry, props, f"Detect landmarks on {entry.name}")

    def add_proposals(self, entry: ModelEntry, proposals: dict[str, Proposal], text: str) -> int:
        """Add proposals, replacing earlier ones of the same codes, never over a confirmed
        landmark; one undo step (none when nothing changes). Returns how many were added."""
        review = self.review(entry)
        after = review.with_proposals(proposals)
        if after.proposals == entry.proposals:
            return 0
        self.stack.push(undo.SetReview(self, entry, text, None, after.proposals))
        return sum(not review.is_confirmed(c) for c in proposals)

    def accept_proposals(self, entry: ModelEntry, codes) -> int:
        """Confirm the given proposals where they are; one undo step."""
        review = self.review(entry)
        codes = [c for c in codes if review.is_proposed(c)]
        if not codes:
            return 0
        changes = {c: review.point(c) for c in codes}
        after = self._carried_again(entry, review.accept(changes))
        text = (
            f"Accept {codes[0]} on {entry.name}"
            if len(codes) == 1
            else f"Accept {len(codes)} proposed landmarks on {entry.name}"
        )
        self.stack.push(undo.SetReview(self, entry, text, changes, after.proposals))
        return len(codes)

    def accept_all(self, entry: ModelEntry) -> int:
        return self.accept_proposals(entry, list(entry.proposals))

    def reject_proposals(self, entry: ModelEntry, codes) -> int:
        """Drop the given proposals; one undo step."""
        review = self.review(entry)
        codes = [c for c in codes if review.is_proposed(c)]
        if not codes:
            return 0
        text = (
            f"Reject {codes[0]} on {entry.name}"
            if len(codes) == 1
            else f"Reject {len(codes)} proposed landmarks on {entry.name}"
        )
        self.stack.push(undo.SetReview(self, entry, text, None, review.reject(codes).proposals))
        return len(codes)

    def reject_all(self, entry: ModelEntry) -> int:
        return self.reject_proposals(entry, list(entry.proposals))

    def edit_library(
        self,
        new: Library,
        text: str,
        hint: dict | None = None,
        undo_hint: dict | None = None,
        merge_key: str | None = None,
    ) -> None:
        """Push a library change (``new`` must already be validated); the
        :attr:`edit_filters` may add to it first."""
        for f in self.edit_filters:
            new = f(self.project.library, new, hint or {})
        if new == self.project.library:
            return
        self.stack.push(undo.SetLibrary(self, new, text, hint, undo_hint, merge_key))

    def replace_model(self, entry: ModelEntry, mesh, landmarks, text: str, mesh_path=None) -> None:
        """Replace ``entry``'s mesh and landmarks as one undo step (its proposals are dropped:
        they were on the old surface); ``mesh_path`` is where the new mesh is saved."""
        self.stack.push(undo.ReplaceModel(self, entry, mesh, landmarks, text, mesh_path))

    def add_target(self, entry: ModelEntry) -> None:
        self.stack.push(undo.AddTarget(self, entry))

    def remove_target(self, index: int) -> None:
        self.stack.push(undo.RemoveTarget(self, index))

    def replace_base(self, entry: ModelEntry) -> None:
        self.stack.push(undo.ReplaceBase(self, entry))

    # -- library operations (each one command) -----------------------------------------------
    def add_expression(self) -> str:
        lib, name = edits.add_expression(self.library)
        self.edit_library(lib, f"New expression {name}", {"expression": name}, {})
        return name

    def add_expressions(self, exprs, text: str) -> dict[str, str]:
        """Append several expressions as one undo step (clashing names get a number, see
        :func:`app.ui.edits.add_expressions`); returns ``{name asked for: name given}``."""
        lib, given = edits.add_expressions(self.library, exprs)
        first = next(iter(given.values()))
        self.edit_library(lib, text, {"expression": first}, {})
        return given

    def duplicate_expression(self, name: str) -> str:
        lib, new = edits.duplicate_expression(self.library, name)
        self.edit_library(lib, f"Duplicate {name}", {"expression": new}, {"expression": name})
        return new

    def rename_expression(self, old: str, new: str) -> None:
        lib = edits.rename_expression(self.library, old, new)
        new = new.strip()
        self.edit_library(
            lib,
            f"Rename {old} to {new}",
            {"expression": new, "renamed": (old, new)},
            {"expression": old, "renamed": (new, old)},
        )

    def delete_expression(self, name: str) -> None:
        lib = edits.delete_expression(self.library, name)
        self.edit_library(lib, f"Delete expression {name}", {}, {"expression": name})

    def mirror_expression(self, name: str) -> str:
        """Add (or replace) the mirror image of ``name`` (Left -> Right, Right -> Left:
        :func:`app.model.mirror.mirror_expression`), with any partner measure it needs, as
        one undo step; returns the new expression's name."""
        from app.model.mirror import mirror_expression

        m = mirror_expression(self.library.expression(name), self.library)
        new = m.expression.name
        verb = "Replace" if new in self.library.expression_names() else "Add"
        self.edit_library(
            m.library(self.library),
            f"Mirror {name} ({verb.lower()} {new})",
            {"expression": new},
            {"expression": name},
        )
        return new

    def use_library(self, lib: Library, text: str) -> None:
        """Replace the whole library (e.g. by a bundled one) as one undo step."""
        first = lib.expressions[0].name if lib.expressions else None
        self.edit_library(lib, text, {"expression": first} if first else {}, {})

    def move_expression(self, name: str, delta: int) -> None:
        lib = edits.move_expression(self.library, name, delta)
        self.edit_library(lib, f"Move {name} {'up' if delta < 0 else 'down'}", {"expression": name})


def entry_from_mesh(
    mesh_path, mesh, landmarks: LandmarkSet | None = None, name: str | None = None
) -> ModelEntry:
    """A project entry for a mesh (with its landmarks if a landmark file sits beside it)."""
    from app.core.resources import landmarks_beside
    from app.model.landmarks import load_landmarks

    p = Path(mesh_path)
    if landmarks is None:
        lp = landmarks_beside(p)
        landmarks = load_landmarks(lp, mesh=mesh) if lp.exists() else LandmarkSet()
    return ModelEntry(name or p.stem, p, mesh, landmarks)


def default_project() -> Project:
    """The bundled default project: the base face, the default library, one target."""
    from app.core.resources import DEFAULT_BASE_MESH, DEFAULT_LIBRARY, default_target_meshes
    from app.io.meshes import read_mesh
    from app.model.library import load_library

    if not DEFAULT_BASE_MESH.exists():
        raise InputError(f"the bundled base face is missing: {DEFAULT_BASE_MESH}")
    base = entry_from_mesh(DEFAULT_BASE_MESH, read_mesh(DEFAULT_BASE_MESH), name="base")
    lib = load_library(DEFAULT_LIBRARY) if DEFAULT_LIBRARY.exists() else Library()
    targets = [entry_from_mesh(p, read_mesh(p)) for p in default_target_meshes()[:1]]
    return Project(base, targets, lib, None, 0)
