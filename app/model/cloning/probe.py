"""Measuring a character: its neutral measure values (:class:`NeutralValues`) and a batched
probe of the measures over warped landmark sets (:class:`Probe`)."""

from __future__ import annotations

import numpy as np

from app.core.errors import InputError
from app.model.character import Character, measure_value
from app.model.library import Library
from app.model.rules import MeasureDef


class NeutralValues(dict):
    """Neutral measure values of a character, computed on first use.

    ``"iod"`` is the inter-ocular distance (the face frame's scale).
    """

    def __init__(self, char: Character, library: Library):
        super().__init__()
        self.char = char
        self.library = library

    def __missing__(self, name: str) -> float:
        if name == "iod":
            value = self.char.frame.scale
        else:
            try:
                m = self.library.measure(name)
            except KeyError:
                raise InputError(f"no measure named {name!r} in the library") from None
            probe = Probe(self.char, [m])
            value = probe.values(probe.points)[name]
        self[name] = value
        return value


class Probe:
    """The points a set of measures is taken on: their landmarks and surface polylines.

    Warping ``probe.points`` and calling :meth:`values` gives the measures of the warped
    model: the operator is a warp of space, so this equals measuring the warped mesh.
    """

    def __init__(self, char: Character, measures: list[MeasureDef]):
        self.char = char
        self.measures = list(measures)
        codes: list[str] = []
        for m in self.measures:
            for c in m.landmarks:
                if c not in codes:
                    codes.append(c)
        missing = char.missing(codes)
        if missing:
            raise InputError(
                f"{char.name}: measures need landmarks that are not placed: {', '.join(missing)}"
            )
        chunks = [np.array([char.point(c) for c in codes]).reshape(-1, 3)]
        self.slot = {c: i for i, c in enumerate(codes)}
        self.lines: dict[str, slice] = {}
        start = len(codes)
        for m in self.measures:
            if m.kind == "tangential":
                line = char.polyline(*m.landmarks)
                self.lines[m.name] = slice(start, start + len(line))
                start += len(line)
                chunks.append(line)
        self.points = np.concatenate(chunks)
        self.frame = char.frame

    def _index(self):
        """Index arrays per measure kind, built once, for :meth:`values_batch`."""
        if getattr(self, "_idx", None) is None:
            kinds: dict[str, list] = {}
            for i, m in enumerate(self.measures):
                kinds.setdefault(m.kind, []).append(i)
            idx = {}
            for kind, rows in kinds.items():
                ms = [self.measures[i] for i in rows]
                lm = np.array(
                    [[self.slot[c] for c in m.landmarks] for m in ms]
                    if kind != "tangential"
                    else np.zeros((len(ms), 0), int)
                )
                axes = (
                    np.array([self.frame.axis(m.axis) for m in ms])
                    if kind in ("axial", "axis_angle")
                    else None
                )
                idx[kind] = (np.array(rows), lm, axes, [self.lines.get(m.name) for m in ms])
            self._idx = idx
        return self._idx

    def values_batch(self, points: np.ndarray) -> np.ndarray:
        """Measure values for a batch of warped probes: ``(B, P, 3) -> (B, M)``."""
        out = np.empty((points.shape[0], len(self.measures)))
        for kind, (rows, lm, axes, lines) in self._index().items():
            if kind == "tangential":
                for r, sl in zip(rows, lines, strict=True):
                    seg = np.diff(points[:, sl], axis=1)
                    out[:, r] = np.sqrt((seg * seg).sum(-1)).sum(-1)
                continue
            a, b = points[:, lm[:, 0]], points[:, lm[:, 1]]
            if kind == "distance":
                out[:, rows] = np.linalg.norm(b - a, axis=-1)
            elif kind == "axial":
                out[:, rows] = ((b - a) * axes).sum(-1)
            else:
                if kind == "axis_angle":
                    u, v = b - a, np.broadcast_to(axes, (b - a).shape)
                else:
                    c = points[:, lm[:, 2]]
                    u, v = a - b, c - b
                cross = np.linalg.norm(np.cross(u, v), axis=-1)
                out[:, rows] = np.arctan2(cross, (u * v).sum(-1))
        return out

    def values(self, points: np.ndarray) -> dict[str, float]:
        pos = {c: points[i] for c, i in self.slot.items()}
        return {
            m.name: measure_value(
                m, pos, self.frame, points[self.lines[m.name]] if m.name in self.lines else None
            )
            for m in self.measures
        }

    def moved(self, points: np.ndarray, tol: float) -> set[str]:
        """Names of the measures any of whose points moved farther than ``tol``."""
        d = np.linalg.norm(points - self.points, axis=1) > tol
        out = set()
        for m in self.measures:
            if any(d[self.slot[c]] for c in m.landmarks) or (
                m.name in self.lines and d[self.lines[m.name]].any()
            ):
                out.add(m.name)
        return out
