"""A landmarked test face and a small library, independent of the bundled content.

The MediaPipe canonical face's vertex ``i`` is MediaPipe landmark ``i``, so landmarks can be
placed exactly by vertex id.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from app.core.mesh import TriMesh
from app.model.catalog import default_catalog
from app.model.character import Character
from app.model.landmarks import LandmarkSet, project_to_surface
from app.model.library import library_from_dict

DATA = Path(__file__).resolve().parent / "data" / "meshes"

MEDIAPIPE_IDS = dict(
    tr=10,
    g=9,
    n=168,
    prn=1,
    sn=2,
    ls=0,
    li=17,
    sl=18,
    pg=175,
    gn=152,
    ex_r=33,
    ex_l=263,
    en_r=133,
    en_l=362,
    ps_r=159,
    ps_l=386,
    pi_r=145,
    pi_l=374,
    sci_r=105,
    sci_l=334,
    brm_r=107,
    brm_l=336,
    brl_r=70,
    brl_l=300,
    al_r=129,
    al_l=358,
    ch_r=61,
    ch_l=291,
    chk_r=50,
    chk_l=280,
    zy_r=234,
    zy_l=454,
    go_r=172,
    go_l=397,
    t_r=127,
    t_l=356,
    cph_r=37,
    cph_l=267,
)


def read_obj(path: Path) -> TriMesh:
    verts, faces = [], []
    for line in path.read_text().splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            verts.append([float(x) for x in parts[1:4]])
        elif parts[0] == "f":
            idx = [int(p.split("/")[0]) - 1 for p in parts[1:]]
            for k in range(1, len(idx) - 1):
                faces.append([idx[0], idx[k], idx[k + 1]])
    return TriMesh(np.array(verts), np.array(faces), path.name)


def landmark_points(mesh: TriMesh) -> dict[str, np.ndarray]:
    pts = {k: mesh.vertices[v] for k, v in MEDIAPIPE_IDS.items()}
    pts["sto"] = 0.5 * (mesh.vertices[13] + mesh.vertices[14])  # between the separate lips
    return pts


def make_character(mesh: TriMesh, points: dict[str, np.ndarray], name: str) -> Character:
    codes = list(points)
    sps = project_to_surface(mesh, np.array([points[c] for c in codes]))
    return Character(mesh, LandmarkSet(points=dict(zip(codes, sps, strict=True))), name)


@pytest.fixture(scope="session")
def face_mesh() -> TriMesh:
    return read_obj(DATA / "mediapipe_canonical_face_model.obj")


@pytest.fixture()
def base(face_mesh) -> Character:
    return make_character(face_mesh, landmark_points(face_mesh), "base")


def similarity(points: np.ndarray, scale=2.5, angle=0.7, shift=(3.0, -4.0, 12.0)):
    """A rotation about a tilted axis, a uniform scale and a translation."""
    axis = np.array([0.3, 1.0, 0.2])
    axis /= np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rot = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k
    return scale * np.asarray(points) @ rot.T + np.asarray(shift)


def small_library_doc() -> dict:
    def lm(c):
        return {"landmark": c}

    return {
        "format": "expression-cloning/library",
        "version": 1,
        "name": "test",
        "measures": [
            {"name": "mouth_width", "kind": "distance", "landmarks": ["ch_r", "ch_l"]},
            {"name": "mouth_opening", "kind": "distance", "landmarks": ["ls", "li"]},
            {
                "name": "corner_height_r",
                "kind": "axial",
                "landmarks": ["ch_r", "ex_r"],
                "axis": "y",
            },
            {
                "name": "corner_height_l",
                "kind": "axial",
                "landmarks": ["ch_l", "ex_l"],
                "axis": "y",
            },
            {"name": "corner_path_r", "kind": "tangential", "landmarks": ["ch_r", "zy_r"]},
            {"name": "lip_tilt", "kind": "axis_angle", "landmarks": ["ch_r", "ch_l"], "axis": "x"},
            {"name": "mouth_angle", "kind": "angle", "landmarks": ["ch_r", "sn", "ch_l"]},
            {"name": "corner_level", "kind": "axial", "landmarks": ["ch_r", "ch_l"], "axis": "y"},
            {"name": "brow_height_r", "kind": "axial", "landmarks": ["en_r", "sci_r"], "axis": "y"},
        ],
        "expressions": [
            {
                "name": "smile",
                "steps": 8,
                "zones": [
                    {
                        "id": f"corner_{s}",
                        "centre": lm(f"ch_{s}"),
                        "radius": {"factor": 0.45, "measure": "mouth_width"},
                        "falloff": "smoothstep",
                        "motion": {
                            "type": "line",
                            "direction": {"frame": [sx * 0.5, 0.8, -0.2]},
                            "amount": {"factor": 0.12, "measure": "mouth_width"},
                        },
                        "solve_direction": True,
                    }
                    for s, sx in (("r", -1.0), ("l", 1.0))
                ],
            },
            {
                "name": "jaw_open",
                "steps": 10,
                "zones": [
                    {
                        "id": "jaw",
                        "centre": lm("pg"),
                        "radius": {"factor": 1.2},
                        "falloff": "smoothstep",
                        "motion": {
                            "type": "arc",
                            "pivot": {"midpoint": ["t_r", "t_l"]},
                            "axis": [1, 0, 0],
                            "angle_deg": 15,
                        },
                        "restriction": {
                            "type": "surface",
                            "closer_to": "li",
                            "than": "ls",
                            "within": {"factor": 1.0},
                            "centre": lm("sto"),
                        },
                    }
                ],
            },
            {
                "name": "brow_up_r",
                "steps": 6,
                "zones": [
                    {
                        "id": "brow",
                        "centre": lm("sci_r"),
                        "radius": {"factor": 0.4},
                        "shape": [1.0, 0.7, 1.0],
                        "motion": {
                            "type": "line",
                            "direction": {"away_from": "en_r"},
                            "amount": {"factor": 0.1},
                        },
                    }
                ],
            },
        ],
    }


@pytest.fixture()
def small_library():
    return library_from_dict(small_library_doc(), "test library", default_catalog())
