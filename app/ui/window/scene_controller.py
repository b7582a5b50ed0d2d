"""What the two viewports draw, and when: the previewed shape and the overlays (landmark
markers, proposals, opening lines, zones, measures).

Redraws are coalesced: signals mark what is stale ("shape", "markers", "zones",
"measures") per view, and one zero-delay timer redraws it and renders each view once, so a
burst of slider moves or a macro of edits costs one frame. The geometry comes from
:mod:`app.ui.scene`; this module turns it into the viewport's glyphs.
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QObject, QTimer

from app.core.errors import InputError
from app.model.project import ModelEntry
from app.render.sheets import opening_lines
from app.ui import scene
from app.ui.viewport import MeasureGlyph, ModelView, ZoneGlyph
from app.ui.viewport.overlays import (
    SIDE_COLOURS,
    ZONE_COLOURS,
    ProposalGlyphs,
    confidence_colour,
)

MEASURE_COLOUR = (0.35, 0.35, 0.4)
MEASURE_SELECTED = (0.85, 0.0, 0.75)


class SceneController(QObject):
    """The redraws of ``win``'s viewports and what is selected for them (the expression whose
    zones are drawn, its selected zone, the selected measure)."""

    def __init__(self, win):
        super().__init__(win)
        self.win = win
        self.doc = win.doc
        self.preview = win.preview
        self.selected_expression = ""
        self.selected_zone = 0
        self.selected_measure = ""
        self._dirty: dict[int, set[str]] = {}
        self._openings: dict[int, tuple] = {}  # entry id -> (key, line cells)
        self._timer = QTimer(self)
        self._timer.setSingleShot(True)
        self._timer.setInterval(0)
        self._timer.timeout.connect(self._flush_refresh)

    # -- scheduling -----------------------------------------------------------------------
    def mark(self, views, *what: str) -> None:
        """Mark ``what`` stale on ``views``; it is redrawn when the event loop is next idle."""
        for v in views:
            self._dirty.setdefault(id(v), set()).update(what)
        self._timer.start()

    def schedule_refresh(self, entry) -> None:
        """The entry's previewed shape changed."""
        view = self.win.views.view_of(entry)
        if view is not None:
            self.mark([view], "shape", "markers", "measures")

    def schedule_overlays(
        self, zones: bool = True, measures: bool = True, markers: bool = False
    ) -> None:
        what = [
            w for w, on in (("zones", zones), ("measures", measures), ("markers", markers)) if on
        ]
        self.mark(self.win.views.all_views(), *what)

    def _flush_refresh(self) -> None:
        dirty, self._dirty = self._dirty, {}
        for view in self.win.views.all_views():
            what = dirty.get(id(view))
            entry = self.win.views.entry_of(view)
            if not what or entry is None or not view.has_mesh():
                continue
            if "shape" in what:
                self._blend(view, entry)
            if "markers" in what:
                self.refresh_markers(view, render=False)
            if "zones" in what:
                view.set_zones(self.zone_glyphs(entry))
            if "measures" in what:
                view.set_measures(self.measure_glyphs(entry, view))
            view.render()

    def flush(self) -> None:
        """Apply pending redraws now (tests, screenshots)."""
        self._timer.stop()
        self._flush_refresh()

    def stop(self) -> None:
        """No more redraws (at shutdown)."""
        self._timer.stop()

    def refresh_all(self) -> None:
        self.mark(self.win.views.all_views(), "shape", "markers", "zones", "measures")

    def refresh_overlays(self) -> None:
        self.schedule_overlays()

    # -- the shape ------------------------------------------------------------------------
    def _blend(self, view: ModelView, entry: ModelEntry) -> None:
        """Blend the preview mix into the view's own point and normal buffers."""
        pts, nrm = view.shape_buffers()
        if len(pts) != entry.mesh.n_vertices:
            return
        self.preview.blend_into(entry, pts, nrm)
        view.shape_modified()
        self._update_view_status(view, entry)

    def _update_view_status(self, view: ModelView, entry: ModelEntry) -> None:
        parts, problems = [], []
        for name, w in self.preview.active():
            p = self.preview.problem(entry, name)
            if p:
                problems.append(f"{name}: {p}")
                continue
            src = "" if entry is self.doc.base else f" ({self.preview.source(entry, name)})"
            if self.preview.busy(entry, name):
                src += " (updating…)"
            parts.append(f"{name} {round(w * 100)} %{src}")
        text = ", ".join(parts) if parts else "neutral"
        if problems:
            text += "  ⚠ " + problems[0]
        view.status.setText(text)
        view.status.setToolTip("\n".join([", ".join(parts) or "neutral", *problems]))

    # -- landmarks ------------------------------------------------------------------------
    def _landmark_frame(self, entry: ModelEntry, view: ModelView, lms=None):
        """Codes, displayed positions and normals of the entry's landmarks (or of ``lms``, a
        code -> SurfacePoint mapping on that mesh): they ride the preview."""
        verts, normals = view.shape_buffers()
        return scene.landmark_frame(
            entry.landmarks if lms is None else lms, entry.mesh.faces, verts, normals
        )

    def refresh_markers(self, view: ModelView | None = None, render: bool = True) -> None:
        views = [view] if view is not None else list(self.win.views.all_views())
        selected = self.win.landmarks.selected()
        labels = self.win.landmarks.labels.isChecked()
        for v in views:
            entry = self.win.views.entry_of(v)
            if entry is None or not v.has_mesh():
                continue
            codes, pts, nrm = self._landmark_frame(entry, v)
            if not self.win.act_markers.isChecked():
                codes, pts, nrm = [], np.zeros((0, 3)), np.zeros((0, 3))
            cols = np.array([SIDE_COLOURS[self.doc.catalog[c].side] for c in codes]).reshape(-1, 3)
            sel = selected  # on the other model too: where the landmark is there
            v.set_landmarks(
                codes,
                pts,
                cols,
                sel,
                codes if labels else None,
                nrm,
                self._proposal_glyphs(entry, v),
            )
            v.set_opening_lines(self._opening_lines(entry))
            if render:
                v.render()

    def _opening_lines(self, entry: ModelEntry) -> np.ndarray:
        """The margins of the entry's mouth and eye openings, found again only when the mesh
        or the landmarks that decide them (lips' and lids' triangles) change."""
        key = scene.opening_key(entry.mesh, entry.landmarks)
        cached = self._openings.get(id(entry))
        if cached is None or cached[0] != key:
            try:
                cells = opening_lines(self.doc.character(entry))
            except InputError:  # e.g. a frame landmark missing: no lines yet
                cells = np.zeros(0, dtype=np.int64)
            cached = self._openings[id(entry)] = (key, cells)
        return cached[1]

    def _proposal_glyphs(self, entry: ModelEntry, view: ModelView) -> ProposalGlyphs | None:
        """The entry's proposed landmarks as drawn (riding the preview like the others)."""
        props = entry.proposals
        if not props or not self.win.act_markers.isChecked():
            return None
        order = [c for c in self.doc.catalog.codes if c in props]
        codes, pts, nrm = self._landmark_frame(entry, view, {c: props[c].point for c in order})
        cols = np.array([confidence_colour(props[c].confidence) for c in codes]).reshape(-1, 3)
        return ProposalGlyphs(codes, pts, scene.unit_rows(nrm), cols)

    def landmarks_changed(self, entry, _code) -> None:
        view = self.win.views.view_of(entry)
        if view is not None:
            view.set_scale(self.win.views.frame_or_box(entry)[2])
            self.mark([view], "zones")

    # -- zones and measures ---------------------------------------------------------------
    def zone_glyphs(self, entry: ModelEntry) -> list[ZoneGlyph]:
        name = self.selected_expression
        if not name or not self.win.act_zones.isChecked():
            return []
        lib = self.doc.library
        try:
            expr = lib.expression(name)
            char = self.doc.character(entry)
            clone = None if entry is self.doc.base else self.preview.clone_of(entry, name)
            shapes = scene.zone_shapes(char, lib, expr, clone)
        except (InputError, ValueError, KeyError):
            return []
        return [
            ZoneGlyph(
                centre, shape, path, ZONE_COLOURS[k % len(ZONE_COLOURS)], k == self.selected_zone
            )
            for k, (centre, shape, path) in enumerate(shapes)
        ]

    def measure_glyphs(self, entry: ModelEntry, view: ModelView) -> list[MeasureGlyph]:
        show_all = self.win.act_measures.isChecked()
        codes, pts, _ = self._landmark_frame(entry, view)
        pos = dict(zip(codes, pts, strict=True))
        char = self.doc.character(entry)
        frame = scene.face_frame(char)
        out = []
        for m in self.doc.library.measures:
            selected = m.name == self.selected_measure
            if not (show_all or selected) or any(c not in pos for c in m.landmarks):
                continue
            lines = scene.measure_lines(
                m,
                pos,
                frame,
                lambda cs: scene.surface_line(
                    self.doc.character(entry), cs, view.displayed_vertices()
                ),
            )
            out.append(
                MeasureGlyph(lines, MEASURE_SELECTED if selected else MEASURE_COLOUR, selected)
            )
        return out

    # -- selection ------------------------------------------------------------------------
    def expression_selected(self, name: str) -> None:
        self.selected_expression = name
        self.selected_zone = 0
        self.win.rules.set_expression(name)
        self.win.measures.set_expression(name)
        self.refresh_overlays()

    def zone_selected(self, row: int) -> None:
        self.selected_zone = row
        self.schedule_overlays(measures=False)

    def rule_edited(self, name: str) -> None:
        """Editing an expression's rules previews it (at full weight if it was off)."""
        if self.preview.weights.get(name, 0.0) == 0.0:
            self.preview.set_weight(name, 1.0)

    def measure_selected(self, name: str) -> None:
        self.selected_measure = name
        self.schedule_overlays(zones=False)

    def labels_toggled(self, on: bool) -> None:
        """The Landmarks panel's labels box: the View menu's action follows it."""
        act = self.win.act_labels
        act.blockSignals(True)
        act.setChecked(on)
        act.blockSignals(False)
        self.schedule_overlays(zones=False, measures=False, markers=True)
