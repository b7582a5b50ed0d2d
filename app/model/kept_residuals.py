"""Per-vertex residuals a project keeps beside its rules (captured in the application).

A capture may keep what its zones leave over (:class:`app.model.capture.ResidualField`): not
a rule, an optional correction that is off unless asked for. The application keeps these in a
:class:`ResidualStore` owned by the project and saved beside its file as
``<project>.residuals.npz``.

Decisions:

- A residual belongs to the captured zones, not to a name: it is keyed by
  :func:`zones_key` (a hash of the expression's step count and zones). It applies to any
  expression with exactly those zones, so a rename or a duplicate keeps it, an undo that
  brings a deleted expression back finds it again, and a rule edit, after which the residual
  would no longer complete the zones to the example, stops it applying (the library panel
  says which expressions have one).
- Each residual keeps the base landmarks it was captured against (face frame / iod), so a
  later edit of the base's landmarks does not move it.
- The store only grows during a session (an import adds to it; nothing is lost while the undo
  stack can still reach it); a save writes the residuals that some expression of the library
  still has.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from app.core.errors import InputError
from app.model.capture import ResidualField, frame_landmarks, transfer_residual
from app.model.character import Character
from app.model.library import Library
from app.model.rules import Expression

STORE_FORMAT = "expression-cloning/kept-residuals"


def zones_key(expr: Expression) -> str:
    """What a residual is tied to: the expression's step count and zones (not its name)."""
    doc = json.dumps({"steps": expr.steps, "zones": [z.to_dict() for z in expr.zones]},
                     sort_keys=True)
    return hashlib.sha256(doc.encode()).hexdigest()


def landmarks_in_frame(base: Character) -> dict[str, np.ndarray]:
    """The base's landmarks in its face frame, in inter-ocular distances (what a residual
    field's points are measured against)."""
    codes = list(base.landmarks)
    return dict(zip(codes, frame_landmarks(base, codes), strict=True))


@dataclass(frozen=True)
class KeptResidual:
    field: ResidualField
    landmarks: dict  # code -> (3,) base landmark, face frame / iod, at capture time


class ResidualStore:
    """The residuals of a project, keyed by :func:`zones_key`."""

    def __init__(self, items: dict[str, KeptResidual] | None = None):
        self._items: dict[str, KeptResidual] = dict(items or {})

    def __len__(self) -> int:
        return len(self._items)

    def add(self, expr: Expression, field: ResidualField, landmarks: dict) -> None:
        self._items[zones_key(expr)] = KeptResidual(field, dict(landmarks))

    def of(self, expr: Expression) -> KeptResidual | None:
        return self._items.get(zones_key(expr))

    def names(self, library: Library) -> list[str]:
        """The library's expressions that have a residual (library order)."""
        return [e.name for e in library.expressions if zones_key(e) in self._items]

    def displacement(self, expr: Expression, target: Character) -> np.ndarray | None:
        """The residual of ``expr`` carried onto ``target`` ``(n, 3)``, or None if it has none."""
        kept = self.of(expr)
        if kept is None:
            return None
        return transfer_residual(kept.field, kept.landmarks, target)

    # -- files ----------------------------------------------------------------------------------
    def to_bytes(self, library: Library) -> bytes | None:
        """The NPZ of the residuals the library's expressions still have, or None if none."""
        keys = [k for k in dict.fromkeys(zones_key(e) for e in library.expressions)
                if k in self._items]
        if not keys:
            return None
        arrays: dict[str, np.ndarray] = {"format": np.array(STORE_FORMAT),
                                         "count": np.array(len(keys))}
        for i, k in enumerate(keys):
            kept = self._items[k]
            codes = list(kept.landmarks)
            arrays[f"key_{i}"] = np.array(k)
            arrays[f"points_{i}"] = np.asarray(kept.field.points, dtype=np.float64)
            arrays[f"vectors_{i}"] = np.asarray(kept.field.vectors, dtype=np.float64)
            arrays[f"codes_{i}"] = np.array(codes)
            arrays[f"landmarks_{i}"] = np.array([kept.landmarks[c] for c in codes],
                                                dtype=np.float64).reshape(-1, 3)
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        return buf.getvalue()

    @classmethod
    def load(cls, path) -> ResidualStore:
        """Read a store written by :meth:`to_bytes`; a bad file is an error naming it."""
        p = Path(path)
        try:
            with np.load(p, allow_pickle=False) as z:
                if "format" not in z or str(z["format"]) != STORE_FORMAT:
                    raise InputError(f"{p}: not a residuals file of a project")
                items = {}
                for i in range(int(z["count"])):
                    lms = dict(zip([str(c) for c in z[f"codes_{i}"]],
                                   np.asarray(z[f"landmarks_{i}"], dtype=np.float64),
                                   strict=True))
                    field = ResidualField(np.asarray(z[f"points_{i}"], dtype=np.float64),
                                          np.asarray(z[f"vectors_{i}"], dtype=np.float64))
                    if field.points.shape != field.vectors.shape or field.points.ndim != 2:
                        raise InputError(f"{p}: residual {i}: points and vectors differ in "
                                         "shape")
                    items[str(z[f"key_{i}"])] = KeptResidual(field, lms)
        except FileNotFoundError:
            raise InputError(f"{p}: residuals file not found") from None
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
            raise InputError(f"{p}: cannot read the residuals: {exc}") from None
        return cls(items)
