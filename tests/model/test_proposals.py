"""Assisted landmarking on a model: proposals from picks, symmetry, review, checklist."""

import numpy as np
import pytest

from app.core.errors import InputError
from app.core.mesh import TriMesh
from app.model.landmarks import LandmarkSet, SurfacePoint, project_to_surface
from app.model.proposals import (
    Proposal,
    Review,
    checklist,
    mirror_landmarks,
    mirror_plane,
    propose_from_picks,
    snap_to_midline,
)
from tests.conftest import similarity

FIVE = ["ex_r", "ex_l", "prn", "ch_r", "ch_l"]


def _iod(lms):
    return float(np.linalg.norm(lms["ex_r"].point - lms["ex_l"].point))


def _picks(mesh, truth, codes):
    sps = project_to_surface(mesh, np.array([truth[c] for c in codes]))
    return LandmarkSet(points=dict(zip(codes, sps, strict=True)))


def test_proposals_are_exact_on_a_similar_copy(base):
    """Template and target differ by a similarity: every landmark lands where it belongs."""
    target = TriMesh(similarity(base.mesh.vertices), base.mesh.faces, "moved")
    truth = {c: similarity(sp.point[None])[0] for c, sp in base.landmarks.items()}
    picks = _picks(target, truth, ["ex_r", "ex_l", "prn", "ch_r"])
    props = propose_from_picks(target, picks, base.landmarks)
    assert set(props) == set(base.landmarks) - set(picks)
    iod = _iod(picks)
    for c, p in props.items():
        assert isinstance(p, Proposal) and p.source == "picks"
        assert np.linalg.norm(p.point.point - truth[c]) / iod < 1e-6, c
        assert 0.0 < p.confidence <= 1.0
        corners = target.vertices[target.faces[p.point.triangle]]
        np.testing.assert_allclose(p.point.barycentric @ corners, p.point.point, atol=1e-9)


def _warped(base):
    """The base face stretched and bent: a different face, same topology (known truth)."""
    v = base.mesh.vertices

    def warp(p):
        p = np.asarray(p, dtype=np.float64)
        out = p * np.array([1.25, 0.9, 1.0])
        out[..., 2] += 0.04 * p[..., 0] ** 2 - 0.03 * p[..., 1] ** 2
        return out

    target = TriMesh(warp(v), base.mesh.faces, "warped")
    truth = {c: warp(sp.point) for c, sp in base.landmarks.items()}
    return target, truth


def test_more_picks_give_better_proposals(base):
    target, truth = _warped(base)
    iod = float(np.linalg.norm(truth["ex_r"] - truth["ex_l"]))
    errors = {}
    for codes in (FIVE[:4], FIVE + ["sn"], FIVE + ["sn", "gn", "n"]):
        props = propose_from_picks(target, _picks(target, truth, codes), base.landmarks)
        errors[len(codes)] = np.mean(
            [np.linalg.norm(p.point.point - truth[c]) / iod for c, p in props.items()]
        )
    assert errors[8] < errors[4]
    assert errors[8] < 0.1


def test_proposals_refuse_too_few_or_coplanar_picks(base):
    lms = base.landmarks
    few = LandmarkSet(points={c: lms[c] for c in ("ex_r", "ex_l", "prn")})
    with pytest.raises(InputError, match="at least 4"):
        propose_from_picks(base.mesh, few, lms)
    flat = LandmarkSet(points={c: SurfacePoint(lms[c].point * np.array([1.0, 1, 0])) for c in FIVE})
    with pytest.raises(InputError, match="coplanar"):
        propose_from_picks(base.mesh, flat, lms)


def test_mirror_plane_of_the_symmetric_face(base):
    plane = mirror_plane(base.mesh, base.landmarks)
    assert abs(plane.normal[0]) > np.cos(np.radians(1.0))
    assert plane.normal[0] > 0  # from the subject's right (-x) to the left
    assert abs(plane.offset) / _iod(base.landmarks) < 0.01


def test_mirror_plane_refined_on_the_surface_corrects_a_misplaced_landmark(base):
    lms = base.landmarks.copy()
    moved = lms["ex_l"].point + np.array([0.0, 0.6, 0.0])  # placed 7% iod too high
    lms.set("ex_l", project_to_surface(base.mesh, moved[None])[0])
    rough = mirror_plane(base.mesh, lms, refine=False)
    refined = mirror_plane(base.mesh, lms)
    ideal = np.array([1.0, 0.0, 0.0])
    assert abs(refined.normal @ ideal) > abs(rough.normal @ ideal)
    assert abs(refined.normal @ ideal) > np.cos(np.radians(1.5))


def test_mirror_one_landmark_and_a_whole_side(base):
    lms = base.landmarks
    plane = mirror_plane(base.mesh, lms)
    iod = _iod(lms)
    only_right = LandmarkSet(points={c: sp for c, sp in lms.items() if not c.endswith("_l")})
    one = mirror_landmarks(base.mesh, only_right, plane, codes=["ex_r"])
    assert list(one) == ["ex_l"] and one["ex_l"].source == "mirrored"
    assert np.linalg.norm(one["ex_l"].point.point - lms["ex_l"].point) / iod < 0.02
    side = mirror_landmarks(base.mesh, only_right, plane, side="right")
    assert set(side) == {c for c in lms if c.endswith("_l")}
    for c, p in side.items():
        assert np.linalg.norm(p.point.point - lms[c].point) / iod < 0.05, c
    # partners already placed are left alone unless asked
    assert mirror_landmarks(base.mesh, lms, plane, codes=["ex_r"]) == {}
    assert set(mirror_landmarks(base.mesh, lms, plane, codes=["ex_r"], overwrite=True)) == {"ex_l"}
    with pytest.raises(InputError, match="not placed"):
        mirror_landmarks(base.mesh, only_right, plane, codes=["ex_l"])


def test_snap_midline_landmark_onto_the_plane(base):
    lms = base.landmarks.copy()
    off = lms["prn"].point + np.array([0.5, 0.0, 0.0])
    lms.set("prn", project_to_surface(base.mesh, off[None])[0])
    plane = mirror_plane(base.mesh, base.landmarks)
    snapped = snap_to_midline(base.mesh, lms, plane, codes=["prn"])["prn"]
    assert abs(plane.signed_distance(snapped.point.point)) < 1e-9
    corners = base.mesh.vertices[base.mesh.faces[snapped.point.triangle]]
    np.testing.assert_allclose(snapped.point.barycentric @ corners, snapped.point.point, atol=1e-9)
    assert np.linalg.norm(snapped.point.point - base.landmarks["prn"].point) < 0.3
    with pytest.raises(InputError, match="not a midline"):
        snap_to_midline(base.mesh, lms, plane, codes=["ex_r"])


def _proposal(code, base, conf):
    return Proposal(code, base.landmarks[code], conf, "picks")


def test_review_accept_reject_place_and_immutability(base):
    confirmed = LandmarkSet(points={c: base.landmarks[c] for c in FIVE})
    review = Review(confirmed).with_proposals(
        {
            "sn": _proposal("sn", base, 0.9),
            "gn": _proposal("gn", base, 0.3),
            "ex_r": _proposal("ex_r", base, 0.99),
        }
    )  # never over a confirmed landmark
    assert set(review.proposals) == {"sn", "gn"}
    assert review.is_proposed("sn") and not review.is_confirmed("sn")
    assert review.confidence("ex_r") == 1.0 and review.confidence("gn") == 0.3
    one = review.accept(["sn"])
    assert one.is_confirmed("sn") and set(one.proposals) == {"gn"}
    assert not review.is_confirmed("sn")  # the old state is untouched (undo keeps it)
    some = review.accept_all(min_confidence=0.5)
    assert some.is_confirmed("sn") and some.is_proposed("gn")
    assert set(review.accept_all().confirmed) == set(FIVE) | {"sn", "gn"}
    assert set(review.reject(["gn"]).proposals) == {"sn"}
    dragged = review.place("gn", base.landmarks["pg"])
    assert dragged.confirmed["gn"] == base.landmarks["pg"] and "gn" not in dragged.proposals
    assert set(review.combined()) == set(FIVE) | {"sn", "gn"}
    with pytest.raises(InputError):
        review.accept(["tr"])


def test_review_with_landmarks_and_carrying_again(base):
    confirmed = LandmarkSet(points={c: base.landmarks[c] for c in FIVE})
    review = Review(confirmed).with_proposals(
        {
            "sn": _proposal("sn", base, 0.9),
            "gn": Proposal("gn", base.landmarks["gn"], 0.3, "detected"),
        }
    )
    assert review.carried_codes() == ["sn"]
    moved = review.with_landmarks({"sn": base.landmarks["prn"], "ch_l": None})
    assert moved.confirmed["sn"] == base.landmarks["prn"] and "ch_l" not in moved.confirmed
    assert set(moved.proposals) == {"gn"} and set(review.proposals) == {"sn", "gn"}
    again = review.carried_again(base.mesh, base.landmarks)
    assert again.proposals["gn"] is review.proposals["gn"]  # only those carried from picks
    assert again.proposals["sn"] != review.proposals["sn"]
    assert again.proposals["sn"].source == "picks"
    few = Review(LandmarkSet(points={"ex_r": base.landmarks["ex_r"]}), review.proposals)
    assert few.carried_again(base.mesh, base.landmarks) is few  # too few picks: kept


def test_checklist_names_what_each_expression_lacks(base, small_library):
    lms = base.landmarks.copy()
    lms.remove("sci_r")
    lms.remove("ch_l")
    items = {i.expression: i for i in checklist(small_library, lms)}
    assert list(items) == [e.name for e in small_library.expressions]
    assert "ch_l" in items["smile"].missing and not items["smile"].ready
    assert items["brow_up_r"].missing == ("sci_r",)
    props = {"sci_r": _proposal("sci_r", base, 0.8)}
    items = {i.expression: i for i in checklist(small_library, lms, props)}
    assert items["brow_up_r"].missing == () and items["brow_up_r"].proposed == ("sci_r",)
    assert not items["brow_up_r"].ready
    full = {i.expression: i for i in checklist(small_library, base.landmarks)}
    assert all(i.ready for i in full.values())


def test_snap_to_surface_agrees_with_the_exact_projection(base):
    from app.model.landmarks import snap_to_surface

    rng = np.random.default_rng(4)
    pts = base.mesh.vertices[rng.integers(0, base.mesh.n_vertices, 60)]
    pts = pts + rng.normal(scale=0.3, size=pts.shape)
    fast = snap_to_surface(base.mesh, pts)
    exact = project_to_surface(base.mesh, pts)
    for a, b, p in zip(fast, exact, pts, strict=True):
        assert np.linalg.norm(a.point - p) == pytest.approx(np.linalg.norm(b.point - p), abs=1e-9)


def test_snap_to_surface_near_only_stray_vertices_falls_back_to_the_exact_search(base):
    from app.model.landmarks import SNAP_NEIGHBOURS, snap_to_surface

    # A cloud of vertices on no face far above the mesh: the nearest vertices of a query
    # there have no triangles, and the exact search answers.
    top = base.mesh.vertices.max(axis=0) + 10.0
    cloud = top + np.random.default_rng(1).normal(scale=0.01, size=(SNAP_NEIGHBOURS + 5, 3))
    mesh = TriMesh(np.vstack([base.mesh.vertices, cloud]), base.mesh.faces, "stray")
    q = np.vstack([top, base.mesh.vertices[:3] + 0.01])
    fast = snap_to_surface(mesh, q)
    exact = project_to_surface(mesh, q)
    assert len(fast) == len(q)
    for a, b in zip(fast, exact, strict=True):
        np.testing.assert_allclose(a.point, b.point, atol=1e-9)
        assert 0 <= a.triangle < len(mesh.faces)
