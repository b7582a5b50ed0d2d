"""What will go wrong before cloning: the model's findings, each with its cure where one exists.

:func:`diagnose` looks at a landmarked model (a :class:`~app.model.character.Character`) and the
library to be cloned onto it, and returns :class:`Finding` s, each a one-line message naming
the landmark or part at fault:

- **closed openings** -- a zone restricted to one side of two landmarks (a lid to ``ps``'s
  side of ``pi``, a lip to ``ls``'s side of ``li``) needs an opening between them
  (:meth:`Character.opening_margins`); on a model whose eyes or mouth were modelled closed
  there is none, and the blink folds the groove, the jaw stretches the chin. Cure:
  ``"cut_openings"`` (:mod:`app.model.openings`).
  When there is a hole beside them but the landmarks are not on its margins (Suzanne's
  eye sockets), the sides are told apart by distance alone: a warning (``off_margins``).
- **landmarks off the surface** -- farther than :data:`OFF_SURFACE` iod from it (far off,
  beyond :data:`FAR_OFF_SURFACE`, breaks the expressions using it);
- **landmarks on the wrong side** -- a right-side landmark on the subject's left of the
  midline (or the reverse) by more than :data:`WRONG_SIDE` iod, in the face frame;
- **strong asymmetry** -- a mirror pair whose mirror images (across the plane fitted to every
  pair and the midline, :func:`app.model.proposals.mirror_plane`) disagree by more than
  :data:`ASYMMETRY` iod: usually one landmark misplaced;
- **loose vertices** (no face uses them) and **separate parts** (connected components of the
  faces); landmarks on another part than the face's break what measures over the surface.

Thresholds are in inter-ocular distances (``iod``, the face frame's scale);
``docs/DESIGN-DECISIONS.md`` ("What the checklist finds") gives the reasons.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from app.core.errors import InputError
from app.model.character import Character
from app.model.cloning.symmetry import catalog_of

#: A landmark farther than this from the surface (iod) is reported ...
OFF_SURFACE = 0.05
#: ... and beyond this it breaks the expressions that use it.
FAR_OFF_SURFACE = 0.25
#: A side landmark this far (iod) past the midline is on the wrong side.
WRONG_SIDE = 0.02
#: A mirror pair whose mirror images disagree by more than this (iod) is strongly asymmetric.
ASYMMETRY = 0.15
#: A separate part smaller than this share of the vertices is counted, not named one by one.
SMALL_PART = 0.01

#: Severities: an ``error`` breaks the expressions it names, a ``warning`` may spoil them.
SEVERITIES = ("error", "warning")
#: Cures the application offers (the id a finding carries).
CURES = {"cut_openings": "Cut openings…"}

#: The openings a side restriction's landmark pair stands for, to name them.
_OPENINGS = {
    frozenset(("ps_r", "pi_r")): "right eye",
    frozenset(("ps_l", "pi_l")): "left eye",
    frozenset(("ls", "li")): "mouth",
    frozenset(("sto", "li")): "mouth",
    frozenset(("ls", "sto")): "mouth",
}


@dataclass(frozen=True)
class Finding:
    """One thing that will go wrong when cloning onto a model.

    Attributes
    ----------
    kind : str
        ``closed_opening``, ``off_margins``, ``off_surface``, ``wrong_side``, ``asymmetry``,
        ``loose_vertices`` or ``separate_parts``.
    severity : str
        One of :data:`SEVERITIES`.
    message : str
        One line, naming the landmarks or part.
    landmarks : tuple of str
        The landmarks at fault (may be empty).
    expressions : tuple of str
        The expressions it breaks (or spoils), in library order.
    cure : str or None
        A key of :data:`CURES`, when the application can cure it.
    opening : str
        For an opening's findings, which kind it is (``"eye"`` or ``"mouth"``), else ``""``.
    """

    kind: str
    severity: str
    message: str
    landmarks: tuple[str, ...] = ()
    expressions: tuple[str, ...] = ()
    cure: str | None = None
    opening: str = ""

    @property
    def breaks(self) -> bool:
        return self.severity == "error"


def diagnose(character: Character, library=None) -> list[Finding]:
    """Every :class:`Finding` on ``character`` for cloning ``library`` onto it.

    Errors first, then warnings; within each, in the order of the list in the module
    docstring. Without a library, the closed openings are not looked for (which openings
    are needed is the library's), and no finding names expressions. Without the face frame's
    landmarks only the mesh's own findings are made.
    """
    found: list[Finding] = []
    users = _users(library, character)
    try:
        iod = float(character.frame.scale)
    except InputError:
        iod = None
    if iod is not None and library is not None:
        found += _closed_openings(character, library)
    if iod is not None:
        found += _off_surface(character, iod, users)
        found += _wrong_side(character, iod, users)
        found += _asymmetry(character, iod, users)
    found += _loose_vertices(character)
    found += _separate_parts(character, users)
    return sorted(found, key=lambda f: SEVERITIES.index(f.severity))


def breaking(findings: Iterable[Finding], expression: str) -> list[Finding]:
    """The findings that break ``expression``."""
    return [f for f in findings if f.breaks and expression in f.expressions]


# --- the findings -----------------------------------------------------------------------------


def _users(library, character: Character) -> dict[str, tuple[str, ...]]:
    """Landmark code -> the expressions that need it (library order)."""
    if library is None:
        return {}
    out: dict[str, list[str]] = {}
    for e in library.expressions:
        for c in library.landmarks_needed(e):
            out.setdefault(c, []).append(e.name)
    return {c: tuple(v) for c, v in out.items()}


def _using(users, codes) -> tuple[str, ...]:
    names: list[str] = []
    for c in codes:
        names += [n for n in users.get(c, ()) if n not in names]
    return tuple(names)


def _short(names: tuple[str, ...], most: int = 4) -> str:
    if len(names) <= most:
        return ", ".join(names)
    return f"{', '.join(names[:most])} and {len(names) - most} more"


def _closed_openings(character: Character, library) -> list[Finding]:
    """Side restrictions whose two landmarks have no opening between them."""
    pairs: dict[tuple[str, str], list[str]] = {}
    for e in library.expressions:
        for z in e.zones:
            r = z.restriction
            if r is None or r.kind != "surface":
                continue
            a, b = r.landmarks
            if not (character.has(a) and character.has(b)):
                continue  # missing landmarks: the checklist says so
            key = next((k for k in pairs if set(k) == {a, b}), (a, b))  # first seen order
            if e.name not in pairs.setdefault(key, []):
                pairs[key].append(e.name)
    # One finding per opening (the mouth's pairs ls/li and li/ls are one).
    by_opening: dict[str, tuple[list[str], list[str], float | None]] = {}
    for (a, b), exprs in pairs.items():
        if character.opening_margins(a, b) is not None:
            continue
        name = _OPENINGS.get(frozenset((a, b)), f"opening between {a} and {b}")
        if name not in by_opening:
            by_opening[name] = ([], [], _nearest_loop(character, a, b))
        codes, names, near = by_opening[name]
        codes += [c for c in (a, b) if c not in codes]
        names += [n for n in exprs if n not in names]
    order = [e.name for e in library.expressions]
    out = []
    for name, (codes, names, near) in by_opening.items():
        names.sort(key=order.index)
        what = "lids" if "eye" in name else ("lips" if name == "mouth" else "sides")
        kind = "eye" if "eye" in name else ("mouth" if name == "mouth" else "")
        both = " and ".join(codes)
        if near is None:
            out.append(
                Finding(
                    "closed_opening",
                    "error",
                    f"{name} closed: no opening where {both} are, so "
                    f"{_short(tuple(names))} cannot part the {what} (cut openings)",
                    tuple(codes),
                    tuple(names),
                    "cut_openings",
                    opening=kind,
                )
            )
        else:
            out.append(
                Finding(
                    "off_margins",
                    "warning",
                    f"{name}: {both} are not on the margins of the opening beside them "
                    f"({near:.2f} iod away), so {_short(tuple(names))} tell the {what} apart by "
                    "distance alone (place them on the margins)",
                    tuple(codes),
                    tuple(names),
                    opening=kind,
                )
            )
    return out


def _nearest_loop(character: Character, a: str, b: str) -> float | None:
    """How far (iod) the nearest hole's border is from the middle of ``a`` and ``b``, when
    one is within their distance apart (where :meth:`Character.opening_margins` looks); else
    ``None``: the surface is closed there."""
    pa, pb = character.point(a), character.point(b)
    mid, sep = 0.5 * (pa + pb), float(np.linalg.norm(pa - pb))
    v = character.mesh.vertices
    near = [
        float(np.linalg.norm(v[loop] - mid, axis=1).min()) for loop in character.mesh.boundary_loops
    ]
    best = min((d for d in near if d <= sep), default=None)
    return None if best is None else best / float(character.frame.scale)


def _off_surface(character: Character, iod: float, users) -> list[Finding]:
    from app.model.landmarks import project_to_surface

    codes = list(character.landmarks)
    if not codes:
        return []
    pts = np.array([character.point(c) for c in codes])
    # A landmark that knows its triangle is on the surface where its barycentric coordinates
    # put it: only the others are projected (the projection is most of this check's cost).
    v, f = character.mesh.vertices, character.mesh.faces
    gap = np.full(len(codes), np.nan)
    for i, c in enumerate(codes):
        sp = character.landmarks[c]
        if sp.triangle is not None and 0 <= int(sp.triangle) < len(f):
            gap[i] = np.linalg.norm(pts[i] - np.asarray(sp.barycentric) @ v[f[int(sp.triangle)]])
    ask = np.flatnonzero(~(gap <= 1e-9 * iod))
    if len(ask):
        on = np.array([sp.point for sp in project_to_surface(character.mesh, pts[ask])])
        gap[ask] = np.linalg.norm(pts[ask] - on, axis=1)
    gap = gap / iod
    out = []
    for c, g in zip(codes, gap, strict=True):
        if g <= OFF_SURFACE:
            continue
        far = g > FAR_OFF_SURFACE
        out.append(
            Finding(
                "off_surface",
                "error" if far else "warning",
                f"{c} is {g:.2f} iod off the surface (place it again)",
                (c,),
                users.get(c, ()),
            )
        )
    return out


def _wrong_side(character: Character, iod: float, users) -> list[Finding]:
    cat = catalog_of(character)
    fr = character.frame
    x = {c: float(fr.point_to_frame(character.point(c))[0]) / iod for c in character.landmarks}
    mid = [x[c] for c in x if c in cat and cat[c].side == "midline"]
    centre = float(np.median(mid)) if mid else 0.0
    out = []
    for c, xc in x.items():
        if c not in cat or cat[c].side == "midline":
            continue
        # x runs from ex_r to ex_l: the subject's right is -x.
        past = (xc - centre) if cat[c].side == "right" else (centre - xc)
        if past > WRONG_SIDE:
            other = "left" if cat[c].side == "right" else "right"
            out.append(
                Finding(
                    "wrong_side",
                    "error",
                    f"{c} is on the subject's {other} side, {past:.2f} iod past the midline "
                    f"(a {cat[c].side}-side landmark: swap it with {cat[c].mirror or 'its pair'})",
                    (c,),
                    users.get(c, ()),
                )
            )
    return out


def _asymmetry(character: Character, iod: float, users) -> list[Finding]:
    from app.model.proposals import mirror_plane

    cat = catalog_of(character)
    try:
        plane = mirror_plane(character.mesh, character.landmarks, refine=False)
    except InputError:
        return []
    out = []
    for lm in cat:
        if lm.side != "right" or not lm.mirror:
            continue
        if not (character.has(lm.code) and character.has(lm.mirror)):
            continue
        r, left = character.point(lm.code), character.point(lm.mirror)
        off = float(np.linalg.norm(plane.reflect(r[None])[0] - left)) / iod
        if off > ASYMMETRY:
            out.append(
                Finding(
                    "asymmetry",
                    "warning",
                    f"{lm.code} and {lm.mirror} are {off:.2f} iod from mirror images "
                    "(is one misplaced?)",
                    (lm.code, lm.mirror),
                    _using(users, (lm.code, lm.mirror)),
                )
            )
    return out


def _loose_vertices(character: Character) -> list[Finding]:
    mesh = character.mesh
    used = np.zeros(mesh.n_vertices, dtype=bool)
    used[mesh.faces.ravel()] = True
    n = int((~used).sum())
    if not n:
        return []
    return [
        Finding(
            "loose_vertices",
            "warning",
            f"{n} loose vertices (no face uses them): they move with the zones but are not "
            "drawn; delete them in the modeller",
        )
    ]


def parts(character: Character) -> np.ndarray:
    """The connected part of every vertex (``-1`` for loose ones), numbered by size (0:
    the largest)."""
    mesh = character.mesh
    n = mesh.n_vertices
    e = mesh.edges
    graph = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    used = np.zeros(n, dtype=bool)
    used[mesh.faces.ravel()] = True
    sizes = np.bincount(labels[used], minlength=labels.max() + 1)
    rank = np.empty_like(sizes)
    rank[np.argsort(-sizes, kind="stable")] = np.arange(len(sizes))
    return np.where(used, rank[labels], -1)


def _separate_parts(character: Character, users) -> list[Finding]:
    mesh = character.mesh
    label = parts(character)
    n_parts = int(label.max()) + 1 if (label >= 0).any() else 0
    if n_parts <= 1:
        return []
    sizes = np.bincount(label[label >= 0], minlength=n_parts)
    # The face is the part most landmarks sit on.
    where: dict[str, int] = {}
    for c in character.landmarks:
        sp = character.landmarks[c]
        tri = getattr(sp, "triangle", None)
        v = (
            int(mesh.faces[int(tri)][0])
            if tri is not None
            else int(mesh.kdtree.query(character.point(c))[1])
        )
        if label[v] >= 0:  # a loose vertex (nearest to an unpicked landmark) is on no part
            where[c] = int(label[v])
    face = int(np.bincount(list(where.values())).argmax()) if where else 0
    others = [p for p in range(n_parts) if p != face]
    small = sum(1 for p in others if sizes[p] < SMALL_PART * mesh.n_vertices)
    text = f"{n_parts} separate parts: the face ({sizes[face]} vertices) and " + (
        f"{len(others)} other{'s' if len(others) > 1 else ''} "
        f"({', '.join(str(sizes[p]) for p in others[:5])}{'…' if len(others) > 5 else ''} "
        "vertices"
        + (f"; {small} tiny" if small else "")
        + "): zones move them, restricted zones and measures over the surface do not reach them"
    )
    out = [Finding("separate_parts", "warning", text)]
    stray = tuple(c for c, p in where.items() if p != face)
    if stray:
        out.append(
            Finding(
                "separate_parts",
                "error",
                f"{', '.join(stray)} {'is' if len(stray) == 1 else 'are'} on another part than "
                "the face: no way over the surface joins them to the other landmarks",
                stray,
                _using(users, stray),
            )
        )
    return out
