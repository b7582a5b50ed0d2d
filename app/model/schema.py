"""JSON schemas of the documents and a validator that names the JSON path of a fault.

Structure is checked here with ``jsonschema``; cross-references (landmark codes, measure
names) are checked by the loaders, which report the same way.
"""

from __future__ import annotations

import json
import math
import re
import stat
from pathlib import Path

import jsonschema

from app.core.errors import DocumentError
from app.io.limits import MAX_COORDINATE

_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")

LIBRARY_FORMAT = "expression-cloning/library"
LIBRARY_VERSION = 1
PROJECT_FORMAT = "expression-cloning/project"
PROJECT_VERSION = 1


def document_schema(fmt: str, version: int, properties: dict, required=()) -> dict:
    """The schema of a document of format ``fmt`` at exactly ``version``: an object with
    ``format``, ``version`` and ``properties``, nothing else, ``required`` among them."""
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "type": "object",
        "required": ["format", "version", *required],
        "additionalProperties": False,
        "properties": {"format": {"const": fmt}, "version": {"const": version}, **properties},
    }


_num = {"type": "number"}
_pos = {"type": "number", "exclusiveMinimum": 0}
_vec3 = {"type": "array", "items": _num, "minItems": 3, "maxItems": 3}
_code = {"type": "string", "minLength": 1}
_name = {"type": "string", "minLength": 1, "maxLength": 200}

_scaled_pos = {
    "type": "object",
    "additionalProperties": False,
    "required": ["factor"],
    "properties": {"factor": _pos, "measure": _name},
}
_scaled = {
    "type": "object",
    "additionalProperties": False,
    "required": ["factor"],
    "properties": {"factor": _num, "measure": _name},
}
_point_ref = {
    "type": "object",
    "additionalProperties": False,
    "oneOf": [{"required": ["landmark"]}, {"required": ["midpoint"]}],
    "properties": {
        "landmark": _code,
        "midpoint": {"type": "array", "items": _code, "minItems": 2, "maxItems": 2},
        "offset": _vec3,
        "offset_unit": _name,
    },
}
_direction = {
    "type": "object",
    "additionalProperties": False,
    "oneOf": [{"required": ["frame"]}, {"required": ["towards"]}, {"required": ["away_from"]}],
    "properties": {"frame": _vec3, "towards": _code, "away_from": _code},
}
_restriction = {
    "type": "object",
    "additionalProperties": False,
    "required": ["type"],
    "properties": {
        "type": {"enum": ["surface", "plane"]},
        "closer_to": _code,
        "than": _code,
        "through": {"type": "array", "items": _code, "minItems": 3, "maxItems": 3},
        "keep": {"enum": ["above", "below"]},
        "within": _scaled_pos,
        "ramp": {"type": "number", "minimum": 0},
        "centre": _point_ref,
        "softness": {"type": "number", "minimum": 0, "maximum": 1},
    },
    "allOf": [
        {
            "if": {"properties": {"type": {"const": "surface"}}},
            "then": {"required": ["closer_to", "than"]},
        },
        {
            "if": {"properties": {"type": {"const": "plane"}}},
            "then": {"required": ["through", "keep"]},
        },
    ],
}
_motion = {
    "type": "object",
    "required": ["type"],
    "oneOf": [
        {
            "additionalProperties": False,
            "required": ["type", "direction", "amount"],
            "properties": {"type": {"const": "line"}, "direction": _direction, "amount": _scaled},
        },
        {
            "additionalProperties": False,
            "required": ["type", "pivot", "axis", "angle_deg"],
            "properties": {
                "type": {"const": "arc"},
                "pivot": _point_ref,
                "axis": _vec3,
                "angle_deg": _num,
            },
        },
    ],
}
_zone = {
    "type": "object",
    "additionalProperties": False,
    "required": ["id", "centre", "radius", "motion"],
    "properties": {
        "id": _name,
        "centre": _point_ref,
        "radius": _scaled_pos,
        "shape": {"type": "array", "items": _pos, "minItems": 3, "maxItems": 3},
        "falloff": {"enum": ["linear", "smoothstep", "wendland"]},
        "motion": _motion,
        "restriction": _restriction,
        "solve_direction": {"type": "boolean"},
    },
}
_expression = {
    "type": "object",
    "additionalProperties": False,
    "required": ["name", "zones"],
    "properties": {
        "name": _name,
        "description": {"type": "string"},
        "steps": {"type": "integer", "minimum": 1, "maximum": 1000},
        "zones": {"type": "array", "items": _zone},
        "proportions": {"type": "object", "additionalProperties": _num},
        "reached": {"type": "array", "items": _name},
        "held": {"type": "array", "items": _name},
    },
}
_measure = {
    "type": "object",
    "additionalProperties": False,
    "required": ["name", "kind", "landmarks"],
    "properties": {
        "name": _name,
        "kind": {"enum": ["distance", "axial", "tangential", "axis_angle", "angle"]},
        "landmarks": {"type": "array", "items": _code, "minItems": 2, "maxItems": 3},
        "axis": {"enum": ["x", "y", "z"]},
        "description": {"type": "string"},
    },
}

LIBRARY_SCHEMA = {
    "type": "object",
    "additionalProperties": False,
    "required": ["format", "version", "measures", "expressions"],
    "properties": {
        "format": {"const": LIBRARY_FORMAT},
        "version": {"type": "integer", "minimum": 1, "maximum": LIBRARY_VERSION},
        "name": {"type": "string"},
        "base": {
            "type": "object",
            "properties": {
                "name": {"type": "string"},
                "neutral": {"type": "object", "additionalProperties": _num},
                "landmarks": {"type": "object", "additionalProperties": _vec3},
            },
        },
        "measures": {"type": "array", "items": _measure},
        "expressions": {"type": "array", "items": _expression},
    },
}


def _deepest(error: jsonschema.ValidationError) -> jsonschema.ValidationError:
    """For a oneOf/anyOf failure, the sub-error that got furthest into the document."""
    best = error
    for sub in error.context or ():
        cand = _deepest(sub)
        if len(cand.absolute_path) > len(best.absolute_path):
            best = cand
    return best


MAX_NUMBER = MAX_COORDINATE
"""Largest magnitude of any number in a document (the mesh coordinates' limit)."""
MAX_DEPTH = 64
"""Deepest nesting of objects and arrays in a document (the real ones nest about 8 deep)."""
MAX_DOCUMENT_BYTES = 256 << 20
"""Largest JSON document read: 256 MiB."""


def format_json_path(parts) -> str:
    """Write a location inside a JSON document as a JSON path.

    Parameters
    ----------
    parts : iterable of str or int
        Object keys and array indices from the root, e.g. ``["landmarks", 3, "code"]``.

    Returns
    -------
    str
        E.g. ``$.landmarks[3].code``, in the style of ``jsonschema``'s ``json_path`` so that
        semantic and structural errors read alike; keys that are not identifiers are quoted,
        ``$.landmarks["a b"]``.
    """
    out = "$"
    for part in parts:
        if isinstance(part, int):
            out += f"[{part}]"
        elif _IDENTIFIER.match(part):
            out += f".{part}"
        else:
            out += f"[{json.dumps(part)}]"
    return out


def number_problem(doc) -> tuple[str, str] | None:
    """``(JSON path, problem)`` of the first number of ``doc`` (in document order) that is not
    finite or beyond :data:`MAX_NUMBER`, or of nesting deeper than :data:`MAX_DEPTH`."""
    stack: list[tuple[tuple, object]] = [((), doc)]
    while stack:
        parts, value = stack.pop()
        if len(parts) > MAX_DEPTH:
            return format_json_path(parts[:MAX_DEPTH]), f"nested more than {MAX_DEPTH} levels deep"
        if isinstance(value, dict):
            stack.extend((parts + (k,), v) for k, v in reversed(list(value.items())))
        elif isinstance(value, list | tuple):
            stack.extend((parts + (i,), v) for i, v in reversed(list(enumerate(value))))
        elif isinstance(value, bool):
            continue
        elif isinstance(value, float | int):
            if isinstance(value, float) and not math.isfinite(value):
                return format_json_path(parts), f"{value} is not finite"
            if abs(value) > MAX_NUMBER:
                shown = f"{float(value):.3g}" if abs(value) < 1e308 else "a number beyond 1e308"
                return format_json_path(parts), f"{shown} is beyond the limit of {MAX_NUMBER:.0e}"
    return None


def validate(doc, schema: dict, source: str) -> None:
    """Raise :class:`DocumentError` naming the JSON path of the first fault in ``doc``.

    Every number must be finite and within :data:`MAX_NUMBER` (checked first, in document
    order): Python's reader accepts ``NaN`` and ``Infinity``, which JSON does not have.
    """
    bad = number_problem(doc)
    if bad is not None:
        raise DocumentError(source, *bad)
    validator = jsonschema.Draft202012Validator(schema)
    errors = sorted(validator.iter_errors(doc), key=lambda e: list(e.absolute_path))
    if not errors:
        return
    err = _deepest(jsonschema.exceptions.best_match(errors))
    message = err.message
    if len(message) > 200:
        message = message[:197] + "..."
    raise DocumentError(source, err.json_path, message)


def read_json(path, what: str = "document"):
    """Read a JSON file; a missing file or bad JSON is a one-line ``DocumentError``."""
    p = Path(path)
    try:
        info = p.stat()
        if not stat.S_ISREG(info.st_mode):
            kind = "a folder" if stat.S_ISDIR(info.st_mode) else "a device or pipe"
            raise DocumentError(str(p), "$", f"cannot read {what}: {kind}, not a file")
        if info.st_size > MAX_DOCUMENT_BYTES:
            raise DocumentError(
                str(p),
                "$",
                f"{what} of {info.st_size >> 20} MiB, more than the limit of "
                f"{MAX_DOCUMENT_BYTES >> 20} MiB",
            )
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DocumentError(str(p), "$", f"{what} file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DocumentError(str(p), "$", f"cannot read {what}: {exc}") from None
    try:
        return json.loads(text)
    except RecursionError:
        raise DocumentError(str(p), "$", "not readable JSON (nested too deeply)") from None
    except json.JSONDecodeError as exc:
        raise DocumentError(
            str(p), "$", f"not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})"
        ) from None
