"""Performances: tracks of per-frame expression weights, read from the files pipelines write.

A :class:`Performance` is a ``(frames, shapes)`` array of weights, the names of its shapes,
the time of each frame and the frame rate it was taken at. Three sources are read:

- **Live Link Face CSV** (Epic's iPhone app): columns ``Timecode``, ``BlendShapeCount``, then
  ARKit's 52 names capitalised (``EyeBlinkLeft``) and the head and eye rotations
  (``HeadYaw`` ...), which are not shapes and are left out (:attr:`Performance.ignored`). The
  timecode is ``HH:MM:SS:FF.fff`` (frames and a fraction); its frame rate is the
  ``--fps`` given, else the smallest standard rate that counts the frames seen.
- **A CSV of weights**: a header of shape names, optionally a first column ``time`` (seconds)
  or ``frame`` (a frame number at ``fps``); without either, one row a frame at ``fps``.
- **A JSON document** (``expression-cloning/weights``, :func:`performance_to_dict`): ``fps``,
  ``names`` and ``frames`` (one list of weights a frame, or one ``{name: weight}`` object a
  frame), optionally ``times``.

Every fault names the file and the row, column or JSON path (:class:`DocumentError`).
"""

from __future__ import annotations

import csv
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.core.errors import DocumentError, InputError
from app.model.arkit import arkit_name

WEIGHTS_FORMAT = "expression-cloning/weights"
WEIGHTS_VERSION = 1
DEFAULT_FPS = 30.0
STANDARD_RATES = (24.0, 25.0, 30.0, 48.0, 50.0, 60.0, 100.0, 120.0)
_TIMECODE = re.compile(r"^(\d+):(\d{2}):(\d{2})[:;](\d+)(?:\.(\d+))?$")


@dataclass(frozen=True)
class Performance:
    """Per-frame weights of named shapes.

    Attributes
    ----------
    names : tuple of str
        The shapes, one a column of ``weights``.
    weights : (frames, len(names)) float
    times : (frames,) float
        Seconds from the first frame (which is at 0), strictly increasing.
    fps : float
        The rate the frames were taken at (what a timeline steps by).
    """

    names: tuple[str, ...]
    weights: np.ndarray
    times: np.ndarray
    fps: float
    source: str = ""
    ignored: tuple[str, ...] = ()  # columns that are not shapes (Live Link Face's head yaw...)
    notes: tuple[str, ...] = field(default=())

    def __post_init__(self):
        w = np.asarray(self.weights, dtype=np.float64)
        t = np.asarray(self.times, dtype=np.float64)
        if w.ndim != 2 or w.shape[1] != len(self.names):
            raise ValueError(f"weights must be (frames, {len(self.names)}), got {w.shape}")
        if t.shape != (w.shape[0],):
            raise ValueError(f"times must be ({w.shape[0]},), got {t.shape}")
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(t))):
            raise ValueError("weights and times must be finite")
        if len(t) > 1 and np.any(np.diff(t) <= 0):
            raise ValueError("times must be strictly increasing")
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"fps must be a positive number, got {self.fps!r}")
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "times", t)

    @property
    def n_frames(self) -> int:
        return int(self.weights.shape[0])

    @property
    def duration(self) -> float:
        return float(self.times[-1]) if self.n_frames else 0.0

    def frame_at(self, seconds: float) -> int:
        """The last frame at or before ``seconds`` (clamped to the track)."""
        i = int(np.searchsorted(self.times, seconds + 1e-9, side="right")) - 1
        return min(max(i, 0), self.n_frames - 1)

    def weights_at(self, frame: int) -> dict[str, float]:
        return dict(zip(self.names, (float(v) for v in self.weights[frame]), strict=True))

    def column(self, name: str) -> np.ndarray:
        return self.weights[:, self.names.index(name)]

    def moving(self, eps: float = 1e-6) -> tuple[str, ...]:
        """The shapes whose weight is ever non-zero."""
        keep = np.any(np.abs(self.weights) > eps, axis=0)
        return tuple(n for n, k in zip(self.names, keep, strict=True) if k)

    def renamed(self, mapping: dict[str, str]) -> Performance:
        names = tuple(mapping.get(n, n) for n in self.names)
        _check_unique(names, self.source or "performance")
        return Performance(names, self.weights, self.times, self.fps, self.source, self.ignored)


def _check_unique(names, source: str) -> None:
    seen = set()
    for n in names:
        if n in seen:
            raise DocumentError(source, "$", f"the shape {n!r} appears twice")
        seen.add(n)


def match_names(perf: Performance, expressions) -> tuple[dict[str, str], list[str]]:
    """Which library expression each shape of ``perf`` drives: the same name, else the same
    ARKit name in any spelling (``EyeBlinkLeft``, ``eyeBlink_L``). Returns ``{shape:
    expression}`` and the shapes no expression matches."""
    exprs = list(expressions)
    by_arkit = {}
    for e in exprs:
        a = arkit_name(e)
        if a is not None:
            by_arkit.setdefault(a, e)
    out, missing = {}, []
    for n in perf.names:
        if n in exprs:
            out[n] = n
        elif arkit_name(n) in by_arkit:
            out[n] = by_arkit[arkit_name(n)]
        else:
            missing.append(n)
    return out, missing


def library_weights(perf: Performance, expressions) -> tuple[list[str], np.ndarray, list[str]]:
    """The performance's weights on the library's expressions: ``(names, (frames, k)
    weights, unmatched shapes)``, one column per expression some shape drives."""
    mapping, missing = match_names(perf, expressions)
    names: list[str] = []
    cols: list[np.ndarray] = []
    for shape, expr in mapping.items():
        if expr in names:
            cols[names.index(expr)] = cols[names.index(expr)] + perf.column(shape)
        else:
            names.append(expr)
            cols.append(perf.column(shape).copy())
    w = np.stack(cols, axis=1) if cols else np.zeros((perf.n_frames, 0))
    return names, w, missing


# -- reading ------------------------------------------------------------------------------------
def read_performance(path, fps: float | None = None) -> Performance:
    """Read a Live Link Face CSV, a CSV of weights or a weights JSON (by content)."""
    p = Path(path)
    if fps is not None and not (math.isfinite(fps) and fps > 0):
        raise InputError(f"--fps must be a positive number, got {fps!r}")
    try:
        text = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError(f"{p}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: cannot read it ({exc})") from None
    if p.suffix.lower() == ".json" or text.lstrip().startswith("{"):
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise DocumentError(str(p), "$", f"not JSON: {exc.msg} (line {exc.lineno})") from None
        return performance_from_dict(doc, str(p), fps)
    return _read_csv(text, str(p), fps)


def _number(cell: str, source: str, row: int, col: str) -> float:
    try:
        v = float(cell)
    except ValueError:
        raise DocumentError(source, f"row {row}, column {col}", f"not a number: {cell!r}") from None
    if not math.isfinite(v):
        raise DocumentError(source, f"row {row}, column {col}", f"not a finite number: {cell!r}")
    return v


def _read_csv(text: str, source: str, fps: float | None) -> Performance:
    rows = [r for r in csv.reader(text.splitlines()) if any(c.strip() for c in r)]
    if not rows:
        raise DocumentError(source, "row 1", "the file is empty")
    header = [h.strip() for h in rows[0]]
    body = rows[1:]
    if not body:
        raise DocumentError(source, "row 2", "no frames after the header")
    for i, r in enumerate(body, start=2):
        if len(r) != len(header):
            raise DocumentError(source, f"row {i}", f"{len(r)} cells, the header has {len(header)}")
    low = [h.lower() for h in header]
    if "timecode" in low:
        return _read_live_link(header, body, source, fps)
    times = None
    first = 0
    if low[0] in ("time", "frame"):
        first = 1
        col = [_number(r[0], source, i, header[0]) for i, r in enumerate(body, start=2)]
        rate = fps or DEFAULT_FPS
        times = np.asarray(col) if low[0] == "time" else np.asarray(col) / rate
    names = header[first:]
    if not names:
        raise DocumentError(source, "row 1", "no shape columns in the header")
    _check_unique(names, source)
    w = np.array(
        [
            [_number(c, source, i, names[j]) for j, c in enumerate(r[first:])]
            for i, r in enumerate(body, start=2)
        ]
    )
    notes: tuple[str, ...] = ()
    if times is None:
        rate = fps or DEFAULT_FPS
        times = np.arange(len(body)) / rate
        if fps is None:
            notes = (f"no time column: one row a frame at {DEFAULT_FPS:g} fps",)
    _check_increasing(times, source, 2)
    if low[0] == "time" and fps is None:
        rate = _rate_from_times(times)
    times = times - times[0]
    return Performance(tuple(names), w, times, float(rate), source, notes=notes)


def _rate_from_times(times: np.ndarray) -> float:
    """The frame rate of sampled times: the median step, snapped to a standard rate near it."""
    if len(times) < 2:
        return DEFAULT_FPS
    rate = 1.0 / float(np.median(np.diff(times)))
    near = min(STANDARD_RATES, key=lambda r: abs(r - rate))
    return near if abs(near - rate) < 0.02 * rate else rate


def _check_increasing(times: np.ndarray, source: str, first_row: int) -> None:
    bad = np.nonzero(np.diff(times) <= 0)[0]
    if len(bad):
        raise DocumentError(
            source,
            f"row {int(bad[0]) + first_row + 1}",
            "its time is not after the previous row's",
        )


def _read_live_link(header, body, source: str, fps: float | None) -> Performance:
    low = [h.lower() for h in header]
    tc = low.index("timecode")
    shape_cols = [(j, arkit_name(h)) for j, h in enumerate(header) if arkit_name(h)]
    ignored = tuple(
        h for j, h in enumerate(header) if j != tc and h.lower() != "blendshapecount"
        and not arkit_name(h)
    )  # fmt: skip
    if not shape_cols:
        raise DocumentError(source, "row 1", "no ARKit blendshape columns (EyeBlinkLeft, ...)")
    stamps = []
    for i, r in enumerate(body, start=2):
        m = _TIMECODE.match(r[tc].strip())
        if not m:
            raise DocumentError(
                source, f"row {i}, column {header[tc]}", f"not a timecode HH:MM:SS:FF: {r[tc]!r}"
            )
        h, mi, s, f = (int(m.group(k)) for k in range(1, 5))
        frac = float("0." + m.group(5)) if m.group(5) else 0.0
        stamps.append((h * 3600 + mi * 60 + s, f + frac))
    if fps is None:
        top = max(f for _, f in stamps)
        fps = next((r for r in STANDARD_RATES if r > top), math.floor(top) + 1.0)
    if any(f >= fps for _, f in stamps):
        raise DocumentError(source, f"column {header[tc]}", f"frame numbers reach {fps:g} fps")
    times = np.array([s + f / fps for s, f in stamps])
    times = times - times[0]
    _check_increasing(times, source, 2)
    w = np.array(
        [[_number(r[j], source, i, header[j]) for j, _ in shape_cols]
         for i, r in enumerate(body, start=2)]
    )  # fmt: skip
    names = tuple(n for _, n in shape_cols)
    _check_unique(names, source)
    return Performance(names, w, times, float(fps), source, ignored)


def performance_from_dict(doc, source: str = "weights", fps: float | None = None) -> Performance:
    """Build a performance from its JSON form (see the module's docstring)."""
    if not isinstance(doc, dict):
        raise DocumentError(source, "$", "expected an object")
    if doc.get("format", WEIGHTS_FORMAT) != WEIGHTS_FORMAT:
        raise DocumentError(source, "$.format", f"expected {WEIGHTS_FORMAT!r}")
    rate = doc.get("fps", fps if fps is not None else DEFAULT_FPS)
    if fps is not None:
        rate = fps
    if not isinstance(rate, int | float) or isinstance(rate, bool) or not rate > 0:
        raise DocumentError(source, "$.fps", f"expected a positive number, got {rate!r}")
    frames = doc.get("frames")
    if not isinstance(frames, list) or not frames:
        raise DocumentError(source, "$.frames", "expected a non-empty list of frames")
    if all(isinstance(f, dict) for f in frames):
        names = list(doc.get("names") or [])
        for f in frames:
            names += [k for k in f if k not in names]
        rows = []
        for i, f in enumerate(frames):
            rows.append([_json_number(f.get(n, 0.0), source, f"$.frames[{i}].{n}") for n in names])
    else:
        names = doc.get("names")
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise DocumentError(source, "$.names", "expected a list of shape names")
        rows = []
        for i, f in enumerate(frames):
            if not isinstance(f, list) or len(f) != len(names):
                raise DocumentError(
                    source, f"$.frames[{i}]", f"expected a list of {len(names)} weights"
                )
            rows.append([_json_number(v, source, f"$.frames[{i}][{j}]") for j, v in enumerate(f)])
    _check_unique(names, source)
    if "times" in doc:
        t = doc["times"]
        if not isinstance(t, list) or len(t) != len(frames):
            raise DocumentError(source, "$.times", f"expected {len(frames)} times")
        times = np.array([_json_number(v, source, f"$.times[{i}]") for i, v in enumerate(t)])
        bad = np.nonzero(np.diff(times) <= 0)[0]
        if len(bad):
            raise DocumentError(source, f"$.times[{int(bad[0]) + 1}]", "not after the previous")
        times = times - times[0]
    else:
        times = np.arange(len(frames)) / float(rate)
    return Performance(tuple(names), np.array(rows, dtype=float).reshape(len(frames), len(names)),
                       times, float(rate), source)  # fmt: skip


def _json_number(v, source: str, path: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise DocumentError(source, path, f"expected a finite number, got {v!r}")
    return float(v)


def performance_to_dict(perf: Performance) -> dict:
    """The JSON form of a performance (``times`` kept to 1e-9 s; weights rounded to 1e-6)."""
    return {
        "format": WEIGHTS_FORMAT,
        "version": WEIGHTS_VERSION,
        "fps": perf.fps,
        "names": list(perf.names),
        "times": [round(float(t), 9) for t in perf.times],
        "frames": [[round(float(v), 6) for v in row] for row in perf.weights],
    }


def save_performance(path, perf: Performance) -> None:
    from app.io.atomic import atomic_write_text

    atomic_write_text(Path(path), json.dumps(performance_to_dict(perf)) + "\n")
