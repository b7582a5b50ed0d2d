"""What an artist's mesh has beside its triangles: polygons, per-corner UVs and normals,
materials and groups.

The engine works on triangles (:class:`app.core.mesh.TriMesh`); a mesh read from a file also
carries :class:`SurfaceAttributes`, keyed to the file's vertices and to the *corners* of its
original polygons, so a writer can put back what was read. A corner is one (polygon, vertex)
incidence; ``triangle_corners[t, k]`` names the corner each of the engine's triangle corners
came from, so ``corner_vertex[triangle_corners] == faces`` always holds.

UVs and normals are indexed the way OBJ stores them (a table of values and a per-corner index
into it, -1 where a corner has none), so a round trip writes the same ``vt``/``vn`` tables.
UVs use OBJ's convention (origin bottom left); the glTF writer flips ``v``.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np


@dataclass(eq=False)
class Material:
    """A surface material as the readers find it.

    Parameters
    ----------
    name : str
    base_color : (4,) float
        Linear RGBA (OBJ ``Kd`` and ``d``; glTF ``baseColorFactor``).
    texture : Path, optional
        The base-colour image file (OBJ ``map_Kd``), absolute.
    texture_bytes, texture_mime : bytes and str, optional
        An embedded base-colour image (glTF), when there is no file.
    mtl_lines : list of str
        The MTL statements of this material other than ``newmtl`` (kept verbatim for OBJ).
    maps : dict of str to Path
        Every image an MTL statement names (``map_Kd``, ``bump``...), by its statement line's
        index in ``mtl_lines``.
    """

    name: str
    base_color: tuple[float, float, float, float] = (0.8, 0.8, 0.8, 1.0)
    texture: Path | None = None
    texture_bytes: bytes | None = None
    texture_mime: str | None = None
    mtl_lines: list[str] = field(default_factory=list)
    maps: dict[int, Path] = field(default_factory=dict)

    def image(self) -> tuple[bytes, str] | None:
        """The base-colour image's bytes and MIME type (PNG or JPEG; other formats are
        converted to PNG), or None."""
        if self.texture_bytes is not None:
            return self.texture_bytes, self.texture_mime or "image/png"
        if self.texture is None or not self.texture.is_file():
            return None
        data = self.texture.read_bytes()
        if data[:8] == b"\x89PNG\r\n\x1a\n":
            return data, "image/png"
        if data[:3] == b"\xff\xd8\xff":
            return data, "image/jpeg"
        import io

        from PIL import Image

        with Image.open(io.BytesIO(data)) as im:
            buf = io.BytesIO()
            im.save(buf, format="PNG")
        return buf.getvalue(), "image/png"


@dataclass(eq=False)
class SurfaceAttributes:
    """Polygons and per-corner data of a mesh (see the module docstring).

    Parameters
    ----------
    offsets : (p + 1,) int64
        Polygon ``i``'s corners are ``offsets[i]:offsets[i + 1]``.
    corner_vertex : (k,) int64
        The vertex of each corner.
    triangle_corners : (m, 3) int64
        The corner of each of the engine's triangle corners.
    uv, uv_index : (u, 2) float64 and (k,) int64, optional
        UV values and each corner's entry (-1: none).
    normal, normal_index : (r, 3) float64 and (k,) int64, optional
        Normal values and each corner's entry (-1: none).
    materials : list of Material
    polygon_material : (p,) int64, optional
        Index into ``materials`` per polygon (-1: none).
    groups : list of str
    polygon_group : (p,) int64, optional
        Index into ``groups`` per polygon (-1: none).
    mtllib : list of str
        The material libraries the file named (informational).
    """

    offsets: np.ndarray
    corner_vertex: np.ndarray
    triangle_corners: np.ndarray
    uv: np.ndarray | None = None
    uv_index: np.ndarray | None = None
    normal: np.ndarray | None = None
    normal_index: np.ndarray | None = None
    materials: list[Material] = field(default_factory=list)
    polygon_material: np.ndarray | None = None
    groups: list[str] = field(default_factory=list)
    polygon_group: np.ndarray | None = None
    mtllib: list[str] = field(default_factory=list)

    @property
    def n_polygons(self) -> int:
        return len(self.offsets) - 1

    @property
    def sizes(self) -> np.ndarray:
        return np.diff(self.offsets)

    @property
    def has_uv(self) -> bool:
        return (
            self.uv is not None and self.uv_index is not None and bool((self.uv_index >= 0).any())
        )

    @property
    def has_normals(self) -> bool:
        return (
            self.normal is not None
            and self.normal_index is not None
            and bool((self.normal_index >= 0).any())
        )

    def corner_uv(self) -> np.ndarray | None:
        """(k, 2) UV per corner (NaN where none), or None."""
        if not self.has_uv:
            return None
        assert self.uv is not None and self.uv_index is not None
        out = self.uv[np.maximum(self.uv_index, 0)].astype(np.float64)
        out[self.uv_index < 0] = np.nan
        return out

    def corner_normal(self) -> np.ndarray | None:
        """(k, 3) normal per corner (NaN where none), or None."""
        if not self.has_normals:
            return None
        assert self.normal is not None and self.normal_index is not None
        out = self.normal[np.maximum(self.normal_index, 0)].astype(np.float64)
        out[self.normal_index < 0] = np.nan
        return out

    def polygon_of_corner(self) -> np.ndarray:
        return np.repeat(np.arange(self.n_polygons), self.sizes)

    def check(self, faces: np.ndarray, n_vertices: int) -> None:
        """Raise ``ValueError`` if these attributes do not belong to ``faces``."""
        if len(self.triangle_corners) != len(faces):
            raise ValueError("attributes: triangle count differs from the mesh's")
        if len(self.corner_vertex) != self.offsets[-1]:
            raise ValueError("attributes: corner count differs from the polygons'")
        if len(self.corner_vertex) and (
            self.corner_vertex.min() < 0 or self.corner_vertex.max() >= n_vertices
        ):
            raise ValueError("attributes: a corner refers to a missing vertex")
        if not np.array_equal(self.corner_vertex[self.triangle_corners], faces):
            raise ValueError("attributes: triangles and corners disagree")

    # ------------------------------------------------------------------ carried by edits

    def carried(self, face_origin: np.ndarray, faces: np.ndarray) -> SurfaceAttributes:
        """The attributes of a mesh made from this one by keeping triangles
        ``face_origin`` (in that order) and renumbering their vertices to ``faces``.

        A corner whose triangles now give it different vertices (a cut along a polygon's
        diagonal) is split. A polygon keeps its shape when all its triangles are kept and
        each of its corners has one vertex; otherwise its kept triangles become polygons of
        their own (with their corners' UVs, normals, material and group).
        """
        face_origin = np.asarray(face_origin, dtype=np.int64)
        faces = np.asarray(faces, dtype=np.int64)
        old_tc = self.triangle_corners[face_origin]  # (m', 3) old corner ids
        n_v = int(max(faces.max(initial=0), self.corner_vertex.max(initial=0))) + 1
        key = old_tc.reshape(-1) * n_v + faces.reshape(-1)
        uniq, inverse = np.unique(key, return_inverse=True)
        new_corner_old = uniq // n_v  # old corner of each new corner
        new_corner_vertex = uniq % n_v
        tri_new = inverse.reshape(-1, 3)
        poly_of_old_corner = self.polygon_of_corner()
        n_old_tri_per_poly = np.bincount(
            poly_of_old_corner[self.triangle_corners[:, 0]], minlength=self.n_polygons
        )
        poly_of_tri = poly_of_old_corner[old_tc[:, 0]]
        kept_tri_per_poly = np.bincount(poly_of_tri, minlength=self.n_polygons)
        corners_per_old = np.bincount(new_corner_old, minlength=len(self.corner_vertex))
        split = corners_per_old > 1
        whole = (kept_tri_per_poly == n_old_tri_per_poly) & (kept_tri_per_poly > 0)
        whole &= ~np.bincount(poly_of_old_corner, weights=split, minlength=self.n_polygons).astype(
            bool
        )
        # a whole polygon: its corners in the old order, each now its single new corner
        old_to_new = np.full(len(self.corner_vertex), -1, dtype=np.int64)
        old_to_new[new_corner_old] = np.arange(len(uniq))
        # Output units, in the order of the kept triangles: a whole polygon at its first kept
        # triangle, and each triangle of a broken polygon on its own.
        m = len(old_tc)
        first_tri = np.full(self.n_polygons, m, dtype=np.int64)
        np.minimum.at(first_tri, poly_of_tri, np.arange(m))
        tri_whole = whole[poly_of_tri]
        is_unit = ~tri_whole | (np.arange(m) == first_tri[poly_of_tri])
        units = np.flatnonzero(is_unit)
        unit_poly = poly_of_tri[units]
        unit_whole = tri_whole[units]
        unit_size = np.where(unit_whole, self.sizes[unit_poly], 3)
        new_offsets = np.concatenate([[0], np.cumsum(unit_size)])
        unit_of_tri = np.full(m, -1, dtype=np.int64)
        unit_of_tri[units] = np.arange(len(units))
        unit_of_poly = np.full(self.n_polygons, -1, dtype=np.int64)
        unit_of_poly[unit_poly[unit_whole]] = np.flatnonzero(unit_whole)
        # the new corner at each output place
        corners = np.empty(int(new_offsets[-1]), dtype=np.int64)
        wu = np.flatnonzero(unit_whole)
        if len(wu):
            sizes = unit_size[wu]
            local = np.arange(int(sizes.sum())) - np.repeat(np.cumsum(sizes) - sizes, sizes)
            old = np.repeat(self.offsets[unit_poly[wu]], sizes) + local
            corners[np.repeat(new_offsets[wu], sizes) + local] = old_to_new[old]
        bu = np.flatnonzero(~unit_whole)
        if len(bu):
            places = new_offsets[bu][:, None] + np.arange(3)
            corners[places] = tri_new[units[bu]]
        # each kept triangle's corners at their output places
        new_tc = np.empty_like(tri_new)
        tw = np.flatnonzero(tri_whole)
        if len(tw):
            p_of = poly_of_tri[tw]
            start = new_offsets[unit_of_poly[p_of]]
            new_tc[tw] = start[:, None] + (old_tc[tw] - self.offsets[p_of][:, None])
        tb = np.flatnonzero(~tri_whole)
        if len(tb):
            new_tc[tb] = new_offsets[unit_of_tri[tb]][:, None] + np.arange(3)
        new_poly_src = unit_poly
        src_old_corner = new_corner_old[corners]
        src_poly = new_poly_src

        def pick(index):
            return None if index is None else index[src_old_corner]

        def pick_poly(values):
            return None if values is None else values[src_poly]

        return replace(
            self,
            offsets=np.asarray(new_offsets, dtype=np.int64),
            corner_vertex=new_corner_vertex[corners],
            triangle_corners=new_tc,
            uv_index=pick(self.uv_index),
            normal_index=pick(self.normal_index),
            polygon_material=pick_poly(self.polygon_material),
            polygon_group=pick_poly(self.polygon_group),
        )

    def without_vertices(self, keep: np.ndarray) -> SurfaceAttributes:
        """The same attributes after dropping the vertices not in ``keep`` (a bool mask over
        the vertices; no kept corner may use a dropped vertex)."""
        new_index = np.cumsum(keep) - 1
        return replace(self, corner_vertex=new_index[self.corner_vertex])


def fan_attributes(connectivity: np.ndarray, offsets: np.ndarray, **kwargs) -> SurfaceAttributes:
    """Attributes of polygons that :func:`app.io._polygons.triangulate_polygons` fans: the
    triangle corners are ``(c0, ci, ci+1)`` of each polygon."""
    offsets = np.asarray(offsets, dtype=np.int64)
    sizes = np.diff(offsets)
    n_tri = sizes - 2
    cell = np.repeat(np.arange(len(sizes)), n_tri)
    first = np.cumsum(n_tri) - n_tri
    rank = np.arange(int(n_tri.sum())) - np.repeat(first, n_tri)
    start = offsets[:-1][cell]
    tc = np.stack([start, start + rank + 1, start + rank + 2], axis=1)
    return SurfaceAttributes(offsets, np.asarray(connectivity, dtype=np.int64), tc, **kwargs)


def topology_hash(faces: np.ndarray, n_vertices: int) -> str:
    """``sha256:<hex>`` of a mesh's vertex count and triangles: what landmarks (a triangle
    and barycentric weights each) depend on. Positions are left out, so moving vertices
    (an expression, rounding) keeps the hash; renumbering or retriangulating changes it."""
    h = hashlib.sha256()
    h.update(np.int64(n_vertices).tobytes())
    h.update(np.ascontiguousarray(faces, dtype="<i8").tobytes())
    return "sha256:" + h.hexdigest()
