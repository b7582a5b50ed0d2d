"""From MediaPipe's 468 Face Mesh points to our (Farkas) landmark codes.

MediaPipe's landmark ``i`` is vertex ``i`` of its canonical face model, and the bundled base
face is that model, landmarked by hand. So each landmark code is a point on a canonical
triangle: three MediaPipe indices and barycentric weights. A detection places the code at the
same weighted combination of the detected points (in the image) and casts that pixel onto the
mesh. The table is data, ``mediapipe_face.json`` beside this module, holding

- ``canonical``: the 468 canonical vertices (MediaPipe, Apache-2.0), the template of the
  shape gate;
- ``codes``: ``code -> {"ids": [i, j, k], "weights": [a, b, c]}``;
- ``faces``: the canonical face's triangles;
- ``source``: how the table was made.

When the base face's hand-placed landmarks are shipped, :func:`default_table` derives the codes
from them at load time. To freeze such a table into the JSON::

    python -m app.detect.mapping CANONICAL.obj LANDMARKS.json

where ``LANDMARKS.json`` holds landmarks placed on the canonical face (or on the bundled base
face, which is the canonical face opened and subdivided: its points are projected onto the
canonical triangles). Without a landmark file, :data:`FALLBACK_IDS` (one MediaPipe index per
code, read off MediaPipe's published mesh topology) is used.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from app.core.errors import InputError

TABLE_PATH = Path(__file__).with_name("mediapipe_face.json")
N_MESH_POINTS = 468
#: MediaPipe indices of the outer eye corners (subject's right, left): the gate's unit.
EX_R, EX_L = 33, 263

#: One MediaPipe index per code; the subject's right is MediaPipe's "right" (image left).
FALLBACK_IDS = {
    "tr": 10, "g": 9, "n": 168, "prn": 4, "sn": 2, "ls": 0, "sto": 13, "li": 17, "sl": 18,
    "pg": 199, "gn": 152,
    "ex_r": 33, "ex_l": 263, "en_r": 133, "en_l": 362, "ps_r": 159, "ps_l": 386,
    "pi_r": 145, "pi_l": 374, "ch_r": 61, "ch_l": 291, "cph_r": 37, "cph_l": 267,
    "lsl_r": 40, "lsl_l": 270, "lil_r": 91, "lil_l": 321, "al_r": 129, "al_l": 358,
    "sci_r": 105, "sci_l": 334, "os_r": 52, "os_l": 282, "brm_r": 55, "brm_l": 285,
    "brl_r": 46, "brl_l": 276, "zy_r": 234, "zy_l": 454, "go_r": 172, "go_l": 397,
    "chk_r": 50, "chk_l": 280,
}  # fmt: skip


@dataclass(frozen=True)
class MediaPipeTable:
    """The canonical face and the code -> (ids, weights) map."""

    canonical: np.ndarray  # (468, 3)
    ids: dict[str, np.ndarray]  # code -> (3,) int
    weights: dict[str, np.ndarray]  # code -> (3,) float
    source: str

    @property
    def codes(self) -> list[str]:
        return list(self.ids)

    def combine(self, points: np.ndarray, codes=None) -> np.ndarray:
        """Per code, the weighted combination of MediaPipe points ``(468+, d)`` -> ``(k, d)``."""
        codes = self.codes if codes is None else list(codes)
        p = np.asarray(points, dtype=np.float64)
        return np.array([self.weights[c] @ p[self.ids[c]] for c in codes])


def table_from_dict(doc: dict, source: str) -> MediaPipeTable:
    try:
        canonical = np.asarray(doc["canonical"], dtype=np.float64)
        ids = {c: np.asarray(e["ids"], dtype=np.int64) for c, e in doc["codes"].items()}
        weights = {c: np.asarray(e["weights"], dtype=np.float64) for c, e in doc["codes"].items()}
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{source}: not a MediaPipe landmark table ({exc})") from None
    if canonical.shape != (N_MESH_POINTS, 3):
        raise InputError(f"{source}: canonical must be 468 x 3, got {canonical.shape}")
    for c in ids:
        if (
            ids[c].shape != (3,)
            or weights[c].shape != (3,)
            or ids[c].min() < 0
            or ids[c].max() >= N_MESH_POINTS
            or abs(weights[c].sum() - 1) > 1e-6
        ):
            raise InputError(
                f"{source}: codes.{c}: ids must be 3 MediaPipe indices and "
                "weights 3 numbers summing to 1"
            )
    return MediaPipeTable(canonical, ids, weights, str(doc.get("source", "")))


@cache
def default_table() -> MediaPipeTable:
    """The table in use (loaded once).

    When the bundled base face's hand-placed landmarks exist
    (``resources/models/base_face.landmarks.json``; the base face is MediaPipe's canonical face
    opened and subdivided, in the same coordinates), the codes are derived from them, so the
    detector follows the base face's landmarks whenever they are edited; otherwise, or if they
    do not lie on the canonical face, the shipped table is used.
    """
    try:
        doc = json.loads(TABLE_PATH.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(
            f"{TABLE_PATH}: cannot read the MediaPipe landmark table ({exc})"
        ) from None
    table = table_from_dict(doc, str(TABLE_PATH))
    derived = _from_base_landmarks(doc)
    return derived if derived is not None else table


def _from_base_landmarks(doc: dict, path: Path | None = None) -> MediaPipeTable | None:
    """The table derived from landmarks placed on the canonical face (``None`` if unusable):
    the bundled base face's (:func:`app.model.proposals.bundled_template`), or those in the
    landmarks file ``path``."""
    from app.core.resources import DEFAULT_BASE_MESH, landmarks_beside
    from app.model.landmarks import load_landmarks
    from app.model.proposals import bundled_template

    if "faces" not in doc:
        return None
    if path is None:
        path, lms = landmarks_beside(DEFAULT_BASE_MESH), bundled_template()
    else:
        path = Path(path)
        try:
            lms = load_landmarks(path) if path.exists() else None
        except InputError:
            lms = None
    if lms is None:
        return None
    canonical = np.asarray(doc["canonical"], dtype=np.float64)
    iod = float(np.linalg.norm(canonical[EX_R] - canonical[EX_L]))
    points = {c: lms[c].point for c in lms}
    built = build_table(
        canonical,
        np.asarray(doc["faces"]),
        points,
        f"{path.name} (derived)",
        max_distance=0.05 * iod,
    )
    if len(built["codes"]) < 0.8 * len(points):
        return None  # not placed on this face: keep the shipped table
    return table_from_dict(built, str(path))


def build_table(
    canonical_vertices,
    canonical_faces,
    points: dict[str, np.ndarray] | None,
    source: str,
    max_distance: float = np.inf,
) -> dict:
    """The table document: each landmark point projected onto the canonical triangles.

    Parameters
    ----------
    canonical_vertices : (468, 3) float
    canonical_faces : (m, 3) int
    points : dict of code -> (3,) float, optional
        Landmarks on (or very near) the canonical surface; ``None`` uses :data:`FALLBACK_IDS`.
    source : str
    max_distance : float
        Points farther than this from the canonical surface are left out (e.g. an ear
        landmark beyond the face mask).
    """
    from app.core.mesh import TriMesh
    from app.model.landmarks import project_to_surface

    v = np.asarray(canonical_vertices, dtype=np.float64)
    if v.shape != (N_MESH_POINTS, 3):
        raise InputError(f"the canonical face must have 468 vertices, got {len(v)}")
    codes = {}
    if points is None:
        for c, i in FALLBACK_IDS.items():
            codes[c] = {"ids": [i, i, i], "weights": [1.0, 0.0, 0.0]}
    else:
        mesh = TriMesh(v, np.asarray(canonical_faces), "canonical")
        names = list(points)
        sps = project_to_surface(mesh, np.array([points[c] for c in names]))
        for c, sp in zip(names, sps, strict=True):
            if np.linalg.norm(sp.point - np.asarray(points[c])) > max_distance:
                continue
            codes[c] = {
                "ids": [int(i) for i in mesh.faces[sp.triangle]],
                "weights": [round(float(w), 6) for w in sp.barycentric],
            }
            w = np.array(codes[c]["weights"])
            codes[c]["weights"][int(np.argmax(w))] += round(1.0 - float(w.sum()), 6)
    return {
        "format": "expression-cloning/mediapipe-landmark-table",
        "version": 1,
        "source": source,
        "licence": "canonical: MediaPipe canonical_face_model.obj, Apache-2.0, Google LLC",
        "codes": codes,
        "canonical": [[round(float(x), 6) for x in row] for row in v],
        "faces": np.asarray(canonical_faces, dtype=np.int64).tolist(),
    }


def main(argv=None) -> int:
    from app.io.atomic import atomic_write_text
    from app.io.meshes import read_mesh
    from app.model.landmarks import load_landmarks

    argv = sys.argv[1:] if argv is None else argv
    if len(argv) not in (1, 2):
        print(__doc__)
        return 2
    mesh = read_mesh(argv[0])
    points, source = None, f"FALLBACK_IDS on {Path(argv[0]).name}"
    if len(argv) == 2:
        lms = load_landmarks(argv[1])
        points = {c: lms[c].point for c in lms}
        source = f"{Path(argv[1]).name} projected onto {Path(argv[0]).name}"
    doc = build_table(mesh.vertices, mesh.faces, points, source)
    atomic_write_text(TABLE_PATH, json.dumps(doc, indent=None, separators=(",", ":")) + "\n")
    print(f"{TABLE_PATH}: {len(doc['codes'])} codes ({source})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
