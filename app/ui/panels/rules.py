"""The rule editor: the zones of the selected expression, as a table and a form.

Every field is committed when it loses focus or Enter is pressed, as one undoable edit. A
value is first run through the library validator at its place in the document; a bad one is
refused inline, with the JSON path and the reason, and the library stays as it was. The
preview re-bakes the expression after each accepted edit.
"""

from __future__ import annotations

import math
import re

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (
    QCheckBox,
    QComboBox,
    QCompleter,
    QFormLayout,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QScrollArea,
    QSplitter,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from app.core.errors import DocumentError, InputError
from app.ui import edits
from app.ui.document import Document
from app.ui.panels.widgets import button_row, error_label, read_only_table

ZONE_COLUMNS = ["Zone", "Centre", "Radius", "Motion", "Amount", "Falloff", "Restriction"]


class Refused(ValueError):
    """A field's text cannot be turned into a value; ``field`` names the field."""

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(message)


def _numbers(text: str, field: str, count: int | None = None) -> list[float]:
    parts = [p for p in re.split(r"[,\s;]+", text.strip()) if p]
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise Refused(
            field,
            f"{field}: {text.strip()!r} is not a number"
            + ("" if count in (None, 1) else f" list ({count} numbers)"),
        ) from None
    if count is not None and len(vals) != count:
        raise Refused(
            field, f"{field}: expected {count} number{'s' if count > 1 else ''}, got {len(vals)}"
        )
    for v in vals:
        if not math.isfinite(v):
            raise Refused(field, f"{field}: {v} is not a finite number")
    return vals


def _number(text: str, field: str) -> float:
    return _numbers(text, field, 1)[0]


def _codes(text: str) -> list[str]:
    return [p for p in re.split(r"[,\s;+]+", text.strip()) if p]


def _fmt_num(v: float) -> str:
    return f"{v:g}"


def _fmt_vec(v) -> str:
    return ", ".join(_fmt_num(x) for x in v)


def _point_text(ref: dict) -> str:
    return ref["landmark"] if "landmark" in ref else " + ".join(ref["midpoint"])


def _point_doc(text: str, offset: str, unit: str, field: str) -> dict:
    codes = _codes(text)
    if len(codes) == 1:
        d: dict = {"landmark": codes[0]}
    elif len(codes) == 2:
        d = {"midpoint": codes}
    else:
        raise Refused(field, f"{field}: give one landmark, or two for their midpoint")
    off = _numbers(offset, f"{field} offset", 3) if offset.strip() else [0.0, 0.0, 0.0]
    if any(off):
        d["offset"] = off
        d["offset_unit"] = unit.strip() or "iod"
    return d


class RuleEditor(QWidget):
    """Edit the zones of one expression."""

    zone_selected = Signal(int)
    edited = Signal(str)  # expression name, after an accepted edit

    def __init__(self, doc: Document, parent: QWidget | None = None):
        super().__init__(parent)
        self.doc = doc
        self.name = ""
        self._loading = False
        outer = QVBoxLayout(self)
        outer.setContentsMargins(4, 4, 4, 4)
        head = QHBoxLayout()
        self.title = QLabel("No expression selected")
        self.title.setStyleSheet("font-weight: bold;")
        head.addWidget(self.title, 1)
        head.addWidget(QLabel("Steps N:"))
        self.steps = QLineEdit()
        self.steps.setFixedWidth(60)
        self.steps.setToolTip("Number of steps of the zone motion (1 = the paper's one-shot)")
        head.addWidget(self.steps)
        outer.addLayout(head)

        split = QSplitter(Qt.Orientation.Horizontal)
        left = QWidget()
        ll = QVBoxLayout(left)
        ll.setContentsMargins(0, 0, 0, 0)
        self.table = read_only_table(ZONE_COLUMNS)
        self.table.currentCellChanged.connect(lambda r, *_: self._zone_changed(r))
        ll.addWidget(self.table, 1)
        row, (self.add_button, self.dup_button, self.remove_button) = button_row(
            ("Add zone", self.add_zone),
            ("Duplicate zone", self.duplicate_zone),
            ("Remove zone", self.remove_zone),
        )
        ll.addLayout(row)
        self.error = error_label()
        ll.addWidget(self.error)
        split.addWidget(left)

        form_host = QWidget()
        form = QFormLayout(form_host)
        form.setFieldGrowthPolicy(QFormLayout.FieldGrowthPolicy.AllNonFixedFieldsGrow)
        form.setContentsMargins(4, 0, 4, 0)
        form.setVerticalSpacing(3)
        self.fields: dict[str, QWidget] = {}
        codes = list(doc.catalog.codes)

        def line(key, label, tip, complete=None):
            w = QLineEdit()
            w.setToolTip(tip)
            if complete is not None:
                c = QCompleter(complete, w)
                c.setCaseSensitivity(Qt.CaseSensitivity.CaseInsensitive)
                w.setCompleter(c)
            w.editingFinished.connect(lambda k=key: self._commit(k))
            form.addRow(label, w)
            self.fields[key] = w
            return w

        def combo(key, label, items, tip):
            w = QComboBox()
            w.addItems(items)
            w.setToolTip(tip)
            w.activated.connect(lambda _i, k=key: self._commit(k))
            form.addRow(label, w)
            self.fields[key] = w
            return w

        self._measure_completer_targets = []
        line("id", "Zone id", "A name for the zone, unique in the expression")
        line("centre", "Centre", "A landmark, or two (a + b) for their midpoint", codes)
        line(
            "centre_offset",
            "Centre offset",
            "x, y, z in the face frame, in units of the offset unit (empty: none)",
        )
        self._measure_completer_targets.append(
            line("centre_unit", "Offset unit", "A measure name, or iod")
        )
        line("radius_factor", "Radius factor", "Radius = factor × measure (> 0)")
        self._measure_completer_targets.append(
            line("radius_measure", "Radius measure", "A measure name, or iod")
        )
        line(
            "shape",
            "Ellipsoid",
            "Semi-axes along the frame's x, y, z as multiples of the radius (empty: a sphere)",
        )
        combo(
            "falloff",
            "Falloff",
            ["linear", "smoothstep", "wendland"],
            "linear is the paper's (R - d) / R; the others are smooth at centre and rim",
        )
        combo("motion", "Motion", ["line", "arc"], "line: translate; arc: rotate about an axis")
        combo(
            "direction_kind",
            "Direction",
            ["frame", "towards", "away_from"],
            "A face-frame vector, or towards / away from a landmark",
        )
        line("direction", "Direction value", "x, y, z (frame) or a landmark code", codes)
        line("amount_factor", "Amount factor", "Distance moved = factor × measure")
        self._measure_completer_targets.append(
            line("amount_measure", "Amount measure", "A measure name, or iod")
        )
        solve = QCheckBox("The clone may tilt the direction")
        solve.toggled.connect(lambda _v: self._commit("solve_direction"))
        form.addRow("Solve direction", solve)
        self.fields["solve_direction"] = solve
        line("pivot", "Arc pivot", "A landmark, or two for their midpoint", codes)
        line("pivot_offset", "Pivot offset", "x, y, z in the face frame (units: offset unit)")
        line("axis", "Arc axis", "x, y, z in the face frame")
        line("angle", "Arc angle (°)", "Total rotation in degrees")
        combo(
            "restriction",
            "Restriction",
            ["none", "surface", "plane"],
            "surface: only points closer (over the surface) to the first landmark than to "
            "the second; plane: one side of the plane through three landmarks",
        )
        line(
            "restriction_landmarks",
            "Restriction landmarks",
            "surface: closer_to, than; plane: three landmarks",
            codes,
        )
        combo("keep", "Plane side kept", ["above", "below"], "For a plane restriction")
        line(
            "within",
            "Restriction within",
            "Limit the restriction to factor × iod around its landmarks (empty: everywhere)",
        )
        line(
            "ramp",
            "Restriction ramp",
            "Width of the smooth ramp where the restriction ends, as a fraction of 'within'",
        )
        self._form_host = form_host
        self._form = form
        scroll = QScrollArea()
        scroll.setWidgetResizable(True)
        scroll.setWidget(form_host)
        split.addWidget(scroll)
        split.setStretchFactor(0, 3)
        split.setStretchFactor(1, 2)
        outer.addWidget(split, 1)
        self.steps.editingFinished.connect(lambda: self._commit("steps"))
        self.warning = QLabel("")
        self.warning.setWordWrap(True)
        self.warning.setStyleSheet("color: #a05a00;")
        outer.addWidget(self.warning)

        doc.library_changed.connect(self._library_changed)
        doc.project_replaced.connect(lambda: self.set_expression(""))
        self._refresh_completers()
        self.set_expression("")

    # -- loading ------------------------------------------------------------------------------
    def _refresh_completers(self) -> None:
        names = ["iod", *self.doc.library.measure_names()]
        for w in self._measure_completer_targets:
            c = QCompleter(names, w)
            c.setCaseSensitivity(Qt.CaseSensitivity.CaseInsensitive)
            w.setCompleter(c)

    def expression(self):
        try:
            return self.doc.library.expression(self.name) if self.name else None
        except InputError:
            return None

    def current_zone(self) -> int:
        return self.table.currentRow()

    def set_expression(self, name: str, zone: int | None = None) -> None:
        self.name = name
        expr = self.expression()
        if expr is None:
            self.name = ""
        self.error.setText("")
        self._fill_table(zone)

    def _library_changed(self, hint: dict) -> None:
        self._refresh_completers()
        renamed = (hint or {}).get("renamed")
        if renamed and renamed[0] == self.name:
            self.name = renamed[1]
        if self.expression() is None:
            self.name = ""
        self._fill_table(hint.get("zone") if hint else None)

    def _fill_table(self, zone: int | None = None) -> None:
        expr = self.expression()
        keep = self.current_zone() if zone is None else zone
        self._loading = True
        self.table.setRowCount(0)
        enabled = expr is not None
        for w in (
            self.add_button,
            self.dup_button,
            self.remove_button,
            self.steps,
            self._form_host,
        ):
            w.setEnabled(enabled)
        if expr is None:
            self.title.setText("No expression selected: choose one in the library")
            self.steps.setText("")
            self._loading = False
            self._fill_form(None)
            return
        self.title.setText(f"Zones of “{expr.name}”")
        self.steps.setText(str(expr.steps))
        for z in expr.zones:
            d = z.to_dict()
            mo = d["motion"]
            if mo["type"] == "line":
                dr = mo["direction"]
                dtext = (
                    f"({_fmt_vec(dr['frame'])})"
                    if "frame" in dr
                    else f"towards {dr['towards']}"
                    if "towards" in dr
                    else f"away from {dr['away_from']}"
                )
                motion = f"line {dtext}"
                am = mo["amount"]
                amount = f"{_fmt_num(am['factor'])} × {am.get('measure', 'iod')}"
            else:
                motion = f"arc about {_point_text(mo['pivot'])}"
                amount = f"{_fmt_num(mo['angle_deg'])}°"
            r = d.get("restriction")
            rtext = (
                ""
                if r is None
                else (
                    f"surface {r['closer_to']}/{r['than']}"
                    if r["type"] == "surface"
                    else f"plane {','.join(r['through'])} {r['keep']}"
                )
            )
            cells = [
                z.id,
                _point_text(d["centre"]),
                f"{_fmt_num(z.radius.factor)} × {z.radius.measure}",
                motion,
                amount,
                z.falloff,
                rtext,
            ]
            i = self.table.rowCount()
            self.table.insertRow(i)
            for j, text in enumerate(cells):
                self.table.setItem(i, j, QTableWidgetItem(text))
        n = len(expr.zones)
        self._loading = False
        if n:
            self.table.setCurrentCell(min(max(keep, 0), n - 1), 0)
            self._fill_form(self.current_zone())
        else:
            self._fill_form(None)
        self.dup_button.setEnabled(bool(n))
        self.remove_button.setEnabled(bool(n))

    def _zone_changed(self, row: int) -> None:
        if self._loading:
            return
        self.error.setText("")
        self._fill_form(row)
        self.zone_selected.emit(row)

    def _set(self, key: str, value) -> None:
        w = self.fields[key]
        w.blockSignals(True)
        if isinstance(w, QLineEdit):
            w.setText(value)
            w.setStyleSheet("")
        elif isinstance(w, QComboBox):
            w.setCurrentText(value)
        else:
            w.setChecked(bool(value))
        w.blockSignals(False)

    def _fill_form(self, row: int | None) -> None:
        expr = self.expression()
        if expr is None or row is None or row < 0 or row >= len(expr.zones):
            for key, w in self.fields.items():
                self._set(
                    key,
                    ""
                    if isinstance(w, QLineEdit)
                    else (False if isinstance(w, QCheckBox) else w.itemText(0)),
                )
            self._form_host.setEnabled(False)
            return
        self._form_host.setEnabled(True)
        d = expr.zones[row].to_dict()
        c = d["centre"]
        self._set("id", d["id"])
        self._set("centre", _point_text(c))
        self._set("centre_offset", _fmt_vec(c["offset"]) if "offset" in c else "")
        self._set("centre_unit", c.get("offset_unit", "iod"))
        self._set("radius_factor", _fmt_num(d["radius"]["factor"]))
        self._set("radius_measure", d["radius"].get("measure", "iod"))
        self._set("shape", _fmt_vec(d["shape"]) if "shape" in d else "")
        self._set("falloff", d.get("falloff", "linear"))
        mo = d["motion"]
        self._set("motion", mo["type"])
        line = mo["type"] == "line"
        if line:
            dr = mo["direction"]
            kind = next(k for k in ("frame", "towards", "away_from") if k in dr)
            self._set("direction_kind", kind)
            self._set("direction", _fmt_vec(dr["frame"]) if kind == "frame" else dr[kind])
            self._set("amount_factor", _fmt_num(mo["amount"]["factor"]))
            self._set("amount_measure", mo["amount"].get("measure", "iod"))
            self._set("pivot", "")
            self._set("pivot_offset", "")
            self._set("axis", "")
            self._set("angle", "")
        else:
            self._set("direction_kind", "frame")
            self._set("direction", "")
            self._set("amount_factor", "")
            self._set("amount_measure", "")
            self._set("pivot", _point_text(mo["pivot"]))
            self._set(
                "pivot_offset", _fmt_vec(mo["pivot"]["offset"]) if "offset" in mo["pivot"] else ""
            )
            self._set("axis", _fmt_vec(mo["axis"]))
            self._set("angle", _fmt_num(mo["angle_deg"]))
        self._set("solve_direction", d.get("solve_direction", False))
        r = d.get("restriction")
        self._set("restriction", "none" if r is None else r["type"])
        if r is None:
            self._set("restriction_landmarks", "")
            self._set("within", "")
            self._set("ramp", "")
            self._set("keep", "above")
        else:
            lms = [r["closer_to"], r["than"]] if r["type"] == "surface" else r["through"]
            self._set("restriction_landmarks", ", ".join(lms))
            self._set("keep", r.get("keep", "above"))
            self._set("within", _fmt_num(r["within"]["factor"]) if "within" in r else "")
            self._set("ramp", _fmt_num(r.get("ramp", 0.5)) if "within" in r else "")
        for key in (
            "direction_kind",
            "direction",
            "amount_factor",
            "amount_measure",
            "solve_direction",
        ):
            self.fields[key].setEnabled(line)
        for key in ("pivot", "pivot_offset", "axis", "angle"):
            self.fields[key].setEnabled(not line)
        has_r = r is not None
        for key in ("restriction_landmarks", "within", "ramp"):
            self.fields[key].setEnabled(has_r)
        self.fields["keep"].setEnabled(has_r and r["type"] == "plane")

    # -- committing ---------------------------------------------------------------------------
    def _text(self, key: str) -> str:
        w = self.fields[key]
        return w.currentText() if isinstance(w, QComboBox) else w.text()

    def _zone_doc(self, old: dict) -> dict:
        """The zone document the form describes (``old`` supplies what a switch of motion or
        restriction type needs to start from)."""
        t = self._text
        d: dict = {"id": t("id").strip()}
        d["centre"] = _point_doc(t("centre"), t("centre_offset"), t("centre_unit"), "centre")
        d["radius"] = {
            "factor": _number(t("radius_factor"), "radius factor"),
            "measure": t("radius_measure").strip() or "iod",
        }
        if t("shape").strip():
            d["shape"] = _numbers(t("shape"), "ellipsoid", 3)
        d["falloff"] = t("falloff")
        if t("motion") == "line":
            if old["motion"]["type"] != "line":  # switched from arc: a sensible start
                d["motion"] = {
                    "type": "line",
                    "direction": {"frame": [0.0, 1.0, 0.0]},
                    "amount": {"factor": 0.1, "measure": "iod"},
                }
            else:
                kind = t("direction_kind")
                val = t("direction").strip()
                old_dir = old["motion"]["direction"]
                old_kind = next(k for k in ("frame", "towards", "away_from") if k in old_dir)
                if kind == "frame":
                    if old_kind != "frame":  # switched from a landmark: start straight up
                        val = "0, 1, 0"
                    direction = {"frame": _numbers(val or "0, 1, 0", "direction", 3)}
                else:
                    if old_kind != "frame" and (not val or re.match(r"^[-+0-9.eE,\s;]+$", val)):
                        val = old_dir[old_kind]  # towards <-> away from: same landmark
                    if not val or re.match(r"^[-+0-9.eE,\s;]+$", val):
                        raise Refused(
                            "direction",
                            f"direction: type the landmark to move "
                            f"{kind.replace('_', ' ')} in 'Direction value'",
                        )
                    direction = {kind: val}
                d["motion"] = {
                    "type": "line",
                    "direction": direction,
                    "amount": {
                        "factor": _number(t("amount_factor"), "amount factor"),
                        "measure": t("amount_measure").strip() or "iod",
                    },
                }
            if self.fields["solve_direction"].isChecked():
                d["solve_direction"] = True
        else:
            if old["motion"]["type"] != "arc":
                d["motion"] = {
                    "type": "arc",
                    "pivot": {"midpoint": ["t_r", "t_l"]},
                    "axis": [1.0, 0.0, 0.0],
                    "angle_deg": 10.0,
                }
            else:
                d["motion"] = {
                    "type": "arc",
                    "pivot": _point_doc(t("pivot"), t("pivot_offset"), t("centre_unit"), "pivot"),
                    "axis": _numbers(t("axis"), "arc axis", 3),
                    "angle_deg": _number(t("angle"), "arc angle"),
                }
        kind = t("restriction")
        if kind != "none":
            old_r = old.get("restriction")
            if old_r is None or old_r["type"] != kind:
                r = (
                    {
                        "type": "surface",
                        "closer_to": "li",
                        "than": "ls",
                        "within": {"factor": 1.0},
                        "ramp": 0.5,
                    }
                    if kind == "surface"
                    else {"type": "plane", "through": ["ch_r", "ch_l", "sto"], "keep": "above"}
                )
            else:
                lms = _codes(t("restriction_landmarks"))
                if kind == "surface":
                    if len(lms) != 2:
                        raise Refused(
                            "restriction_landmarks",
                            "restriction landmarks: a "
                            "surface restriction takes two landmarks (closer to, "
                            "than)",
                        )
                    r = {"type": "surface", "closer_to": lms[0], "than": lms[1]}
                else:
                    if len(lms) != 3:
                        raise Refused(
                            "restriction_landmarks",
                            "restriction landmarks: a plane takes three landmarks",
                        )
                    r = {"type": "plane", "through": lms, "keep": t("keep")}
                if t("within").strip():
                    r["within"] = {
                        "factor": _number(t("within"), "restriction within"),
                        "measure": old_r.get("within", {}).get("measure", "iod"),
                    }
                    r["ramp"] = _number(t("ramp"), "restriction ramp") if t("ramp").strip() else 0.5
                if "centre" in old_r:
                    r["centre"] = old_r["centre"]
            d["restriction"] = r
        return d

    _PATH_FIELDS = [
        (r"\.radius\.factor", "radius_factor"),
        (r"\.radius\.measure", "radius_measure"),
        (r"\.centre\.offset_unit", "centre_unit"),
        (r"\.centre", "centre"),
        (r"\.shape", "shape"),
        (r"\.amount\.factor", "amount_factor"),
        (r"\.amount\.measure", "amount_measure"),
        (r"\.direction", "direction"),
        (r"\.pivot", "pivot"),
        (r"\.axis", "axis"),
        (r"\.angle_deg", "angle"),
        (r"\.restriction\.within", "within"),
        (r"\.restriction\.ramp", "ramp"),
        (r"\.restriction", "restriction_landmarks"),
        (r"\.id", "id"),
        (r"\.steps", "steps"),
    ]

    def _refuse(self, key: str, message: str, committing: str = "") -> None:
        self.error.setText(f"Refused: {message}")
        w = (
            self.steps
            if "steps" in (key, committing)
            else self.fields.get(key) or self.fields.get(committing)
        )
        if isinstance(w, QLineEdit):
            w.setStyleSheet("background: #ffd6d6;")
            w.setToolTip(message)

    def _commit(self, key: str) -> bool:
        """Build the edited expression from the form and push it, or refuse it inline."""
        if self._loading:
            return False
        expr = self.expression()
        if expr is None:
            return False
        doc = expr.to_dict()
        row = self.current_zone()
        try:
            if key == "steps":
                s = self.steps.text().strip()
                if not re.fullmatch(r"[+-]?\d+", s):
                    raise Refused("steps", f"steps: {s!r} is not a whole number")
                doc["steps"] = int(s)
                what = "steps"
            else:
                if row < 0:
                    return False
                doc["zones"][row] = self._zone_doc(doc["zones"][row])
                what = key.replace("_", " ")
            new = edits.replace_expression_dict(self.doc.library, expr.name, doc)
        except Refused as exc:
            self._refuse(exc.field, str(exc), key)
            return False
        except DocumentError as exc:
            field = next((f for pat, f in self._PATH_FIELDS if re.search(pat, exc.path)), key)
            self._refuse(field, f"{exc.path}: {exc.problem}", key)
            return False
        except InputError as exc:
            self._refuse(key, str(exc), key)
            return False
        self.error.setText("")
        zone_id = doc["zones"][row]["id"] if row >= 0 and doc["zones"] else ""
        self.doc.edit_library(
            new,
            f"Edit {what} of {zone_id or 'expression'} in {expr.name}",
            {"expression": expr.name, "zone": row},
        )
        self._fill_form(self.current_zone())
        self.edited.emit(expr.name)
        return True

    def set_field(self, key: str, text: str) -> bool:
        """Type ``text`` into a field and commit it (what a user does; used by tests)."""
        w = self.steps if key == "steps" else self.fields[key]
        if isinstance(w, QComboBox):
            w.setCurrentText(text)
        elif isinstance(w, QCheckBox):
            w.blockSignals(True)
            w.setChecked(bool(text))
            w.blockSignals(False)
        else:
            w.setText(text)
        return self._commit(key)

    # -- zones --------------------------------------------------------------------------------
    def _edit_zones(self, zones: list, text: str, select: int) -> None:
        expr = self.expression()
        doc = expr.to_dict()
        doc["zones"] = zones
        try:
            new = edits.replace_expression_dict(self.doc.library, expr.name, doc)
        except InputError as exc:
            self._refuse("id", str(exc))
            return
        self.doc.edit_library(
            new,
            text,
            {"expression": expr.name, "zone": select},
            {"expression": expr.name, "zone": self.current_zone()},
        )
        self.edited.emit(expr.name)

    def add_zone(self) -> None:
        expr = self.expression()
        if expr is None:
            return
        zones = [z.to_dict() for z in expr.zones]
        ids = {z["id"] for z in zones}
        zone = edits.default_zone(edits.unique_name(ids, "zone")).to_dict()
        zones.append(zone)
        self._edit_zones(zones, f"Add zone {zone['id']} to {expr.name}", len(zones) - 1)

    def duplicate_zone(self) -> None:
        expr = self.expression()
        row = self.current_zone()
        if expr is None or row < 0:
            return
        zones = [z.to_dict() for z in expr.zones]
        z = dict(zones[row])
        z["id"] = edits.unique_name({q["id"] for q in zones}, f"{z['id']} copy")
        zones.insert(row + 1, z)
        self._edit_zones(zones, f"Duplicate zone {zones[row]['id']} in {expr.name}", row + 1)

    def remove_zone(self) -> None:
        expr = self.expression()
        row = self.current_zone()
        if expr is None or row < 0:
            return
        zones = [z.to_dict() for z in expr.zones]
        gone = zones.pop(row)
        self._edit_zones(zones, f"Remove zone {gone['id']} from {expr.name}", max(0, row - 1))
