"""Baked expression previews blended like morph targets (plain numpy, no Qt, no VTK).

Evaluating an expression's zones on a large mesh takes tens of milliseconds or more, which
is too slow for a slider. So each expression is *baked* once into a displacement field
``d_i = expression_i - neutral`` (with its vertex normals), and the preview is the blend
``neutral + sum_i w_i * d_i``, written into a caller's buffer. That is a few multiply-adds
per vertex, so a slider stays smooth on a 100k-vertex mesh. It is the same linear blend a
game engine applies to the GLB morph targets the application exports.

Normals are blended the same way and renormalised, so the renderer does not have to
recompute them for every frame.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from app.deform.geometry import vertex_normals

# A vertex on no (non-degenerate) face faces +z, so every normal the renderer gets is a unit.
_NO_FACE = (0.0, 0.0, 1.0)


class MorphMixer:
    """The neutral shape of one mesh and its baked expression displacements.

    Parameters
    ----------
    neutral : (n, 3) float
        Neutral vertex positions.
    faces : (m, 3) int
        Triangles, used for the normals.
    """

    def __init__(self, neutral: np.ndarray, faces: np.ndarray):
        self.neutral = np.array(neutral, dtype=np.float64)
        if self.neutral.ndim != 2 or self.neutral.shape[1] != 3:
            raise ValueError(f"neutral must be (n, 3), got {self.neutral.shape}")
        self.faces = np.asarray(faces, dtype=np.int64)
        self.neutral_normals = vertex_normals(self.neutral, self.faces, _NO_FACE)
        self._delta: dict[str, np.ndarray] = {}
        self._ndelta: dict[str, np.ndarray] = {}
        self._tmp = np.empty_like(self.neutral)

    @property
    def n_vertices(self) -> int:
        return len(self.neutral)

    def names(self) -> list[str]:
        return list(self._delta)

    def __contains__(self, name: str) -> bool:
        return name in self._delta

    def displacements(self, vertices: np.ndarray, name: str = "shape"):
        """``(d, dn)``: the displacement of a shape and of its unit normals, ``(n, 3)`` each.

        Stores nothing, so it may run in a worker thread.
        """
        v = np.asarray(vertices, dtype=np.float64)
        if v.shape != self.neutral.shape:
            raise ValueError(
                f"morph target {name!r} has shape {v.shape}, the neutral {self.neutral.shape}"
            )
        if not np.isfinite(v).all():
            raise ValueError(f"morph target {name!r} is not finite")
        return v - self.neutral, vertex_normals(v, self.faces, _NO_FACE) - self.neutral_normals

    def store(self, name: str, delta: np.ndarray, normal_delta: np.ndarray) -> None:
        """Keep precomputed displacements (from :meth:`displacements`) as target ``name``."""
        self._delta[name] = delta
        self._ndelta[name] = normal_delta

    def stored(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        return self._delta[name], self._ndelta[name]

    def bake(self, name: str, vertices: np.ndarray) -> None:
        """Store ``vertices`` (the expression at full intensity) as morph target ``name``."""
        self.store(name, *self.displacements(vertices, name))

    def displacement(self, name: str) -> np.ndarray:
        """The baked displacement ``(n, 3)`` of ``name`` (read-only view)."""
        d = self._delta[name].view()
        d.flags.writeable = False
        return d

    def forget(self, name: str | None = None) -> None:
        """Drop one baked target (or all)."""
        if name is None:
            self._delta.clear()
            self._ndelta.clear()
        else:
            self._delta.pop(name, None)
            self._ndelta.pop(name, None)

    def active(self, weights: Mapping[str, float]) -> list[tuple[str, float]]:
        """The baked targets with a non-zero weight, in a fixed order."""
        return [(n, float(w)) for n, w in weights.items() if w != 0.0 and n in self._delta]

    def blend(
        self,
        weights: Mapping[str, float],
        out: np.ndarray | None = None,
        normals_out: np.ndarray | None = None,
    ):
        """``neutral + sum w_i d_i`` (and the blended unit normals).

        Parameters
        ----------
        weights : mapping of name to float
            Targets that are not baked, or have weight 0, are skipped.
        out, normals_out : (n, 3) float64, optional
            Buffers to write into (e.g. the renderer's own arrays), so no array is allocated.

        Returns
        -------
        (vertices, normals) : two (n, 3) float64 arrays (``out`` / ``normals_out`` if given)
        """
        out = np.empty_like(self.neutral) if out is None else out
        nout = np.empty_like(self.neutral) if normals_out is None else normals_out
        active = self.active(weights)
        np.copyto(out, self.neutral)
        np.copyto(nout, self.neutral_normals)
        tmp = self._tmp
        for name, w in active:
            np.multiply(self._delta[name], w, out=tmp)
            out += tmp
            np.multiply(self._ndelta[name], w, out=tmp)
            nout += tmp
        if active:
            norm = np.sqrt(np.einsum("ij,ij->i", nout, nout))
            np.maximum(norm, 1e-12, out=norm)
            nout /= norm[:, None]
        return out, nout
