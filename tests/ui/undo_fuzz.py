"""Seeded random edit sequences: after undo-all and after redo-all, the document, the landmarks,
the proposals and the preview (blended shape and normals of every model) are what they were,
bit for bit.

Used by ``tests/ui/test_undo_fuzz.py`` (300 sequences in ``make test``) and
``benchmarks/undo_fuzz.py`` (1,000). Every sequence starts from the same project state: the
previous one was undone to it and the stack cleared. Before a sequence the preview gets random
weights (several expressions at once) and, now and then, a stored clone on the target: neither
is an edit, both must survive an undo/redo of every edit.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

import numpy as np

from app.core.errors import InputError
from app.io.meshes import read_mesh
from app.model.cloning import clone_expression
from app.model.landmarks import SurfacePoint
from app.ui import edits
from app.ui.document import Document, entry_from_mesh
from app.ui.preview import Preview


def fuzz_document(project) -> tuple[Document, Preview]:
    """A document and preview on ``project`` with its library recorded on the base, so the
    target's clones can be computed and stored."""
    from app.model.character import Character
    from app.model.cloning import record_library

    base = Character(project.base.mesh, project.base.landmarks, "base")
    project.library = record_library(project.library, base)[0]
    doc = Document(project)
    return doc, Preview(doc)


def snapshot(doc: Document, preview: Preview) -> dict:
    """What an edit may change and what the user sees, as plain values and arrays."""
    out: dict = {
        "library": doc.library.to_dict(),
        "targets": [id(t) for t in doc.project.targets],
        "current": doc.project.current_target,
        "base": id(doc.base),
        "weights": sorted(preview.weights.items()),
    }
    for k, e in enumerate(doc.entries()):
        lms = e.landmarks
        out[f"mesh{k}"] = id(e.mesh)
        out[f"codes{k}"] = list(lms)
        out[f"points{k}"] = lms.points() if len(lms) else np.zeros((0, 3))
        out[f"bary{k}"] = np.array([lms[c].barycentric for c in lms]).reshape(-1, 3)
        out[f"tri{k}"] = np.array([lms[c].triangle for c in lms])
        out[f"proposals{k}"] = sorted(
            (c, p.point.point.tobytes(), p.confidence, p.source) for c, p in e.proposals.items()
        )
        pts = np.empty_like(e.mesh.vertices)
        nrm = np.empty_like(e.mesh.vertices)
        preview.blend_into(e, pts, nrm)
        out[f"shape{k}"], out[f"normals{k}"] = pts, nrm
        out[f"source{k}"] = sorted((n, preview.source(e, n)) for n, _ in preview.active())
    return out


def differences(a: dict, b: dict) -> list[str]:
    """The keys where two snapshots differ (arrays compared exactly)."""
    if a.keys() != b.keys():
        return [f"keys {sorted(a.keys() ^ b.keys())}"]
    out = []
    for k in a:
        x, y = a[k], b[k]
        if isinstance(x, np.ndarray):
            if x.shape != y.shape or not np.array_equal(x, y):
                out.append(k)
        elif x != y:
            out.append(k)
    return out


@dataclass
class Fuzzer:
    """Random edits on one document, drawn from a seeded generator."""

    doc: Document
    preview: Preview
    rng: random.Random
    extra_mesh_path: object
    clones: int = 0

    # -- helpers ----------------------------------------------------------------------------
    def _entry(self):
        return self.rng.choice(self.doc.entries())

    def _surface_point(self, entry) -> SurfacePoint:
        mesh = entry.mesh
        t = self.rng.randrange(len(mesh.faces))
        w = np.array([self.rng.random() + 0.05 for _ in range(3)])
        w /= w.sum()
        point = w @ mesh.vertices[mesh.faces[t]]
        return SurfacePoint(point, t, w)

    def _expr(self) -> str | None:
        names = self.doc.library.expression_names()
        return self.rng.choice(names) if names else None

    # -- edits (each pushes at most one step) ------------------------------------------------
    def place(self):
        e = self._entry()
        code = self.rng.choice(list(self.doc.catalog.codes))
        self.doc.place_landmark(e, code, self._surface_point(e))

    def drag(self):
        e = self._entry()
        codes = list(e.landmarks)
        if not codes:
            return
        code = self.rng.choice(codes)
        drag = self.doc.begin_drag()
        for _ in range(self.rng.randint(1, 3)):
            self.doc.drag_landmark(e, code, self._surface_point(e), drag)

    def delete(self):
        e = self._entry()
        if len(e.landmarks):
            self.doc.delete_landmark(e, self.rng.choice(list(e.landmarks)))

    def mirror(self):
        try:
            self.doc.mirror_landmarks(self._entry(), self.rng.choice(["right", "left"]))
        except Exception:  # too few landmarks for a plane: not an edit
            pass

    def propose(self):
        e = self.doc.target or self.doc.base
        try:
            self.doc.propose_from_picks(e)
        except Exception:
            pass

    def review(self):
        e = self._entry()
        codes = list(e.proposals)
        if not codes:
            return
        picked = self.rng.sample(codes, self.rng.randint(1, min(3, len(codes))))
        if self.rng.random() < 0.5:
            self.doc.accept_proposals(e, picked)
        else:
            self.doc.reject_proposals(e, picked)

    def library(self):
        name = self._expr()
        op = self.rng.choice(["add", "duplicate", "rename", "delete", "move", "zone"])
        if name is None or op == "add":
            self.doc.add_expression()
        elif op == "duplicate":
            self.doc.duplicate_expression(name)
        elif op == "rename":
            new = edits.unique_name(self.doc.library.expression_names(), name + "_r")
            self.doc.rename_expression(name, new)
        elif op == "delete":
            self.doc.delete_expression(name)
        elif op == "move":
            self.doc.move_expression(name, self.rng.choice([-1, 1]))
        else:
            expr = self.doc.library.expression(name).to_dict()
            if not expr["zones"]:
                return
            zone = self.rng.choice(expr["zones"])
            zone["radius"]["factor"] = round(
                zone["radius"]["factor"] * self.rng.uniform(0.7, 1.3), 6
            )
            self.doc.edit_library(
                edits.replace_expression_dict(self.doc.library, name, expr), "zone"
            )

    def targets(self):
        targets = self.doc.project.targets
        if targets and self.rng.random() < 0.4:
            self.doc.remove_target(self.rng.randrange(len(targets)))
        else:
            mesh = read_mesh(self.extra_mesh_path)
            self.doc.add_target(entry_from_mesh(self.extra_mesh_path, mesh, name="extra"))

    def navigate(self):
        """Not an edit: show another target."""
        n = len(self.doc.project.targets)
        if n:
            self.doc.set_current_target(self.rng.randrange(n))

    EDITS = ("place", "place", "drag", "delete", "mirror", "propose", "review", "library",
             "library", "targets", "navigate")  # fmt: skip

    def step(self):
        getattr(self, self.rng.choice(self.EDITS))()

    def prepare(self):
        """The state before a sequence: random weights, sometimes a stored clone."""
        names = self.doc.library.expression_names()
        chosen = self.rng.sample(names, min(len(names), self.rng.randint(1, 4)))
        self.preview.set_weights({n: self.rng.choice([0.25, 0.5, 1.0, 0.8]) for n in chosen})
        target = self.doc.target
        if target is not None and chosen and self.rng.random() < 0.3:
            name = chosen[0]
            key = self.preview.clone_key(target, name)
            try:
                result = clone_expression(
                    self.doc.library.expression(name),
                    self.doc.library,
                    self.doc.character(target),
                )
            except InputError:
                return
            self.preview.store_clone(target, key, result)
            self.clones += 1


def run(doc: Document, preview: Preview, extra_mesh_path, sequences: int, seed: int = 17,
        max_steps: int = 14) -> tuple[list[str], int, int]:  # fmt: skip
    """Run ``sequences`` random sequences; ``(failures, steps pushed, clones stored)``.

    Each failure names the sequence, the phase (after undo-all or redo-all) and what differed.
    """
    fuzz = Fuzzer(doc, preview, random.Random(seed), extra_mesh_path)
    failures: list[str] = []
    pushed = 0
    for s in range(sequences):
        fuzz.prepare()
        doc.set_current_target(0)
        before = snapshot(doc, preview)
        for _ in range(fuzz.rng.randint(1, max_steps)):
            fuzz.step()
        doc.set_current_target(0)
        after = snapshot(doc, preview)
        n = doc.stack.count()
        pushed += n
        doc.stack.setIndex(0)
        doc.set_current_target(0)
        diff = differences(before, snapshot(doc, preview))
        if diff:
            failures.append(f"sequence {s} ({n} steps): after undo-all, {', '.join(diff)}")
        doc.stack.setIndex(n)
        doc.set_current_target(0)
        diff = differences(after, snapshot(doc, preview))
        if diff:
            failures.append(f"sequence {s} ({n} steps): after redo-all, {', '.join(diff)}")
        doc.stack.setIndex(0)
        doc.stack.clear()
    return failures, pushed, fuzz.clones
