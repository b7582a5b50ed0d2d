"""Shared pieces of the mesh readers: polygon and strip triangulation, exact-duplicate welding.

Readers raise :class:`FormatProblem` with just the problem; ``app.io.meshes`` adds the file name
and turns it into a ``MeshError``, so every message has the same ``<file>: <problem>`` shape.
"""

from __future__ import annotations

import numpy as np


class FormatProblem(Exception):
    """What is wrong with a file's content, without the file name (one line, lower case)."""


def _corner_indices(sizes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For cells of ``sizes`` corners, (cell of each output triangle, its rank in the cell)."""
    n_tri = sizes - 2
    cell = np.repeat(np.arange(len(sizes)), n_tri)
    first = np.cumsum(n_tri) - n_tri
    rank = np.arange(int(n_tri.sum())) - np.repeat(first, n_tri)
    return cell, rank


def _check_sizes(sizes: np.ndarray, what: str) -> None:
    short = np.flatnonzero(sizes < 3)
    if len(short):
        i = int(short[0])
        raise FormatProblem(f"{what} {i} has {int(sizes[i])} vertices, at least 3 are needed")


def _cells(connectivity, offsets, what: str):
    """The flat arrays as int64, and for each triangle to make its cell and its rank in it."""
    connectivity = np.asarray(connectivity, dtype=np.int64)
    offsets = np.asarray(offsets, dtype=np.int64)
    sizes = np.diff(offsets)
    _check_sizes(sizes, what)
    cell, rank = _corner_indices(sizes)
    return connectivity, offsets, cell, rank


def triangulate_polygons(
    connectivity: np.ndarray, offsets: np.ndarray, what: str = "polygon"
) -> np.ndarray:
    """Fan-triangulate polygons given in VTK-style flat form.

    Parameters
    ----------
    connectivity : (k,) int
        The polygons' vertex indices, one polygon after the other.
    offsets : (p + 1,) int
        Polygon ``i`` is ``connectivity[offsets[i]:offsets[i + 1]]``; ``offsets[0] == 0``.
    what : str
        How to call a polygon in an error message (e.g. ``"face"``).

    Returns
    -------
    (m, 3) int64
        Triangles ``(c0, ci, ci+1)`` per polygon, in polygon order; a triangle stays itself and
        a quad becomes two triangles. Orientation is kept.

    Raises
    ------
    FormatProblem
        If a polygon has fewer than 3 vertices.
    """
    connectivity, offsets, cell, rank = _cells(connectivity, offsets, what)
    start = offsets[:-1][cell]
    return np.stack(
        [connectivity[start], connectivity[start + rank + 1], connectivity[start + rank + 2]],
        axis=1,
    )


def triangulate_strips(
    connectivity: np.ndarray, offsets: np.ndarray, what: str = "triangle strip"
) -> np.ndarray:
    """Triangles of triangle strips given in VTK-style flat form.

    Parameters
    ----------
    connectivity : (k,) int
    offsets : (s + 1,) int
        As for :func:`triangulate_polygons`.
    what : str
        How to call a strip in an error message.

    Returns
    -------
    (m, 3) int64
        Every odd triangle of a strip has its first two corners swapped so all triangles keep
        the strip's orientation; degenerate triangles (used as strip restarts) are dropped.
    """
    connectivity, offsets, cell, rank = _cells(connectivity, offsets, what)
    start = offsets[:-1][cell] + rank
    a, b, c = connectivity[start], connectivity[start + 1], connectivity[start + 2]
    odd = (rank % 2) == 1
    tri = np.stack([np.where(odd, b, a), np.where(odd, a, b), c], axis=1)
    keep = (tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2])
    return tri[keep]


def weld_exact(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge rows that are exactly equal, keeping the order of first occurrence.

    Parameters
    ----------
    keys : (n, k) float
        What makes two vertices the same (positions, possibly with their morph-target
        positions side by side).

    Returns
    -------
    kept : (u,) int64
        Index of the first occurrence of each distinct row, increasing.
    remap : (n,) int64
        New index of every old vertex: ``keys[kept][remap] == keys``.
    """
    keys = np.asarray(keys)
    if len(keys) == 0:
        return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty(len(first), dtype=np.int64)
    rank[order] = np.arange(len(first))
    return first[order].astype(np.int64), rank[inverse.reshape(-1)]


def float_rows(rows: list[list[str]], width: int, where) -> np.ndarray:
    """(n, width) float64 from rows of number strings; ``where(i)`` names row ``i`` in a
    message about the first unreadable or non-finite coordinate."""
    try:
        values = np.array(rows, dtype=np.float64).reshape(-1, width)
    except ValueError:
        for i, row in enumerate(rows):
            for tok in row:
                try:
                    float(tok)
                except ValueError:
                    raise FormatProblem(f"{where(i)}: bad coordinate {tok!r}") from None
        raise
    finite = np.isfinite(values).all(axis=1)
    if not finite.all():
        i = int(np.flatnonzero(~finite)[0])
        raise FormatProblem(f"{where(i)}: non-finite coordinate ({' '.join(rows[i])})")
    return values
