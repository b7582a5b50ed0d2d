"""Renaming a library's expressions with a name map (what a pipeline's rig calls each shape).

A name map is a JSON object ``{"old name": "new name", ...}``: ``clone --rename MAP.json``
writes the morph targets, the report and the OBJ files under the new names. A name the
library does not have, or two shapes given one name, is an error naming them; expressions the
map does not name keep theirs.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

from app.core.errors import DocumentError, InputError
from app.model.library import Library


def load_name_map(path) -> dict[str, str]:
    """Read a name map, checking it is an object of non-empty strings."""
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{p}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: cannot read it ({exc})") from None
    except json.JSONDecodeError as exc:
        raise DocumentError(str(p), "$", f"not JSON: {exc.msg} (line {exc.lineno})") from None
    if not isinstance(doc, dict):
        raise DocumentError(str(p), "$", 'expected an object {"old name": "new name", ...}')
    for k, v in doc.items():
        if not isinstance(v, str) or not v.strip():
            raise DocumentError(str(p), f"$[{json.dumps(k)}]", "expected a non-empty name")
    return dict(doc)


def rename_expressions(library: Library, mapping: dict[str, str], source: str = "name map"):
    """``library`` with its expressions renamed by ``mapping``."""
    known = set(library.expression_names())
    unknown = [k for k in mapping if k not in known]
    if unknown:
        raise InputError(
            f"{source}: the library has no expression named {', '.join(map(repr, unknown))}"
        )
    new = [mapping.get(e.name, e.name) for e in library.expressions]
    seen: dict[str, str] = {}
    for e, n in zip(library.expressions, new, strict=True):
        if n in seen:
            raise InputError(f"{source}: {seen[n]!r} and {e.name!r} would both be named {n!r}")
        seen[n] = e.name
    exprs = tuple(replace(e, name=n) for e, n in zip(library.expressions, new, strict=True))
    return replace(library, expressions=exprs)
