"""Library edits as pure functions: ``Library -> Library`` (no Qt).

Each returns a new, validated library or raises :class:`~app.core.errors.InputError` (a
:class:`~app.core.errors.DocumentError` with the JSON path and reason when the result would not
validate), so the editors can refuse a bad value inline and never push a broken library.
"""

from __future__ import annotations

import json
from dataclasses import replace

from app.core.errors import InputError
from app.model.catalog import default_catalog
from app.model.library import Library, library_from_dict
from app.model.rules import Direction, Expression, MeasureDef, PointRef, Scaled, ZoneRule


def validated(lib: Library, catalog=None) -> Library:
    """Run ``lib`` through the library validator (JSON schema and cross-references)."""
    catalog = default_catalog() if catalog is None else catalog
    # allow_nan=False refuses NaN/inf with a clear message before the schema sees them
    try:
        doc = json.loads(json.dumps(lib.to_dict(), allow_nan=False))
    except ValueError:
        raise InputError("a value is not a finite number") from None
    return library_from_dict(doc, "library", catalog)


def unique_name(existing, stem: str) -> str:
    names = set(existing)
    if stem not in names:
        return stem
    k = 2
    while f"{stem} {k}" in names:
        k += 1
    return f"{stem} {k}"


def default_zone(zone_id: str = "zone") -> ZoneRule:
    """A zone a new expression starts with: the nose tip, lifted a little."""
    return ZoneRule(
        id=zone_id,
        centre=PointRef(("prn",)),
        radius=Scaled(0.5),
        motion="line",
        direction=Direction("frame", (0.0, 1.0, 0.0)),
        amount=Scaled(0.1),
        falloff="smoothstep",
    )


def _index(lib: Library, name: str) -> int:
    for i, e in enumerate(lib.expressions):
        if e.name == name:
            return i
    raise InputError(f"no expression named {name!r}")


def _with_expressions(lib: Library, exprs) -> Library:
    return validated(replace(lib, expressions=tuple(exprs)))


def add_expression(lib: Library, name: str | None = None) -> tuple[Library, str]:
    name = name or unique_name(lib.expression_names(), "expression")
    if name in lib.expression_names():
        raise InputError(f"an expression named {name!r} already exists")
    expr = Expression(name, (default_zone(),), steps=10)
    return _with_expressions(lib, [*lib.expressions, expr]), name


def add_expressions(lib: Library, exprs) -> tuple[Library, dict[str, str]]:
    """Append ``exprs`` after the library's expressions. One whose name the library already
    has gets the first number free in both (``smile`` -> ``smile 2``); the others keep
    theirs.

    Returns the new library and ``{name asked for: name given}`` for every expression, in
    order, so a caller can say which ones were renamed. Nothing is overwritten or dropped.
    """
    exprs = list(exprs)
    if not exprs:
        raise InputError("no expressions to add")
    names = [e.name for e in exprs]
    for n in names:
        if names.count(n) > 1:
            raise InputError(f"two expressions to add are named {n!r}")
    have = set(lib.expression_names())
    taken = have | set(names)
    given: dict[str, str] = {}
    out = []
    for e in exprs:
        name = e.name
        if name in have:
            name = unique_name(taken, name)
            taken.add(name)
        given[e.name] = name
        out.append(e if name == e.name else replace(e, name=name))
    return _with_expressions(lib, [*lib.expressions, *out]), given


def duplicate_expression(lib: Library, name: str) -> tuple[Library, str]:
    i = _index(lib, name)
    new = unique_name(lib.expression_names(), f"{name} copy")
    exprs = list(lib.expressions)
    exprs.insert(i + 1, replace(exprs[i], name=new))
    return _with_expressions(lib, exprs), new


def rename_expression(lib: Library, old: str, new: str) -> Library:
    new = new.strip()
    if not new:
        raise InputError("an expression name must not be empty")
    if new != old and new in lib.expression_names():
        raise InputError(f"an expression named {new!r} already exists")
    i = _index(lib, old)
    exprs = list(lib.expressions)
    exprs[i] = replace(exprs[i], name=new)
    return _with_expressions(lib, exprs)


def delete_expression(lib: Library, name: str) -> Library:
    i = _index(lib, name)
    exprs = list(lib.expressions)
    del exprs[i]
    return _with_expressions(lib, exprs)


def move_expression(lib: Library, name: str, delta: int) -> Library:
    i = _index(lib, name)
    j = max(0, min(len(lib.expressions) - 1, i + delta))
    exprs = list(lib.expressions)
    exprs.insert(j, exprs.pop(i))
    return _with_expressions(lib, exprs)


def replace_expression(lib: Library, name: str, expr: Expression) -> Library:
    """Put ``expr`` where expression ``name`` is (its name may differ)."""
    i = _index(lib, name)
    if expr.name != name and expr.name in lib.expression_names():
        raise InputError(f"an expression named {expr.name!r} already exists")
    exprs = list(lib.expressions)
    exprs[i] = expr
    return _with_expressions(lib, exprs)


def replace_expression_dict(lib: Library, name: str, expr_doc: dict) -> Library:
    """Like :func:`replace_expression`, from an edited expression document, validating it
    at its place in the library so errors name ``$.expressions[i]...``."""
    i = _index(lib, name)
    doc = lib.to_dict()
    doc["expressions"][i] = expr_doc
    try:
        doc = json.loads(json.dumps(doc, allow_nan=False))
    except ValueError:
        raise InputError("a value is not a finite number") from None
    return library_from_dict(doc, "library", default_catalog())


# --- measures -------------------------------------------------------------------------------


def add_measure(lib: Library, measure: MeasureDef) -> Library:
    if measure.name in lib.measure_names() or measure.name == "iod":
        raise InputError(f"a measure named {measure.name!r} already exists")
    return validated(replace(lib, measures=(*lib.measures, measure)))


def _rename_refs(doc, old: str, new: str):
    """Rename measure ``old`` to ``new`` wherever an expression refers to it."""
    if isinstance(doc, dict):
        out = {}
        for k, v in doc.items():
            if k in ("measure", "offset_unit") and v == old:
                out[k] = new
            elif k == "proportions" and isinstance(v, dict):
                out[k] = {(new if m == old else m): p for m, p in v.items()}
            elif k in ("reached", "held") and isinstance(v, list):
                out[k] = [new if m == old else m for m in v]
            else:
                out[k] = _rename_refs(v, old, new)
        return out
    if isinstance(doc, list):
        return [_rename_refs(v, old, new) for v in doc]
    return doc


def replace_measure(lib: Library, old_name: str, measure: MeasureDef) -> Library:
    """Change measure ``old_name`` (a rename follows into every rule that uses it)."""
    names = lib.measure_names()
    if old_name not in names:
        raise InputError(f"no measure named {old_name!r}")
    if measure.name != old_name and (measure.name in names or measure.name == "iod"):
        raise InputError(f"a measure named {measure.name!r} already exists")
    doc = lib.to_dict()
    i = names.index(old_name)
    doc["measures"][i] = measure.to_dict()
    if measure.name != old_name:
        doc["expressions"] = _rename_refs(doc["expressions"], old_name, measure.name)
        doc.get("base", {}).get("neutral", {}).pop(old_name, None)
    return library_from_dict(json.loads(json.dumps(doc)), "library", default_catalog())


def delete_measure(lib: Library, name: str) -> Library:
    """Remove a measure; refused (with the rule that needs it) while a rule uses it."""
    doc = lib.to_dict()
    doc["measures"] = [m for m in doc["measures"] if m["name"] != name]
    for e in doc["expressions"]:
        for key in ("proportions",):
            e.get(key, {}).pop(name, None)
        for key in ("reached", "held"):
            if key in e:
                e[key] = [m for m in e[key] if m != name]
    doc.get("base", {}).get("neutral", {}).pop(name, None)
    return library_from_dict(doc, "library", default_catalog())
