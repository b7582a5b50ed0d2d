"""Record on the base, clone onto targets: the method end to end on real mesh data."""

from __future__ import annotations

import numpy as np
import pytest

from app.core.errors import InputError
from app.core.mesh import TriMesh
from app.deform.measures import distance
from app.model.cloning import (
    CloneOptions,
    NeutralValues,
    Probe,
    apply_expression,
    clone_expression,
    record_expression,
    record_library,
)

from ..conftest import landmark_points, make_character, similarity


def _loop_subdivide(mesh: TriMesh) -> TriMesh:
    """Midpoint subdivision (new topology, the same surface) without a library."""
    f = mesh.faces
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    uniq, inv = np.unique(edges, axis=0, return_inverse=True)
    mids = 0.5 * (mesh.vertices[uniq[:, 0]] + mesh.vertices[uniq[:, 1]])
    n = len(mesh.vertices)
    e = inv.reshape(3, -1).T + n  # edge-midpoint ids per face: (01, 12, 20)
    a, b, c = f.T
    ab, bc, ca = e.T
    faces = np.concatenate(
        [np.stack(x, axis=1) for x in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))]
    )
    return TriMesh(np.concatenate([mesh.vertices, mids]), faces, "subdivided")


def test_record_stores_ratio_and_difference(base, small_library):
    expr = small_library.expression("smile")
    rep = record_expression(expr, base, small_library)
    rec = rep.expression
    moved = apply_expression(expr, base, small_library)
    # ch_r / ch_l are mesh vertices (MediaPipe 61 / 291): measure the warped mesh itself.
    width_after = distance(moved[61], moved[291])
    width_before = distance(base.mesh.vertices[61], base.mesh.vertices[291])
    assert rec.proportions["mouth_width"] == pytest.approx(width_after / width_before, rel=1e-9)
    assert rec.proportions["mouth_width"] > 1.05  # a smile widens the mouth
    # Angles are stored as differences (radians), and a smile opens the angle at sn.
    assert rec.proportions["mouth_angle"] > 0.02
    assert "mouth_width" in rec.reached and "mouth_angle" in rec.reached
    # The brows are far from the mouth: neither reached nor held.
    assert "brow_height_r" not in rec.reached + rec.held


def test_near_zero_measure_is_refused_not_divided(base, small_library):
    rep = record_expression(small_library.expression("smile"), base, small_library)
    # corner_level: the two corners are at the same height on a symmetric face.
    assert "corner_level" in rep.refused
    assert "corner_level" not in rep.expression.proportions
    assert "about zero" in rep.refused["corner_level"]


def test_clone_onto_similar_copy_reproduces_the_base_exactly(base, small_library, face_mesh):
    """Rules live in the face frame and scale with measures: a rotated, scaled, moved copy
    of the base must receive exactly the transformed expression (after the squeeze guard,
    which a similarity does not change either)."""
    from app.deform.compression import guard_compression

    lib, _ = record_library(small_library, base)
    pts = {c: similarity(p) for c, p in landmark_points(face_mesh).items()}
    moved_mesh = TriMesh(similarity(face_mesh.vertices), face_mesh.faces, "copy")
    target = make_character(moved_mesh, pts, "copy")
    v, f = face_mesh.vertices, face_mesh.faces
    for expr in lib.expressions:
        res = clone_expression(expr, lib, target)
        expected = similarity(guard_compression(v, apply_expression(expr, base, lib), f)[0])
        np.testing.assert_allclose(res.vertices, expected, atol=1e-8 * target.frame.scale)
        assert res.ok, [r.to_dict() for r in res.residuals if not r.ok]
        for r in res.residuals:
            assert abs(r.error) < 1e-6


def test_clone_onto_other_topology_and_shape_meets_tolerance(base, small_library, face_mesh):
    lib, _ = record_library(small_library, base)
    sub = _loop_subdivide(face_mesh)
    stretch = np.array([1.12, 0.93, 1.05])  # a wider, shorter face: proportions must adapt
    target_mesh = TriMesh(sub.vertices * stretch, sub.faces, "other")
    pts = {c: p * stretch for c, p in landmark_points(face_mesh).items()}
    target = make_character(target_mesh, pts, "other")
    assert target.mesh.n_vertices != base.mesh.n_vertices
    res = clone_expression(lib.expression("smile"), lib, target)
    assert res.ok, [r.to_dict() for r in res.residuals if r.role == "reached" and not r.ok]
    initial = max(abs(r.initial - r.stored) for r in res.residuals if r.role == "reached")
    final = max(abs(r.error) for r in res.residuals if r.role == "reached")
    assert final <= initial
    assert res.solve_seconds < 5.0
    # The probe used by the solve agrees with measuring the warped landmarks directly.
    probe = Probe(target, [lib.measure("mouth_width")])
    assert probe.values(probe.points)["mouth_width"] == pytest.approx(
        NeutralValues(target, lib)["mouth_width"]
    )


def test_restriction_keeps_upper_lip_still_while_jaw_opens(base, small_library):
    expr = small_library.expression("jaw_open")
    moved = apply_expression(expr, base, small_library)
    v = base.mesh.vertices
    upper, lower = 13, 14  # MediaPipe inner upper / lower lip
    assert np.linalg.norm(moved[upper] - v[upper]) < 1e-9  # restricted: does not move at all
    assert moved[lower][1] < v[lower][1] - 0.1 * base.frame.scale  # the lower lip drops
    gap_before = distance(v[upper], v[lower])
    gap_after = distance(moved[upper], moved[lower])
    assert gap_after > gap_before + 0.1 * base.frame.scale


def test_intensity_zero_is_neutral_and_scales_motion(base, small_library):
    expr = small_library.expression("brow_up_r")
    np.testing.assert_array_equal(
        apply_expression(expr, base, small_library, 0.0), base.mesh.vertices
    )
    full = apply_expression(expr, base, small_library, 1.0) - base.mesh.vertices
    half = apply_expression(expr, base, small_library, 0.5) - base.mesh.vertices
    assert 0.3 * np.abs(full).max() < np.abs(half).max() < 0.7 * np.abs(full).max()


def test_missing_landmark_names_it(base, small_library, face_mesh):
    pts = landmark_points(face_mesh)
    del pts["ch_l"]
    target = make_character(face_mesh, pts, "incomplete")
    lib, _ = record_library(small_library, base)
    with pytest.raises(InputError, match="ch_l"):
        clone_expression(lib.expression("smile"), lib, target)


def test_unrecorded_expression_cannot_be_cloned(base, small_library):
    with pytest.raises(InputError, match="record"):
        clone_expression(small_library.expression("smile"), small_library, base)


def test_a_radius_that_is_not_positive_on_the_target_names_the_zone(base, small_library, face_mesh):
    """A radius written in a signed measure (mouth corner below the eye corner) on a target
    whose landmarks turn that measure round is a named error, not a warp of nonsense, when the
    rules are evaluated on the target (carried by the landmark map, the radius is the base's)."""
    import dataclasses

    from app.model.rules import Scaled

    lib, _ = record_library(small_library, base)
    expr = lib.expression("smile")
    zone = dataclasses.replace(expr.zones[0], radius=Scaled(0.3, "corner_height_r"))
    expr = dataclasses.replace(expr, zones=(zone, *expr.zones[1:]))
    apply_expression(expr, base, lib)  # fine on the base
    pts = landmark_points(face_mesh)
    pts["ch_r"] = pts["ex_r"] + 0.3 * (pts["n"] - pts["sn"])  # the corner above the eye
    target = make_character(face_mesh, pts, "odd")
    with pytest.raises(InputError, match=rf"zone '{zone.id}'.*corner_height_r.*odd"):
        apply_expression(expr, target, lib, options=CloneOptions(placement="rules"))


def test_the_jobs_count_folded_and_intersecting_triangles_into_the_report(
    base, small_library, face_mesh
):
    """A clone from the jobs carries its folds and crossings (a bare clone does not: None),
    the counts are the surface check's, and the report says them per expression."""
    from app.deform.geometry import creased_faces
    from app.jobs import TargetResult, clone_to_target
    from app.model.cloning import check_surface, surface_damage

    lib, _ = record_library(small_library, base)
    pts = {c: similarity(p) for c, p in landmark_points(face_mesh).items()}
    target = make_character(TriMesh(similarity(face_mesh.vertices), face_mesh.faces), pts, "t")
    job = clone_to_target(lib, target)
    for expr, res in zip(lib.expressions, job.clones, strict=True):
        bare = clone_expression(expr, lib, target)
        assert bare.folded_triangles is None and bare.intersecting_triangles is None
        counted = surface_damage(target, res.vertices)
        assert (res.folded_triangles, res.intersecting_triangles, res.crossings_at_openings) == (
            counted
        )
        assert check_surface(bare, target).folded_triangles == counted[0]
    # a face pushed through itself is counted: the upper half moved down through the lower
    v = target.mesh.vertices.copy()
    upper = v[:, 1] > np.median(v[:, 1])
    v[upper] -= target.frame.axis("y") * 0.5 * target.frame.scale
    folded, crossing, _ = surface_damage(target, v)
    assert crossing > 0 and folded == int(
        creased_faces(target.mesh.vertices, v, target.mesh.faces).sum()
    )
    doc = TargetResult(target, job.clones).report()
    for e, res in zip(doc["expressions"], job.clones, strict=True):
        assert e["folded_triangles"] == res.folded_triangles
        assert e["intersecting_triangles"] == res.intersecting_triangles
