"""The expression library: measures, expressions with their rules and proportions.

A versioned JSON document that applies to any landmarked model: it never stores vertex ids.
Loading validates the structure (JSON schema) and every cross-reference (landmark codes against
the catalog, measure names) and reports the JSON path of the first fault; nothing is
half-loaded.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

from app.core.errors import DocumentError, InputError
from app.model.rules import Expression, MeasureDef
from app.model.schema import LIBRARY_FORMAT, LIBRARY_SCHEMA, LIBRARY_VERSION, read_json, validate

BUILTIN_MEASURES = ("iod",)  # inter-ocular distance |ex_l - ex_r|, the face frame's scale


@dataclass(frozen=True)
class Library:
    """Measures and expressions. Immutable: edits return a new library."""

    measures: tuple[MeasureDef, ...] = ()
    expressions: tuple[Expression, ...] = ()
    name: str = "library"
    base_name: str = ""
    base_neutral: dict = field(default_factory=dict)
    # Where the base's landmarks were, per code: the point in the base's face frame in iod
    # units (independent of the base's placement and scale); empty in older libraries.
    base_landmarks: dict = field(default_factory=dict)

    def measure(self, name: str) -> MeasureDef:
        for m in self.measures:
            if m.name == name:
                return m
        raise KeyError(name)

    def measure_names(self) -> list[str]:
        return [m.name for m in self.measures]

    def expression(self, name: str) -> Expression:
        for e in self.expressions:
            if e.name == name:
                return e
        known = ", ".join(e.name for e in self.expressions) or "none"
        raise InputError(f"no expression named {name!r} in the library (it has: {known})")

    def expression_names(self) -> list[str]:
        return [e.name for e in self.expressions]

    def with_expression(self, expr: Expression) -> Library:
        """Replace the expression of the same name, or append it."""
        exprs = list(self.expressions)
        for i, e in enumerate(exprs):
            if e.name == expr.name:
                exprs[i] = expr
                break
        else:
            exprs.append(expr)
        return replace(self, expressions=tuple(exprs))

    def landmarks_needed(self, expr: Expression | None = None) -> set[str]:
        """Landmarks a model needs for ``expr`` (or the whole library), frame included."""
        from app.model.character import FRAME_LANDMARKS

        needed = set(FRAME_LANDMARKS)
        exprs = [expr] if expr is not None else list(self.expressions)
        names = set()
        for e in exprs:
            needed |= e.landmarks_used()
            names |= set(e.reached) | set(e.held)
            for z in e.zones:
                names |= z.measures_used()
        for m in self.measures:
            if m.name in names:
                needed |= set(m.landmarks)
        return needed

    def to_dict(self) -> dict:
        d = {"format": LIBRARY_FORMAT, "version": LIBRARY_VERSION, "name": self.name}
        if self.base_name or self.base_neutral or self.base_landmarks:
            d["base"] = {"name": self.base_name, "neutral": dict(self.base_neutral)}
            if self.base_landmarks:
                d["base"]["landmarks"] = {
                    c: [float(v) for v in p] for c, p in self.base_landmarks.items()
                }
        d["measures"] = [m.to_dict() for m in self.measures]
        d["expressions"] = [e.to_dict() for e in self.expressions]
        return d


def _check_refs(doc: dict, source: str, catalog) -> None:
    """Cross-reference checks; raise with the JSON path of the first fault."""

    def need_code(code: str, path: str):
        if catalog is not None and code not in catalog:
            raise DocumentError(source, path, f"unknown landmark {code!r} (not in the catalog)")

    for code, point in doc.get("base", {}).get("landmarks", {}).items():
        p = f"$.base.landmarks.{code}"
        need_code(code, p)
        for j, v in enumerate(point):
            if not math.isfinite(v):
                raise DocumentError(source, f"{p}[{j}]", f"not a finite number: {v!r}")
    for name, v in doc.get("base", {}).get("neutral", {}).items():
        if not math.isfinite(v):
            raise DocumentError(source, f"$.base.neutral.{name}", f"not a finite number: {v!r}")

    names: dict[str, int] = {}
    for i, m in enumerate(doc["measures"]):
        p = f"$.measures[{i}]"
        if m["name"] in names or m["name"] in BUILTIN_MEASURES:
            raise DocumentError(source, p + ".name", f"duplicate measure name {m['name']!r}")
        names[m["name"]] = i
        md = MeasureDef.from_dict(m)
        if not md.arity_ok():
            from app.deform.measures import ARITY, NEEDS_AXIS

            axis = " and an axis" if md.kind in NEEDS_AXIS else " and no axis"
            raise DocumentError(
                source, p, f"a {md.kind} measure takes {ARITY[md.kind]} landmarks{axis}"
            )
        for j, code in enumerate(m["landmarks"]):
            need_code(code, f"{p}.landmarks[{j}]")

    def need_measure(name: str, path: str):
        if name not in names and name not in BUILTIN_MEASURES:
            raise DocumentError(source, path, f"no measure named {name!r} in $.measures")

    def check_point(ref: dict, path: str):
        if "landmark" in ref:
            need_code(ref["landmark"], path + ".landmark")
        else:
            for j, code in enumerate(ref["midpoint"]):
                need_code(code, f"{path}.midpoint[{j}]")
        if "offset_unit" in ref:
            need_measure(ref["offset_unit"], path + ".offset_unit")

    def once(seen: set, value: str, path: str, what: str):
        if value in seen:
            raise DocumentError(source, path, f"duplicate {what} {value!r}")
        seen.add(value)

    seen_expr: set[str] = set()
    for i, e in enumerate(doc["expressions"]):
        p = f"$.expressions[{i}]"
        once(seen_expr, e["name"], p + ".name", "expression name")
        ids: set[str] = set()
        for k, z in enumerate(e["zones"]):
            zp = f"{p}.zones[{k}]"
            once(ids, z["id"], zp + ".id", "zone id")
            check_point(z["centre"], zp + ".centre")
            need_measure(z["radius"].get("measure", "iod"), zp + ".radius.measure")
            mo = z["motion"]
            if mo["type"] == "line":
                need_measure(mo["amount"].get("measure", "iod"), zp + ".motion.amount.measure")
                dr = mo["direction"]
                for key in ("towards", "away_from"):
                    if key in dr:
                        need_code(dr[key], f"{zp}.motion.direction.{key}")
                if "frame" in dr and not any(dr["frame"]):
                    raise DocumentError(
                        source,
                        zp + ".motion.direction.frame",
                        "direction must not be the zero vector",
                    )
            else:
                check_point(mo["pivot"], zp + ".motion.pivot")
                if not any(mo["axis"]):
                    raise DocumentError(
                        source, zp + ".motion.axis", "arc axis must not be the zero vector"
                    )
            r = z.get("restriction")
            if r is not None:
                rp = zp + ".restriction"
                if r["type"] == "surface":
                    need_code(r["closer_to"], rp + ".closer_to")
                    need_code(r["than"], rp + ".than")
                else:
                    for j, code in enumerate(r["through"]):
                        need_code(code, f"{rp}.through[{j}]")
                if "within" in r:
                    need_measure(r["within"].get("measure", "iod"), rp + ".within.measure")
                if "centre" in r:
                    check_point(r["centre"], rp + ".centre")
        for name in e.get("proportions", {}):
            need_measure(name, f"{p}.proportions.{name}")
        for key in ("reached", "held"):
            for j, name in enumerate(e.get(key, [])):
                need_measure(name, f"{p}.{key}[{j}]")
                if name not in e.get("proportions", {}):
                    raise DocumentError(
                        source, f"{p}.{key}[{j}]", f"measure {name!r} has no recorded proportion"
                    )


def library_from_dict(doc, source: str = "library", catalog=None) -> Library:
    """Validate a library document and build it. ``catalog=None`` skips the code check."""
    validate(doc, LIBRARY_SCHEMA, source)
    _check_refs(doc, source, catalog)
    base = doc.get("base", {})
    return Library(
        measures=tuple(MeasureDef.from_dict(m) for m in doc["measures"]),
        expressions=tuple(Expression.from_dict(e) for e in doc["expressions"]),
        name=doc.get("name", "library"),
        base_name=base.get("name", ""),
        base_neutral={k: float(v) for k, v in base.get("neutral", {}).items()},
        base_landmarks={
            c: tuple(float(v) for v in p) for c, p in base.get("landmarks", {}).items()
        },
    )


def load_library(path, catalog="default") -> Library:
    """Load and validate a library file (see :func:`library_from_dict`)."""
    if catalog == "default":
        from app.model.catalog import default_catalog

        catalog = default_catalog()
    doc = read_json(path, "library")
    return library_from_dict(doc, str(path), catalog)


def library_to_json(lib: Library) -> str:
    return json.dumps(lib.to_dict(), indent=1) + "\n"


def save_library(path, lib: Library) -> None:
    """Write the library atomically."""
    from app.io.atomic import atomic_write_text

    atomic_write_text(Path(path), library_to_json(lib))
