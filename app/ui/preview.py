"""What the viewports preview: the mix of expressions, baked per model.

For each shown model (the base and the current target) the expressions with a non-zero
weight are baked once into morph targets (:class:`app.ui.morphs.MorphMixer`): on the base
by applying their rules, on a target from its clone (the solved zones) when one has been
computed for the current rules and landmarks, otherwise by applying the rules as they are.
A bake is keyed on everything it depends on (landmarks version, the expression's and the
measures' documents), so an edit re-bakes only what it changed, and undo finds the old bake
again, bit for bit.
"""

from __future__ import annotations

import json
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from PySide6.QtCore import QObject, Signal

from app.core.errors import InputError
from app.model.cloning import CloneResult, apply_expression
from app.model.project import ModelEntry
from app.ui.document import Document
from app.ui.morphs import MorphMixer

BAKE_CACHE = 64  # bakes kept per model (LRU), enough to undo through a session of edits
ASYNC_BAKE_MIN = 40_000  # vertices from which a bake runs in a worker thread


def _plus_residual(verts: np.ndarray, store, expr, char) -> np.ndarray:
    """``verts`` with the kept residual of ``expr`` on ``char`` added (``store`` None: off)."""
    extra = None if store is None else store.displacement(expr, char)
    return verts if extra is None else verts + extra


class Preview(QObject):
    """The preview weights and the baked shapes of the base and the current target."""

    changed = Signal(object)  # entry whose displayed shape must be refreshed
    _bake_done = Signal(object)  # from the worker thread: (entry, name, key, future)
    _call_done = Signal(object)  # from the worker thread: (callback, future)
    weights_changed = Signal()
    clones_changed = Signal()

    def __init__(self, doc: Document, parent: QObject | None = None):
        super().__init__(parent)
        self.doc = doc
        self.weights: dict[str, float] = {}
        self.with_residuals = False  # add the project's kept residuals (not rules)
        self._mixers: dict[int, tuple[object, MorphMixer]] = {}
        self._bakes: dict[int, OrderedDict] = {}
        self._baked_key: dict[tuple[int, str], tuple] = {}
        self._clones: dict[tuple[int, str], tuple[tuple, CloneResult]] = {}
        self._landmark_keys: dict[int, tuple] = {}
        self.problems: dict[tuple[int, str], str] = {}
        self.async_min_vertices = ASYNC_BAKE_MIN
        self._pending: dict[tuple[int, str], tuple] = {}
        self._executor: ThreadPoolExecutor | None = None
        self._bake_done.connect(self._finish_bake)
        self._call_done.connect(self._finish_call)
        doc.landmarks_changed.connect(lambda entry, _code: self._invalidate(entry))
        doc.library_changed.connect(self._library_changed)
        doc.models_changed.connect(self._models_changed)
        doc.project_replaced.connect(self._reset)
        doc.current_target_changed.connect(lambda: self._invalidate(self.doc.target))

    # -- weights ------------------------------------------------------------------------------
    def set_weight(self, name: str, w: float) -> None:
        self.weights[name] = float(w)
        self.weights_changed.emit()
        self._refresh_all()

    def set_weights(self, weights: dict[str, float]) -> None:
        self.weights = {k: float(v) for k, v in weights.items()}
        self.weights_changed.emit()
        self._refresh_all()

    def set_with_residuals(self, on: bool) -> None:
        """Add (or stop adding) the per-vertex residuals the project keeps to the previews."""
        self.with_residuals = bool(on)
        self._refresh_all()

    def solo(self, name: str | None, w: float = 1.0) -> None:
        """Show only ``name`` (at ``w``), or nothing."""
        self.set_weights({name: w} if name else {})

    def active(self) -> list[tuple[str, float]]:
        names = set(self.doc.library.expression_names())
        return [(n, w) for n, w in self.weights.items() if w != 0.0 and n in names]

    # -- keys ---------------------------------------------------------------------------------
    def _landmarks_key(self, entry: ModelEntry) -> tuple:
        """The entry's mesh and landmarks as a value: equal again once an undo restores them
        (the document's version counter only ever grows), so undo finds the old bake and the
        old clone. Computed once per version."""
        version = self.doc.version(entry)
        got = self._landmark_keys.get(id(entry))
        if got is not None and got[0] == version and got[1] is entry.mesh:
            return got[2]
        points = tuple(
            (
                code,
                sp.point.tobytes(),
                sp.triangle,
                None if sp.barycentric is None else sp.barycentric.tobytes(),
            )
            for code, sp in entry.landmarks.items()
        )
        key = (entry.mesh, points)  # the mesh by identity (TriMesh compares so)
        self._landmark_keys[id(entry)] = (version, entry.mesh, key)
        return key

    def _key(self, entry: ModelEntry, name: str) -> tuple:
        lib = self.doc.library
        expr = lib.expression(name)
        measures = json.dumps([m.to_dict() for m in lib.measures], sort_keys=True)
        return (self._landmarks_key(entry), json.dumps(expr.to_dict(), sort_keys=True), measures)

    def clone_key(self, entry: ModelEntry, name: str) -> tuple:
        return self._key(entry, name)

    def clone_of(self, entry: ModelEntry, name: str) -> CloneResult | None:
        """The stored clone of ``name`` on ``entry`` if it is still current."""
        got = self._clones.get((id(entry), name))
        if got is None:
            return None
        try:
            return got[1] if got[0] == self._key(entry, name) else None
        except InputError:
            return None

    def store_clone(self, entry: ModelEntry, key: tuple, result: CloneResult) -> None:
        self._clones[(id(entry), result.expression)] = (key, result)
        self.clones_changed.emit()
        self._refresh(entry)

    # -- bakes --------------------------------------------------------------------------------
    def mixer(self, entry: ModelEntry) -> MorphMixer:
        got = self._mixers.get(id(entry))
        if got is None or got[0] is not entry.mesh:
            m = MorphMixer(entry.mesh.vertices, entry.mesh.faces)
            self._mixers[id(entry)] = (entry.mesh, m)
            self._bakes[id(entry)] = OrderedDict()
            return m
        return got[1]

    def expression_vertices(self, entry: ModelEntry, name: str) -> np.ndarray:
        """The full-intensity shape of ``name`` on ``entry`` (its clone on a target, if any)."""
        is_base = entry is self.doc.base
        clone = None if is_base else self.clone_of(entry, name)
        expr = self.doc.library.expression(name)
        char = self.doc.character(entry)
        verts = (
            clone.vertices if clone is not None else apply_expression(expr, char, self.doc.library)
        )
        return _plus_residual(verts, self._store(), expr, char)

    def _store(self):
        """The project's kept residuals when the preview adds them, else None."""
        return self.doc.project.residuals if self.with_residuals else None

    def _adds_residual(self, name: str) -> bool:
        return (
            self.with_residuals
            and self.doc.project.residuals.of(self.doc.library.expression(name)) is not None
        )

    def source(self, entry: ModelEntry, name: str) -> str:
        """How ``name`` is shown on ``entry``: "rules" or "clone", with " + residual" when a
        kept residual is added."""
        plus = " + residual" if self._adds_residual(name) else ""
        if entry is self.doc.base or self.clone_of(entry, name) is None:
            return "rules" + plus
        return "clone" + plus

    def ensure(self, entry: ModelEntry, names, wait: bool = False) -> None:
        """Bake ``names`` on ``entry`` where the bake is missing or stale.

        On a mesh of :attr:`async_min_vertices` or more (unless ``wait``), a bake that is not
        in the cache is computed in a worker thread: the preview keeps showing the previous
        bake meanwhile and :attr:`changed` is emitted when the new one is in.
        """
        mixer = self.mixer(entry)
        cache = self._bakes[id(entry)]
        for name in names:
            pkey = (id(entry), name)
            try:
                key = (*self._key(entry, name), self.source(entry, name))
            except InputError as exc:
                self.problems[pkey] = str(exc)
                mixer.forget(name)
                continue
            if self._baked_key.get(pkey) == key and name in mixer:
                continue
            if key in cache:
                cache.move_to_end(key)
                mixer.store(name, *cache[key])
                self.problems.pop(pkey, None)
                self._baked_key[pkey] = key
                continue
            if not wait and entry.mesh.n_vertices >= self.async_min_vertices:
                if self._pending.get(pkey) != key:
                    self._submit(entry, name, key)
                continue
            try:
                disp = mixer.displacements(self.expression_vertices(entry, name), name)
            except (InputError, ValueError) as exc:
                self._failed(entry, name, str(exc))
                continue
            self._put(entry, name, key, disp)

    def _put(self, entry: ModelEntry, name: str, key: tuple, disp) -> None:
        cache = self._bakes[id(entry)]
        cache[key] = disp
        while len(cache) > BAKE_CACHE:
            cache.popitem(last=False)
        self.mixer(entry).store(name, *disp)
        self.problems.pop((id(entry), name), None)
        self._baked_key[(id(entry), name)] = key

    def _failed(self, entry: ModelEntry, name: str, message: str) -> None:
        self.problems[(id(entry), name)] = message
        self.mixer(entry).forget(name)
        self._baked_key.pop((id(entry), name), None)

    # -- baking in a worker thread ------------------------------------------------------------
    def _submit(self, entry: ModelEntry, name: str, key: tuple) -> None:
        """Compute one bake off the GUI thread, from immutable inputs gathered here."""
        pkey = (id(entry), name)
        self._pending[pkey] = key
        mixer = self.mixer(entry)
        clone = None if entry is self.doc.base else self.clone_of(entry, name)
        lib = self.doc.library
        expr = lib.expression(name)
        char = self.doc.character(entry)

        store = self._store()

        def work():
            verts = clone.vertices if clone is not None else apply_expression(expr, char, lib)
            return mixer.displacements(_plus_residual(verts, store, expr, char), name)

        if self._executor is None:
            self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="bake")
        future = self._executor.submit(work)
        future.add_done_callback(lambda f: self._bake_done.emit((entry, name, key, f)))

    def _finish_bake(self, item) -> None:
        entry, name, key, future = item
        pkey = (id(entry), name)
        if self._pending.get(pkey) != key or future.cancelled():
            return  # superseded by a newer edit (or shut down)
        del self._pending[pkey]
        if not any(e is entry for e in self.doc.entries()):
            return
        exc = future.exception()
        if exc is None:
            self._put(entry, name, key, future.result())
        elif isinstance(exc, InputError | ValueError):
            self._failed(entry, name, str(exc))
        else:
            self._failed(entry, name, f"internal error ({type(exc).__name__}: {exc})")
        self.changed.emit(entry)

    def run_async(self, fn, done) -> None:
        """Run ``fn()`` in the bake worker; ``done(result_or_exception)`` on the GUI thread."""
        if self._executor is None:
            self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="bake")
        future = self._executor.submit(fn)
        future.add_done_callback(lambda f: self._call_done.emit((done, f)))

    def _finish_call(self, item) -> None:
        done, future = item
        if future.cancelled() or self._executor is None:
            return
        exc = future.exception()
        done(exc if exc is not None else future.result())

    def busy(self, entry: ModelEntry | None = None, name: str | None = None) -> bool:
        """Is a bake being computed (for ``entry`` / ``name``, or at all)?"""
        return any(
            (entry is None or k[0] == id(entry)) and (name is None or k[1] == name)
            for k in self._pending
        )

    def close(self) -> None:
        """Stop the bake worker (the window is closing)."""
        self._pending.clear()
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None

    def blend_into(self, entry: ModelEntry, points: np.ndarray, normals: np.ndarray):
        """Write the current mix for ``entry`` into the given buffers."""
        active = self.active()
        self.ensure(entry, [n for n, _ in active])
        return self.mixer(entry).blend(dict(active), out=points, normals_out=normals)

    def problem(self, entry: ModelEntry, name: str) -> str | None:
        return self.problems.get((id(entry), name))

    # -- invalidation -------------------------------------------------------------------------
    def _refresh(self, entry: ModelEntry | None) -> None:
        if entry is not None:
            self.changed.emit(entry)

    def _refresh_all(self) -> None:
        self._refresh(self.doc.base)
        self._refresh(self.doc.target)

    def _invalidate(self, entry: ModelEntry | None) -> None:
        self._refresh(entry)

    def _library_changed(self, _hint) -> None:
        names = set(self.doc.library.expression_names())
        renamed = _hint.get("renamed") if isinstance(_hint, dict) else None
        if renamed and renamed[0] in self.weights:
            # in place: the blend adds the weighted targets in this order, so an undone
            # rename must give the same order back (or the shape differs in the last bits)
            old, new = renamed
            self.weights = {
                (new if k == old else k): w for k, w in self.weights.items() if k != new
            }
        # weights of expressions that are gone are kept: undoing a delete brings them back
        for _, m in self._mixers.values():
            for n in m.names():
                if n not in names:
                    m.forget(n)
        self.weights_changed.emit()
        self._refresh_all()

    def _models_changed(self) -> None:
        live = {id(e) for e in self.doc.entries()}
        for k in [k for k in self._mixers if k not in live]:
            del self._mixers[k]
            self._bakes.pop(k, None)
        self._refresh_all()

    def _reset(self) -> None:
        self.weights.clear()
        self._mixers.clear()
        self._bakes.clear()
        self._baked_key.clear()
        self._pending.clear()
        self._clones.clear()
        self._landmark_keys.clear()
        self.problems.clear()
        self.weights_changed.emit()
        self.clones_changed.emit()
