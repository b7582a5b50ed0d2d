"""Per-vertex residuals of a capture: the fields, their transfer, and their files.

A capture may keep what its zones leave over (:class:`ResidualField`): not a rule, an optional
correction that is off unless asked for. Two kinds of file keep them, read and written by one
codec (:func:`residuals_to_bytes`, :func:`read_residuals`):

- ``<library>.residuals.npz`` beside a captured library (``capture --residual``): the fields
  by expression name, with the base's landmarks they were captured against
  (:class:`CaptureResiduals`, :func:`save_residuals`, :func:`load_residuals`);
- ``<project>.residuals.npz`` beside a project (an import in the application): the
  :class:`ResidualStore`, each residual with its own base landmarks.

Both kinds answer :meth:`Residuals.displacement`, the residual of an expression carried onto a
target, so the jobs that add residuals need not know which kind they were given.

Decisions of the project's store:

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

A capture's file stays keyed by name: it goes with a library written once, and the command
line names expressions.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple, Protocol

import numpy as np

from app.core.errors import InputError
from app.io import limits
from app.model.character import Character
from app.model.cloning import apply_expression
from app.model.library import Library
from app.model.rules import Expression

RESIDUAL_FORMAT = "expression-cloning/capture-residual"  # <library>.residuals.npz
STORE_FORMAT = "expression-cloning/kept-residuals"  # <project>.residuals.npz


@dataclass(frozen=True)
class ResidualField:
    """What the zones of one captured expression leave over, as a field on the base's face.

    NOT a rule: a per-vertex correction sampled on the base, kept beside the library (never in
    it) and carried onto another model through the landmarks: points and vectors are in the
    base's face frame, in inter-ocular distances; a target point is mapped into that space by a
    thin-plate spline from the target's landmarks to the base's (both in their own face frames,
    scaled by their own iod), and takes the inverse-distance mean of the nearest residual
    vectors, turned into the target's frame and scaled by its iod.

    Attributes
    ----------
    points : (K, 3) float
        Base vertices (face frame / iod) where the residual is not negligible.
    vectors : (K, 3) float
        The residual there (face frame / iod).
    """

    points: np.ndarray
    vectors: np.ndarray


def residual_field(
    base: Character, example: np.ndarray, fitted: np.ndarray, threshold: float = 2e-4
) -> ResidualField:
    """The residual ``example - fitted`` on the base vertices that move by more than
    ``threshold`` iod, in the base's face frame."""
    fr = base.frame
    r = (np.asarray(example, np.float64) - np.asarray(fitted, np.float64)) / fr.scale
    keep = np.linalg.norm(r, axis=1) > threshold
    pts = fr.to_frame(base.mesh.vertices[keep] - fr.origin) / fr.scale
    return ResidualField(pts, fr.to_frame(r[keep]))


def library_residuals(base: Character, library: Library, examples) -> CaptureResiduals:
    """The per-vertex residuals of a captured ``library`` against its ``examples`` (``[(name,
    vertices)]`` on the base): each example minus its expression's zones on the base, as
    ``capture --residual`` computes them; ``(base landmarks, fields)`` as
    :func:`load_residuals` returns them. Examples without an expression are skipped."""
    names = set(library.expression_names())
    fields = {
        n: residual_field(base, ex, apply_expression(library.expression(n), base, library))
        for n, ex in examples
        if n in names
    }
    return CaptureResiduals(landmarks_in_frame(base), fields)


def frame_landmarks(char: Character, codes) -> np.ndarray:
    """The landmarks ``codes`` of ``char`` in its face frame, in inter-ocular distances (the
    space residual fields live in), ``(k, 3)``."""
    fr = char.frame
    return fr.to_frame(np.array([char.point(c) for c in codes]) - fr.origin) / fr.scale


def _tps(src: np.ndarray, dst: np.ndarray):
    """The 3-D thin-plate (biharmonic, kernel ``r``) spline mapping ``src`` landmarks onto
    ``dst``, with its affine part (``scipy.interpolate.RBFInterpolator``)."""
    from scipy.interpolate import RBFInterpolator

    return RBFInterpolator(src, dst, kernel="linear", degree=1)


def transfer_residual(
    field: ResidualField,
    base_landmarks: dict,
    target: Character,
    neighbours: int = 4,
    reach: float = 0.03,
) -> np.ndarray:
    """The residual displacement ``(n, 3)`` for the target's vertices.

    ``base_landmarks`` maps codes to the base's landmarks in its face frame / iod (as stored
    with the field). Target vertices farther than ``reach`` iod (after the landmark mapping)
    from every residual point get none.
    """
    from scipy.spatial import cKDTree

    codes = [c for c in base_landmarks if target.has(c)]
    if len(codes) < 8:
        raise InputError(
            f"{target.name}: the residual needs at least 8 of the base's "
            "landmarks placed on the target"
        )
    src = frame_landmarks(target, codes)
    dst = np.array([base_landmarks[c] for c in codes])
    fr = target.frame
    q = fr.to_frame(target.mesh.vertices - fr.origin) / fr.scale
    mapped = _tps(src, dst)(q)
    out = np.zeros_like(q)
    if not len(field.points):
        return out
    dist, idx = cKDTree(field.points).query(mapped, k=min(neighbours, len(field.points)))
    dist = dist.reshape(len(q), -1)
    idx = idx.reshape(len(q), -1)
    w = 1.0 / np.maximum(dist, 1e-6)
    w[dist > reach] = 0.0
    tot = w.sum(1)
    ok = tot > 0
    vec = (field.vectors[idx] * w[..., None]).sum(1)
    out[ok] = vec[ok] / tot[ok, None]
    return fr.to_model(out) * fr.scale


def landmarks_in_frame(base: Character) -> dict[str, np.ndarray]:
    """The base's landmarks in its face frame, in inter-ocular distances (what a residual
    field's points are measured against): the library's base landmarks as arrays."""
    from app.model.cloning.record import base_landmarks

    return {c: np.asarray(p) for c, p in base_landmarks(base).items()}


def zones_key(expr: Expression) -> str:
    """What a kept residual is tied to: the expression's step count and zones (not its name)."""
    doc = json.dumps(
        {"steps": expr.steps, "zones": [z.to_dict() for z in expr.zones]}, sort_keys=True
    )
    return hashlib.sha256(doc.encode()).hexdigest()


@dataclass(frozen=True)
class KeptResidual:
    """One residual field with the base landmarks it was captured against."""

    field: ResidualField
    landmarks: dict  # code -> (3,) base landmark, face frame / iod, at capture time

    def displacement(self, target: Character) -> np.ndarray:
        """The residual carried onto ``target``'s vertices, ``(n, 3)``."""
        return transfer_residual(self.field, self.landmarks, target)


class Residuals(Protocol):
    """What the jobs need of either kind of residuals (:class:`ResidualStore`,
    :class:`CaptureResiduals`)."""

    def of(self, expr: Expression) -> KeptResidual | None: ...

    def names(self, library: Library) -> list[str]: ...

    def displacement(self, expr: Expression, target: Character) -> np.ndarray | None: ...


def residual_names(residuals: Residuals, library: Library) -> list[str]:
    """The expressions of ``library`` that have a residual in ``residuals`` (library order):
    what :meth:`Residuals.names` answers for either kind."""
    return [e.name for e in library.expressions if residuals.of(e) is not None]


def residual_displacement(
    residuals: Residuals, expr: Expression, target: Character
) -> np.ndarray | None:
    """The residual ``residuals`` keep for ``expr`` carried onto ``target``'s vertices ``(n,
    3)``, or None if they keep none: what :meth:`Residuals.displacement` answers for either
    kind."""
    kept = residuals.of(expr)
    return None if kept is None else kept.displacement(target)


class CaptureResiduals(NamedTuple):
    """A capture's residuals (``<library>.residuals.npz``): ``(landmarks, fields)``.

    ``landmarks`` maps codes to the base's landmarks (face frame / iod), shared by every
    field; ``fields`` maps expression names to their :class:`ResidualField`. A tuple, so that
    ``landmarks, fields = load_residuals(path)`` reads as it always did.
    """

    landmarks: dict
    fields: dict

    def of(self, expr: Expression) -> KeptResidual | None:
        f = self.fields.get(expr.name)
        return None if f is None else KeptResidual(f, self.landmarks)

    def names(self, library: Library) -> list[str]:
        """The library's expressions that have a residual (library order)."""
        return residual_names(self, library)

    def displacement(self, expr: Expression, target: Character) -> np.ndarray | None:
        """The residual of ``expr`` (by name) on ``target`` ``(n, 3)``, or None if it has none."""
        return residual_displacement(self, expr, target)

    def to_bytes(self) -> bytes:
        """The NPZ of every field (:func:`residuals_to_bytes`)."""
        return residuals_to_bytes(
            RESIDUAL_FORMAT, {n: KeptResidual(f, self.landmarks) for n, f in self.fields.items()}
        )


class ResidualStore:
    """The residuals of a project (``<project>.residuals.npz``), keyed by :func:`zones_key`."""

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
        return residual_names(self, library)

    def displacement(self, expr: Expression, target: Character) -> np.ndarray | None:
        """The residual of ``expr`` carried onto ``target`` ``(n, 3)``, or None if it has none."""
        return residual_displacement(self, expr, target)

    # -- files ----------------------------------------------------------------------------------
    def to_bytes(self, library: Library) -> bytes | None:
        """The NPZ of the residuals the library's expressions still have, or None if none."""
        keys = [
            k for k in dict.fromkeys(zones_key(e) for e in library.expressions) if k in self._items
        ]
        if not keys:
            return None
        return residuals_to_bytes(STORE_FORMAT, {k: self._items[k] for k in keys})

    @classmethod
    def load(cls, path) -> ResidualStore:
        """Read a store written by :meth:`to_bytes`; a bad file is an error naming it."""
        return read_residuals(path, STORE_FORMAT)


# -- the codec --------------------------------------------------------------------------------
# Both kinds are NPZ files (no pickle) with a "format" string and, per residual ``i``,
# ``points_i`` and ``vectors_i``. A capture's file names each residual (``name_i``, read until
# one is missing) and stores the landmarks once (``landmark_codes``, ``landmark_points``); a
# project's store has ``count`` residuals, each with its zones key (``key_i``) and its own
# landmarks (``codes_i``, ``landmarks_i``).

_WHAT = {RESIDUAL_FORMAT: "a capture residual file", STORE_FORMAT: "a residuals file of a project"}


def residuals_to_bytes(fmt: str, items: dict[str, KeptResidual]) -> bytes:
    """The NPZ of residuals in either layout.

    Parameters
    ----------
    fmt : {RESIDUAL_FORMAT, STORE_FORMAT}
        The kind of file: ``items`` are keyed by expression name (a capture's file, every item
        sharing its landmarks) or by :func:`zones_key` (a project's store).
    items : dict of str to KeptResidual
    """
    arrays: dict[str, np.ndarray] = {"format": np.array(fmt)}
    if fmt == RESIDUAL_FORMAT:
        lms = next(iter(items.values())).landmarks if items else {}  # shared by every item
        codes = list(lms)
        arrays["landmark_codes"] = np.array(codes)
        arrays["landmark_points"] = np.array([lms[c] for c in codes], dtype=np.float64).reshape(
            -1, 3
        )
        for i, (name, kept) in enumerate(items.items()):
            arrays[f"name_{i}"] = np.array(name)
            arrays[f"points_{i}"] = kept.field.points
            arrays[f"vectors_{i}"] = kept.field.vectors
    elif fmt == STORE_FORMAT:
        arrays["count"] = np.array(len(items))
        for i, (k, kept) in enumerate(items.items()):
            codes = list(kept.landmarks)
            arrays[f"key_{i}"] = np.array(k)
            arrays[f"points_{i}"] = np.asarray(kept.field.points, dtype=np.float64)
            arrays[f"vectors_{i}"] = np.asarray(kept.field.vectors, dtype=np.float64)
            arrays[f"codes_{i}"] = np.array(codes)
            arrays[f"landmarks_{i}"] = np.array(
                [kept.landmarks[c] for c in codes], dtype=np.float64
            ).reshape(-1, 3)
    else:
        raise ValueError(f"unknown residual format {fmt!r}")
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def read_residuals(path, fmt: str | None = None) -> CaptureResiduals | ResidualStore:
    """Read either kind of residual file (by its format), or only kind ``fmt`` if given.

    Returns a :class:`CaptureResiduals` for a capture's file, a :class:`ResidualStore` for a
    project's; a bad file is an :class:`~app.core.errors.InputError` naming it.
    """
    p = Path(path)
    try:
        _check_archive(p)
        with open(p, "rb") as handle, np.load(handle, allow_pickle=False) as z:
            found = str(z["format"]) if "format" in z else None
            if found not in _WHAT or (fmt is not None and found != fmt):
                raise InputError(f"{p}: not {_WHAT.get(fmt, 'a residuals file')}")

            def coords(key: str) -> np.ndarray:
                a = np.asarray(z[key], dtype=np.float64)
                problem = _coordinates_problem(a)
                if problem:
                    raise InputError(f"{p}: {key}: {problem}")
                return a

            def field(i):
                f = ResidualField(coords(f"points_{i}"), coords(f"vectors_{i}"))
                if f.points.shape != f.vectors.shape or f.points.ndim != 2:
                    raise InputError(f"{p}: residual {i}: points and vectors differ in shape")
                return f

            if found == RESIDUAL_FORMAT:
                lms = dict(
                    zip(
                        [str(c) for c in z["landmark_codes"]],
                        coords("landmark_points"),
                        strict=True,
                    )
                )
                fields = {}
                i = 0
                while f"name_{i}" in z:
                    fields[str(z[f"name_{i}"])] = field(i)
                    i += 1
                return CaptureResiduals(lms, fields)
            items = {}
            for i in range(int(z["count"])):
                lms = dict(
                    zip(
                        [str(c) for c in z[f"codes_{i}"]],
                        coords(f"landmarks_{i}"),
                        strict=True,
                    )
                )
                items[str(z[f"key_{i}"])] = KeptResidual(field(i), lms)
            return ResidualStore(items)
    except InputError:
        raise
    except FileNotFoundError:
        raise InputError(f"{p}: residuals file not found") from None
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
        raise InputError(f"{p}: cannot read the residuals: {exc}") from None


def _check_archive(p: Path) -> None:
    """Refuse what is not a regular file, and an archive whose members announce more than
    :data:`app.io.limits.MAX_DECOMPRESSED` bytes, before anything is inflated."""
    if p.exists() and not p.is_file():
        raise InputError(f"{p}: cannot read the residuals: not a regular file")
    if not zipfile.is_zipfile(p):
        return  # np.load says what it is not
    with zipfile.ZipFile(p) as archive:
        total = sum(info.file_size for info in archive.infolist())
    if total > limits.MAX_DECOMPRESSED:
        raise InputError(
            f"{p}: its arrays announce {total >> 20} MiB uncompressed, more than the limit of "
            f"{limits.MAX_DECOMPRESSED >> 20} MiB"
        )


def _coordinates_problem(a: np.ndarray) -> str | None:
    if not np.isfinite(a).all():
        return f"element {int(np.flatnonzero(~np.isfinite(a.reshape(-1)))[0])} is not finite"
    limit = limits.MAX_COORDINATE
    if a.size and np.abs(a).max() > limit:
        return f"a value of {np.abs(a).max():.3g} is beyond the limit of {limit:.0e}"
    return None


def save_residuals(path, base: Character, fields: dict[str, ResidualField]) -> None:
    """Write the residual fields of a captured library beside it (``.npz``, no pickle)."""
    from app.io.atomic import atomic_write_bytes

    atomic_write_bytes(Path(path), CaptureResiduals(landmarks_in_frame(base), fields).to_bytes())


def load_residuals(path) -> CaptureResiduals:
    """Read residual fields written by :func:`save_residuals`: ``(base landmarks, fields)``."""
    return read_residuals(path, RESIDUAL_FORMAT)
