"""Geometry of what is drawn over a model: landmark markers, zones, measures.

Plain descriptions (:class:`ZoneGlyph`, :class:`MeasureGlyph`) come from the application;
this module turns them into pyvista meshes. Each kind of overlay is one named actor, replaced
on every update, never stacked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyvista as pv
from vtkmodules.vtkFiltersCore import vtkAppendPolyData

SIDE_COLOURS = {"right": (0.86, 0.16, 0.16), "left": (0.16, 0.32, 0.9), "midline": (0.1, 0.6, 0.2)}
SELECTED_COLOUR = (1.0, 0.85, 0.0)
#: Proposed landmarks are hollow rings coloured by confidence, from amber (low) through
#: magenta to violet (high): hues the confirmed markers (red, blue, green by side) and the
#: selection (yellow) do not use.
PROPOSAL_RAMP = ((0.0, (1.0, 0.62, 0.0)), (0.5, (0.93, 0.1, 0.62)), (1.0, (0.5, 0.0, 0.85)))
ZONE_COLOURS = [
    (0.95, 0.45, 0.1),
    (0.2, 0.55, 0.95),
    (0.55, 0.2, 0.8),
    (0.1, 0.7, 0.55),
    (0.9, 0.2, 0.5),
    (0.6, 0.6, 0.1),
]


def confidence_colour(confidence: float) -> tuple[float, float, float]:
    """The colour of a proposed landmark of this confidence (in [0, 1]), see
    :data:`PROPOSAL_RAMP`."""
    c = float(np.clip(confidence, 0.0, 1.0))
    for (c0, a), (c1, b) in zip(PROPOSAL_RAMP, PROPOSAL_RAMP[1:], strict=False):
        if c <= c1:
            t = (c - c0) / (c1 - c0)
            return tuple(float((1 - t) * x + t * y) for x, y in zip(a, b, strict=True))
    return PROPOSAL_RAMP[-1][1]


@dataclass
class ProposalGlyphs:
    """Proposed landmarks as drawn (hollow rings lying on the surface).

    Attributes
    ----------
    codes : list of str
    points : (k, 3) float
        On the displayed surface.
    normals : (k, 3) float
        Surface normals there (the rings' axes); zero rows face the default axis.
    colours : (k, 3) float
        From :func:`confidence_colour`.
    """

    codes: list
    points: np.ndarray
    normals: np.ndarray
    colours: np.ndarray


@dataclass
class ZoneGlyph:
    """One influence zone as drawn.

    Attributes
    ----------
    centre : (3,) float
        Start centre ``c0``.
    shape : (3, 3) float
        Maps the unit sphere onto the zone: boundary points are ``centre + u @ shape``
        (``R * I`` for a sphere of radius ``R``).
    path : (k, 3) float
        The centre's path (2 points for a line, more for an arc); the arrow follows it.
    colour : (3,) float
    selected : bool
    """

    centre: np.ndarray
    shape: np.ndarray
    path: np.ndarray
    colour: tuple
    selected: bool = False


@dataclass
class MeasureGlyph:
    """A measure as drawn: polylines (segments, surface path, angle arcs)."""

    lines: list
    colour: tuple
    selected: bool = False


def _unit_sphere(res: int = 20) -> pv.PolyData:
    return pv.Sphere(radius=1.0, theta_resolution=res, phi_resolution=res)


_SPHERE = None


def zone_shells(zones: list[ZoneGlyph]) -> pv.PolyData | None:
    """All zone spheres/ellipsoids merged, with an ``rgba`` point array."""
    global _SPHERE
    if not zones:
        return None
    if _SPHERE is None:
        _SPHERE = _unit_sphere()
    unit = np.asarray(_SPHERE.points)
    faces = np.asarray(_SPHERE.faces).reshape(-1, 4)
    pts, cells, rgba = [], [], []
    for k, z in enumerate(zones):
        p = np.asarray(z.centre) + unit @ np.asarray(z.shape)
        f = faces.copy()
        f[:, 1:] += k * len(unit)
        pts.append(p)
        cells.append(f)
        alpha = 0.3 if z.selected else 0.12
        rgba.append(np.tile([*z.colour, alpha], (len(unit), 1)))
    mesh = pv.PolyData(np.concatenate(pts), np.concatenate(cells).ravel())
    mesh.point_data["rgba"] = (np.concatenate(rgba) * 255).astype(np.uint8)
    return mesh


def zone_arrows(zones: list[ZoneGlyph], size: float) -> pv.PolyData | None:
    """The motion of every zone: a tube along its path and a cone at the end.

    ``size`` is the tube's radius (the landmark marker radius reads well)."""
    append = vtkAppendPolyData()
    count = 0
    for z in zones:
        path = np.asarray(z.path, dtype=np.float64)
        if len(path) < 2 or np.linalg.norm(path[-1] - path[0]) < 1e-9 * max(size, 1e-300):
            continue
        width = size * (1.0 if z.selected else 0.7)
        tube = pv.lines_from_points(path).tube(radius=width * 0.5, n_sides=8, capping=True)
        d = path[-1] - path[-2]
        head = pv.Cone(
            center=path[-1] + d / np.linalg.norm(d) * width * 1.5,
            direction=d,
            height=width * 3,
            radius=width * 1.8,
            resolution=12,
        )
        for part in (tube, head):
            part.point_data["rgb"] = np.tile(
                (np.asarray(z.colour) * 200).astype(np.uint8), (part.n_points, 1)
            )
            append.AddInputData(part)
            count += 1
    if not count:
        return None
    append.Update()
    return pv.wrap(append.GetOutput())


def measure_lines(measures: list[MeasureGlyph]) -> tuple[pv.PolyData | None, pv.PolyData | None]:
    """(all measures, the selected ones) as line meshes with an ``rgb`` point array."""
    out = []
    for want in (False, True):
        pts, lines, rgb = [], [], []
        start = 0
        for m in measures:
            if m.selected != want:
                continue
            for line in m.lines:
                line = np.asarray(line, dtype=np.float64)
                if len(line) < 2:
                    continue
                pts.append(line)
                lines.append(np.concatenate([[len(line)], np.arange(start, start + len(line))]))
                rgb.append(np.tile((np.asarray(m.colour) * 255).astype(np.uint8), (len(line), 1)))
                start += len(line)
        if not pts:
            out.append(None)
            continue
        mesh = pv.PolyData(np.concatenate(pts), lines=np.concatenate(lines))
        mesh.point_data["rgb"] = np.concatenate(rgb)
        out.append(mesh)
    return out[0], out[1]


def zone_outline(zones: list[ZoneGlyph]) -> pv.PolyData | None:
    """The selected zone's three principal ellipses, so it stands out among the others."""
    chosen = [z for z in zones if z.selected]
    if not chosen:
        return None
    t = np.linspace(0.0, 2 * np.pi, 73)
    c, s = np.cos(t), np.sin(t)
    z0 = np.zeros_like(t)
    circles = [np.c_[c, s, z0], np.c_[z0, c, s], np.c_[c, z0, s]]
    pts, lines, rgb = [], [], []
    start = 0
    for z in chosen:
        for u in circles:
            ring = np.asarray(z.centre) + u @ np.asarray(z.shape)
            pts.append(ring)
            lines.append(np.r_[len(ring), np.arange(start, start + len(ring))])
            rgb.append(np.tile((np.asarray(z.colour) * 160).astype(np.uint8), (len(ring), 1)))
            start += len(ring)
    mesh = pv.PolyData(np.concatenate(pts), lines=np.concatenate(lines))
    mesh.point_data["rgb"] = np.concatenate(rgb)
    return mesh
