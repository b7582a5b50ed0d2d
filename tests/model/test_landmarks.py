"""Landmark sets: surface points, closest-point projection, reprojection and the JSON document."""

from __future__ import annotations

import copy
import json
import os

import jsonschema
import numpy as np
import pytest

from app.core.errors import DocumentError, InputError
from app.core.mesh import TriMesh
from app.model.catalog import default_catalog
from app.model.landmarks import (
    LANDMARKS_SCHEMA,
    LandmarkSet,
    SurfacePoint,
    landmarks_from_dict,
    landmarks_to_dict,
    load_landmarks,
    project_to_surface,
    reproject,
    save_landmarks,
)


def bumpy_grid(n=25, seed=0) -> TriMesh:
    """A jittered, bumpy height field: irregular triangles, both diagonal orientations."""
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.linspace(-1, 1, n), np.linspace(-1, 1, n))
    x = x + rng.uniform(-0.3, 0.3, x.shape) / n
    y = y + rng.uniform(-0.3, 0.3, y.shape) / n
    z = 0.3 * np.sin(3 * x) * np.cos(2 * y) + 0.05 * rng.normal(size=x.shape)
    v = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    faces = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = i * n + j, i * n + j + 1, (i + 1) * n + j, (i + 1) * n + j + 1
            if (i + j) % 2:
                faces += [[a, b, d], [a, d, c]]
            else:
                faces += [[a, b, c], [b, d, c]]
    return TriMesh(v, np.array(faces), "grid.obj")


def reference_closest(p, mesh):
    """Closest surface point by the obvious method: every triangle, plane or edges."""
    tri = mesh.vertices[mesh.faces]
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    n = np.cross(b - a, c - a)
    area2 = np.linalg.norm(n, axis=1)
    ok = area2 > 0
    n[ok] /= area2[ok, None]
    q = p - np.einsum("ij,ij->i", p - a, n)[:, None] * n  # projection onto each plane

    def sub_area(u, v, w):
        return np.einsum("ij,ij->i", np.cross(v - u, w - u), n)

    # signed barycentric weights of the projection
    wa, wb, wc = sub_area(q, b, c), sub_area(a, q, c), sub_area(a, b, q)
    inside = ok & (wa >= 0) & (wb >= 0) & (wc >= 0)
    cands = [np.where(inside[:, None], q, np.inf)]
    for u, v in ((a, b), (b, c), (c, a)):
        d = v - u
        dd = np.einsum("ij,ij->i", d, d)
        t = np.clip(np.einsum("ij,ij->i", p - u, d) / np.where(dd > 0, dd, 1), 0, 1)
        cands.append(u + t[:, None] * d)
    cands = np.stack(cands)  # (4, m, 3)
    dist = np.linalg.norm(cands - p, axis=2)
    dist[~np.isfinite(dist)] = np.inf
    k, t = np.unravel_index(np.argmin(dist), dist.shape)
    return cands[k, t], dist[k, t]


def random_set(catalog, seed=1) -> LandmarkSet:
    rng = np.random.default_rng(seed)
    ls = LandmarkSet(catalog)
    for i, code in enumerate(catalog.codes[::3]):
        if i % 4 == 3:
            ls.set(code, SurfacePoint(rng.normal(size=3) * 1e3))  # a free point
            continue
        bary = rng.dirichlet([1, 1, 1])
        ls.set(code, SurfacePoint(rng.normal(size=3) / 7, int(rng.integers(0, 1000)), bary))
    ls.set("n", SurfacePoint([0.1 + 0.2, 1e-300, -5e-324], 3, [1 / 3, 1 / 3, 1 / 3]))
    return ls


# --- SurfacePoint / LandmarkSet ---------------------------------------------------------------


def test_surface_point_validates_and_is_immutable():
    sp = SurfacePoint([1, 2, 3], 4, [0.2, 0.3, 0.5])
    assert sp.point.dtype == np.float64 and sp.triangle == 4
    with pytest.raises(ValueError):
        sp.point[0] = 9.0
    with pytest.raises(ValueError, match="shape"):
        SurfacePoint([1, 2])
    with pytest.raises(ValueError, match="finite"):
        SurfacePoint([1, np.nan, 3])
    with pytest.raises(ValueError, match="together"):
        SurfacePoint([1, 2, 3], 4)
    with pytest.raises(ValueError, match="sum to 1"):
        SurfacePoint([1, 2, 3], 4, [0.5, 0.5, 0.5])
    with pytest.raises(ValueError, match="negative"):
        SurfacePoint([1, 2, 3], 4, [-0.5, 0.5, 1.0])
    with pytest.raises(ValueError, match=">= 0"):
        SurfacePoint([1, 2, 3], -1, [0, 0, 1])


def test_surface_point_copies_its_input():
    p = np.array([1.0, 2.0, 3.0])
    sp = SurfacePoint(p)
    p[0] = 7
    assert sp.point[0] == 1.0


def test_landmark_set_is_ordered_by_catalog_and_checks_codes():
    cat = default_catalog()
    ls = LandmarkSet(cat)
    later, earlier = cat.codes[10], cat.codes[2]
    ls.set(later, SurfacePoint([1, 0, 0]))
    ls.set(earlier, SurfacePoint([0, 1, 0]))
    assert list(ls) == [earlier, later]
    np.testing.assert_array_equal(ls.points(), [[0, 1, 0], [1, 0, 0]])
    np.testing.assert_array_equal(ls.points([later]), [[1, 0, 0]])
    assert ls.missing([later, "ex_r", earlier, "ex_l"]) == ["ex_r", "ex_l"]
    assert len(ls.missing()) == len(cat) - 2
    with pytest.raises(InputError, match="ex_r, ex_l"):
        ls.points(["ex_r", later, "ex_l"])
    with pytest.raises(InputError, match="unknown landmark code 'zz'"):
        ls.set("zz", SurfacePoint([0, 0, 0]))
    with pytest.raises(TypeError):
        ls.set("ex_r", [0, 0, 0])
    assert ls.points([]).shape == (0, 3)


def test_copy_remove_and_equality():
    ls = random_set(default_catalog())
    dup = ls.copy()
    assert dup == ls and dup is not ls
    removed = dup.remove("n")
    assert removed == ls["n"] and "n" not in dup and "n" in ls
    assert dup != ls
    with pytest.raises(KeyError):
        dup.remove("n")


# --- projection ---------------------------------------------------------------------------------


def test_project_to_surface_matches_brute_force():
    mesh = bumpy_grid()
    rng = np.random.default_rng(5)
    q = np.column_stack(
        [rng.uniform(-1.3, 1.3, 60), rng.uniform(-1.3, 1.3, 60), rng.uniform(-0.8, 0.8, 60)]
    )
    result = project_to_surface(mesh, q)
    assert len(result) == len(q)
    for p, sp in zip(q, result, strict=True):
        ref_point, ref_dist = reference_closest(p, mesh)
        dist = np.linalg.norm(sp.point - p)
        assert dist == pytest.approx(ref_dist, abs=1e-12)
        np.testing.assert_allclose(sp.point, ref_point, atol=1e-9)
        # no vertex is closer than the projection
        assert dist <= np.min(np.linalg.norm(mesh.vertices - p, axis=1)) + 1e-15
        # the stored triangle and weights give back the point
        corners = mesh.vertices[mesh.faces[sp.triangle]]
        np.testing.assert_allclose(sp.barycentric @ corners, sp.point, atol=1e-15)
        assert sp.barycentric.min() >= 0 and sp.barycentric.sum() == pytest.approx(1, abs=1e-15)


def test_points_on_the_surface_project_to_themselves():
    mesh = bumpy_grid()
    rng = np.random.default_rng(9)
    tri = rng.integers(0, len(mesh.faces), 30)
    bary = rng.dirichlet([2, 2, 2], 30)
    on = np.einsum("kc,kcx->kx", bary, mesh.vertices[mesh.faces[tri]])
    result = project_to_surface(mesh, on)
    np.testing.assert_allclose([sp.point for sp in result], on, atol=1e-12)


def test_projection_ignores_stray_vertices_and_degenerate_faces():
    base = bumpy_grid(8)
    # a vertex on no face, right where we query; and a zero-area face
    v = np.vstack([base.vertices, [[0.0, 0.0, 5.0]]])
    f = np.vstack([base.faces, [[0, 0, 0]]])
    mesh = TriMesh(v, f)
    q = np.array([[0.0, 0.0, 5.01], [base.vertices[0, 0], base.vertices[0, 1], 2.0]])
    result = project_to_surface(mesh, q)
    for p, sp in zip(q, result, strict=True):
        _, ref_dist = reference_closest(p, base)
        assert np.linalg.norm(sp.point - p) == pytest.approx(ref_dist, abs=1e-12)
        assert np.all(np.isfinite(sp.barycentric))


def test_project_to_surface_checks_input():
    mesh = bumpy_grid(5)
    assert project_to_surface(mesh, np.empty((0, 3))) == []
    with pytest.raises(ValueError, match="shape"):
        project_to_surface(mesh, np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        project_to_surface(mesh, [[0, 0, np.inf]])


def test_reproject_follows_moved_vertices():
    mesh = bumpy_grid()
    rng = np.random.default_rng(3)
    cat = default_catalog()
    ls = LandmarkSet(cat)
    q = rng.uniform(-0.9, 0.9, (5, 3))
    for code, sp in zip(
        ["ex_r", "ex_l", "n", "prn", "sn"], project_to_surface(mesh, q), strict=True
    ):
        ls.set(code, sp)
    ls.set("g", SurfacePoint([9.0, 9.0, 9.0]))  # free: nothing to follow
    before = ls.copy()

    # same mesh: the points come back unchanged
    same = reproject(mesh, ls)
    for code in ls:
        np.testing.assert_allclose(same[code].point, ls[code].point, atol=1e-15)

    moved = mesh.with_vertices(mesh.vertices + rng.normal(scale=0.05, size=mesh.vertices.shape))
    out = reproject(moved, ls)
    assert ls == before  # input not changed
    for code in ["ex_r", "ex_l", "n", "prn", "sn"]:
        sp = out[code]
        assert sp.triangle == ls[code].triangle
        np.testing.assert_array_equal(sp.barycentric, ls[code].barycentric)
        expected = ls[code].barycentric @ moved.vertices[moved.faces[sp.triangle]]
        np.testing.assert_allclose(sp.point, expected, atol=1e-15)
        assert not np.allclose(sp.point, ls[code].point)
    assert out["g"] == ls["g"]

    small = TriMesh(mesh.vertices, mesh.faces[:1], "small.obj")
    with pytest.raises(InputError, match="small.obj"):
        reproject(small, ls)


# --- the document -------------------------------------------------------------------------------


def test_schema_is_a_valid_schema():
    jsonschema.Draft202012Validator.check_schema(LANDMARKS_SCHEMA)


def test_json_round_trip_is_exact(tmp_path):
    cat = default_catalog()
    ls = random_set(cat)
    path = tmp_path / "face.landmarks.json"
    save_landmarks(path, ls, mesh_name="face.obj")
    back = load_landmarks(path, cat)
    assert back == ls
    for code in ls:
        assert back[code].point.tobytes() == ls[code].point.tobytes()
        if ls[code].triangle is not None:
            assert back[code].barycentric.tobytes() == ls[code].barycentric.tobytes()
    assert list(back) == list(ls)
    assert back.mesh_name == "face.obj"
    # saving what was loaded writes the same bytes
    again = tmp_path / "again.json"
    save_landmarks(again, back)
    assert again.read_bytes() == path.read_bytes()
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_dict_form_embeds_in_a_project():
    ls = random_set(default_catalog())
    doc = {"project": {"landmarks": landmarks_to_dict(ls)}}
    text = json.dumps(doc)
    back = landmarks_from_dict(json.loads(text)["project"]["landmarks"], "project.json")
    assert back == ls
    assert "mesh" not in doc["project"]["landmarks"]


def _good_doc():
    return {
        "format": "expression-cloning/landmarks",
        "version": 1,
        "mesh": "grid.obj",
        "landmarks": {
            "ex_r": {"point": [0.1, 0.2, 0.3], "triangle": 4, "barycentric": [0.2, 0.3, 0.5]},
            "n": {"point": [0.0, 0.5, 0.1], "triangle": 7, "barycentric": [1.0, 0.0, 0.0]},
            "prn": {"point": [0.0, 0.0, 1.0]},
        },
    }


def _set(doc, path, value):
    node = doc
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value


LM = ["landmarks"]
BAD_CASES = [
    # (edit, expected JSON path, words in the problem)
    (
        lambda d: d["landmarks"].__setitem__("xx_r", {"point": [0, 0, 0]}),
        "$.landmarks.xx_r",
        "unknown landmark code",
    ),
    (
        lambda d: _set(d, [*LM, "n", "point", 1], float("nan")),
        "$.landmarks.n.point[1]",
        "not finite",
    ),
    (
        lambda d: _set(d, [*LM, "ex_r", "barycentric", 2], float("inf")),
        "$.landmarks.ex_r.barycentric[2]",
        "not finite",
    ),
    (
        lambda d: _set(
            d,
            [
                *LM,
                "ex_r",
                "triangle",
            ],
            10_000,
        ),
        "$.landmarks.ex_r.triangle",
        "does not exist",
    ),
    (
        lambda d: _set(d, [*LM, "n", "barycentric"], [0.5, 0.5, 0.1]),
        "$.landmarks.n.barycentric",
        "sum to 1",
    ),
    (
        lambda d: _set(d, [*LM, "n", "barycentric"], [1.2, -0.2, 0.0]),
        "$.landmarks.n.barycentric",
        "negative",
    ),
    (lambda d: _set(d, [*LM, "n", "point"], [0.0, 1.0]), "$.landmarks.n.point", ""),
    (lambda d: _set(d, [*LM, "n", "point", 0], "zero"), "$.landmarks.n.point[0]", ""),
    (lambda d: d["landmarks"]["n"].pop("barycentric"), "$.landmarks.n", "barycentric"),
    (lambda d: _set(d, [*LM, "n", "triangle"], -1), "$.landmarks.n.triangle", ""),
    (lambda d: _set(d, [*LM, "n", "triangle"], 1.5), "$.landmarks.n.triangle", ""),
    (lambda d: _set(d, [*LM, "n", "colour"], "red"), "$.landmarks.n", "colour"),
    (lambda d: d["landmarks"]["n"].pop("point"), "$.landmarks.n", "point"),
    (lambda d: _set(d, ["format"], "expression-cloning/library"), "$.format", ""),
    (lambda d: _set(d, ["version"], 2), "$.version", "newer"),
    (lambda d: _set(d, ["landmarks"], []), "$.landmarks", ""),
    (lambda d: _set(d, ["mesh"], 3), "$.mesh", ""),
    (lambda d: d.pop("format"), "$", "format"),
]


@pytest.mark.parametrize(("edit", "path", "words"), BAD_CASES)
def test_bad_document_names_the_path_and_loads_nothing(tmp_path, edit, path, words):
    mesh = bumpy_grid(5)  # 32 triangles
    good = tmp_path / "good.json"
    good.write_text(json.dumps(_good_doc()), encoding="utf-8")
    current = load_landmarks(good, mesh=mesh)
    snapshot = current.copy()

    doc = copy.deepcopy(_good_doc())
    edit(doc)
    bad = tmp_path / "bad.json"
    text = json.dumps(doc)  # writes NaN / Infinity literals, which Python's reader accepts
    bad.write_text(text, encoding="utf-8")
    with pytest.raises(DocumentError) as info:
        load_landmarks(bad, mesh=mesh)
    err = info.value
    assert err.path == path
    assert words in err.problem
    assert str(err).startswith(f"{bad}: {path}: ")
    # nothing changed: the set in use and both files are as they were
    assert current == snapshot
    assert bad.read_text(encoding="utf-8") == text
    assert load_landmarks(good, mesh=mesh) == snapshot


def test_triangle_range_is_only_checked_against_a_given_mesh(tmp_path):
    doc = _good_doc()
    doc["landmarks"]["ex_r"]["triangle"] = 10_000
    assert landmarks_from_dict(doc, "x")["ex_r"].triangle == 10_000


def test_unreadable_file(tmp_path):
    with pytest.raises(DocumentError) as info:
        load_landmarks(tmp_path / "none.json")
    assert info.value.path == "$"
    (tmp_path / "broken.json").write_text('{"format": ', encoding="utf-8")
    with pytest.raises(DocumentError, match="not valid JSON"):
        load_landmarks(tmp_path / "broken.json")


def test_failed_save_keeps_the_old_file(tmp_path, monkeypatch):
    ls = random_set(default_catalog())
    path = tmp_path / "face.json"
    save_landmarks(path, ls)
    old = path.read_bytes()

    def refuse(src, dst):
        raise OSError(28, "No space left on device")

    import app.io.atomic

    monkeypatch.setattr(app.io.atomic.os, "replace", refuse)
    ls.remove("n")
    with pytest.raises(InputError, match="No space left"):
        save_landmarks(path, ls)
    assert path.read_bytes() == old
    assert sorted(os.listdir(tmp_path)) == ["face.json"]


def test_vertex_faces_and_faces_around():
    mesh = bumpy_grid(5)
    indptr, faces = mesh.vertex_faces
    for v in range(mesh.n_vertices):  # each vertex's run lists exactly the faces using it
        around = set(faces[indptr[v] : indptr[v + 1]].tolist())
        assert around == set(np.flatnonzero((mesh.faces == v).any(axis=1)).tolist())
    picked = [3, 7, 3, 12]
    got = mesh.faces_around(picked)
    want = np.concatenate([faces[indptr[v] : indptr[v + 1]] for v in picked])
    np.testing.assert_array_equal(got, want)
    assert len(mesh.faces_around([])) == 0
    edges = np.concatenate([mesh.faces[:, [0, 1]], mesh.faces[:, [1, 2]], mesh.faces[:, [2, 0]]])
    lengths = np.linalg.norm(mesh.vertices[edges[:, 0]] - mesh.vertices[edges[:, 1]], axis=1)
    assert mesh.longest_edge == pytest.approx(lengths.max())
