"""Casting pixels back onto a mesh, checked against a brute-force ray cast."""

from pathlib import Path

import numpy as np

from app.detect.backproject import backproject, ray_triangle
from app.detect.camera import Camera
from app.io.meshes import read_mesh

CANONICAL = Path(__file__).parents[1] / "data" / "meshes" / "mediapipe_canonical_face_model.obj"


def _brute_force(camera, pixels, v, f):
    """Every ray against every triangle: the nearest hit."""
    dirs = camera.rays(pixels)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    out = np.full((len(pixels), 3), np.nan)
    for i, d in enumerate(dirs):
        eye = np.broadcast_to(camera.position, a.shape)
        t, _ = ray_triangle(eye, np.broadcast_to(d, a.shape), a, b, c)
        if np.isfinite(t).any():
            out[i] = camera.position + t.min() * d
    return out


def test_backproject_matches_brute_force_and_hits_visible_vertices():
    mesh = read_mesh(CANONICAL)
    centre = mesh.vertices.mean(axis=0)
    cam = Camera.look_at(centre, [0.4, -0.2, 1.0], [0, 1, 0], 50.0, 30.0, 160)
    rng = np.random.default_rng(0)
    pixels = rng.uniform(0, 160, size=(300, 2))
    pts, tri, bary = backproject(cam, pixels, mesh.vertices, mesh.faces)
    ref = _brute_force(cam, pixels, mesh.vertices, mesh.faces)
    np.testing.assert_array_equal(np.isnan(pts[:, 0]), np.isnan(ref[:, 0]))
    hit = np.isfinite(pts[:, 0])
    assert hit.sum() > 50
    np.testing.assert_allclose(pts[hit], ref[hit], atol=1e-9)
    # each hit is on its triangle, as barycentric weights say
    corners = mesh.vertices[mesh.faces[tri[hit]]]
    np.testing.assert_allclose(np.einsum("kc,kcx->kx", bary[hit], corners), pts[hit], atol=1e-9)
    assert (tri[~hit] == -1).all()


def test_backproject_off_image_and_nan_pixels_miss():
    mesh = read_mesh(CANONICAL)
    cam = Camera.look_at(mesh.vertices.mean(axis=0), [0, 0, 1], [0, 1, 0], 50.0, 30.0, 100)
    pts, tri, _ = backproject(
        cam, np.array([[-5.0, 50], [50, 500], [np.nan, 3]]), mesh.vertices, mesh.faces
    )
    assert np.isnan(pts).all() and (tri == -1).all()


def _sphere_with_hole():
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    v, f = np.asarray(s.vertices), np.asarray(s.faces)
    centres = v[f].mean(axis=1)
    return v, f[centres[:, 2] < 0.9]  # an opening around the +z pole


def test_ray_through_an_opening_does_not_land_inside_the_head():
    v, f = _sphere_with_hole()
    cam = Camera.look_at(np.zeros(3), [0, 0, 1], [0, 1, 0], 6.0, 30.0, 200)
    centre_px, _ = cam.project(np.array([[0.0, 0.0, 1.0]]))
    side_px, _ = cam.project(np.array([[0.0, 0.7, 0.71]]))
    # Most of a view sees the outside: a grid over the sphere decides which side that is.
    g = np.linspace(40, 160, 9)
    grid = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    pixels = np.vstack([centre_px, side_px, grid])
    for faces in (f, f[:, ::-1]):  # either winding
        pts, tri, _ = backproject(cam, pixels, v, faces)
        assert np.isnan(pts[0]).all() and tri[0] == -1  # through the hole: a miss
        assert pts[1, 2] > 0.5  # beside it: the front surface
        inside, _, _ = backproject(cam, pixels, v, faces, through_openings=True)
        assert inside[0, 2] < -0.9  # what the ray would have hit: the far inside
