"""Which side of an opening a vertex is on (the surface restriction of lips and lids)."""

from __future__ import annotations

import numpy as np

from app.core.mesh import TriMesh
from app.model.rules import Restriction

from ..conftest import make_character
from ..deform.test_features import slit_sheet


def _sheet_character(li_y: float, ls_y: float = 0.53):
    v, f, corners, upper, lower = slit_sheet()
    mesh = TriMesh(v, f, "sheet")
    pts = {"ls": np.array([0.5, ls_y, 0.0]), "li": np.array([0.5, li_y, 0.0])}
    return make_character(mesh, pts, "sheet"), corners, upper, lower


def test_a_lower_lip_is_wholly_lower_wherever_li_sits():
    """li far down the chin, ls just above the slit (Suzanne's landmarks): measured from the
    landmarks alone, the lower margin is nearer ls than li. Measured from the margins
    it is wholly the lower side, and at the corners and far away the landmarks' field is
    kept."""
    char, corners, upper, lower = _sheet_character(li_y=0.12)
    landmarks_only = char._side_from(char._distance_to("li"), char._distance_to("ls"))
    middle = lambda ids: ids[len(ids) // 4 : -(len(ids) // 4)]  # noqa: E731
    assert landmarks_only[middle(lower)].max() < 0.0  # the case mended: the wrong side
    q = char.surface_side("li", "ls")
    assert q[middle(lower)].min() > 0.3 and q[lower].max() == 1.0
    assert q[middle(upper)].max() < -0.3 and q[upper].min() == -1.0
    # a corner is as far from both margins: there the landmarks decide, as before
    np.testing.assert_allclose(q[list(corners)], landmarks_only[list(corners)])
    far = np.linalg.norm(char.mesh.vertices - [0.5, 0.0, 0.0], axis=1) < 0.06
    assert np.all(q[far] > 0.5)
    # the restriction built on it: a softness of 0.3 moves the whole middle of the lower lip
    res = Restriction("surface", ("li", "ls"), softness=0.3)
    w = char.restriction_weight(
        res, char.mesh.vertices, {}, vertex_ids=np.arange(char.mesh.n_vertices)
    )
    assert w[middle(lower)].min() == 1.0 and w[middle(upper)].max() == 0.0
    assert w[corners[0]] < 1.0


def test_without_an_opening_between_them_the_landmarks_decide():
    """A landmark pair with no opening between them (both below the slit, the straight way
    between them over the surface) keeps the distances from the landmarks themselves; the
    slit beside them and the sheet's rim are not taken for their opening."""
    char, *_ = _sheet_character(li_y=0.05, ls_y=0.3)
    assert char.opening_margins("li", "ls") is None
    np.testing.assert_array_equal(
        char.surface_side("li", "ls"),
        char._side_from(char._distance_to("li"), char._distance_to("ls")),
    )


def test_sides_searched_only_as_far_as_asked_are_the_whole_fields(monkeypatch):
    """What meshes above ``BOUNDED_ABOVE`` vertices do (here forced on the bundled models):
    the sides of every surface restriction of the default library, asked at a few vertices
    near the landmarks and at every vertex, equal the sides from the whole distance fields;
    the search stops short of the whole mesh when the vertices asked are near."""
    import app.model.character as character
    from app.core.resources import MODELS
    from app.jobs import load_character, load_default_or

    lib = load_default_or(None)
    pairs = {
        z.restriction.landmarks
        for e in lib.expressions
        for z in e.zones
        if z.restriction is not None and z.restriction.kind == "surface"
    }
    assert len(pairs) >= 2
    stopped_short = 0
    for model in ("base_face", "suzanne", "cat_head"):
        whole = load_character(MODELS / f"{model}.obj")
        monkeypatch.setattr(character, "BOUNDED_ABOVE", 0)
        part = load_character(MODELS / f"{model}.obj")
        for a, b in pairs:
            ref = whole.surface_side(a, b)
            near = np.flatnonzero(
                np.linalg.norm(part.mesh.vertices - part.point(a), axis=1) < 0.3 * part.frame.scale
            )
            np.testing.assert_array_equal(part.surface_side_at(a, b, near), ref[near])
            limit = part._bounded[("distance", a)][0]
            stopped_short += bool(np.isfinite(limit))
            every = np.arange(part.mesh.n_vertices)
            np.testing.assert_array_equal(part.surface_side_at(a, b, every), ref)
        monkeypatch.setattr(character, "BOUNDED_ABOVE", 100_000)
    assert stopped_short >= 3
