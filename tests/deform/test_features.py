"""Surface features the landmark rules use: rays, sections, openings, thin plates."""

import numpy as np

from app.deform.features import line_hits, plane_section_points, slit_margins, thin_vertices
from app.deform.geometry import boundary_loops, edges, vertex_normals


def _box(size=(1.0, 1.0, 1.0), n=6):
    """A closed axis-aligned box centred at the origin, each face an n x n grid, outward."""
    sx, sy, sz = np.asarray(size, float) / 2.0
    verts, faces = [], []

    def face(origin, du, dv):
        base = len(verts)
        for i in range(n + 1):
            for j in range(n + 1):
                verts.append(origin + du * i / n + dv * j / n)
        for i in range(n):
            for j in range(n):
                a = base + i * (n + 1) + j
                b, c, d = a + (n + 1), a + 1, a + n + 2
                faces.extend([(a, b, d), (a, d, c)])

    x, y, z = np.eye(3)
    face(np.array([-sx, -sy, sz]), 2 * sx * x, 2 * sy * y)  # +z
    face(np.array([-sx, sy, -sz]), 2 * sx * x, -2 * sy * y)  # -z
    face(np.array([sx, -sy, -sz]), 2 * sy * y, 2 * sz * z)  # +x
    face(np.array([-sx, -sy, -sz]), 2 * sz * z, 2 * sy * y)  # -x
    face(np.array([-sx, sy, -sz]), 2 * sz * z, 2 * sx * x)  # +y
    face(np.array([-sx, -sy, -sz]), 2 * sx * x, 2 * sz * z)  # -y
    v = np.array(verts)
    # weld the shared edges
    key, inverse = np.unique(np.round(v, 9), axis=0, return_inverse=True)
    f = inverse.reshape(-1)[np.array(faces)]
    return key, f


def test_box_is_closed_and_outward():
    v, f = _box()
    assert boundary_loops(f) == []
    vn = vertex_normals(v, f)
    assert np.all(np.einsum("ij,ij->i", vn, v) > 0)  # outward everywhere
    assert len(edges(f)) == 3 * len(f) // 2  # closed: every edge on two triangles


def test_line_hits_both_sides_of_a_box():
    v, f = _box((2.0, 1.0, 1.0))
    s, tri = line_hits(v, f, np.array([0.0, 0.1, 0.2]), np.array([1.0, 0.0, 0.0]))
    # a hit may be reported once per triangle sharing an edge; the distinct values are the sides
    np.testing.assert_allclose(np.unique(np.round(s, 9)), [-1.0, 1.0])
    assert len(tri) == len(s)
    s, _ = line_hits(v, f, np.array([0.0, 3.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    assert len(s) == 0  # passes above the box


def test_plane_section_of_a_box_is_its_outline():
    v, f = _box()
    pts = plane_section_points(v, f, np.array([0.0, 0.0, 1.0]), 0.05)
    np.testing.assert_allclose(pts[:, 2], 0.05, atol=1e-12)
    assert np.all(np.isclose(np.max(np.abs(pts[:, :2]), axis=1), 0.5))  # on the box's sides
    assert len(plane_section_points(v, f, np.array([0.0, 0.0, 1.0]), 2.0)) == 0


def test_plane_section_through_vertices_does_not_depend_on_rounding():
    v, f = _box()
    through = plane_section_points(v, f, np.array([1.0, 0.0, 0.0]), 0.0)  # a row of vertices
    nudged = plane_section_points(v, f, np.array([1.0, 0.0, 0.0]), 1e-13)
    assert len(through) == len(nudged) > 0
    np.testing.assert_allclose(
        np.sort(through[:, 1] + 10 * through[:, 2]),
        np.sort(nudged[:, 1] + 10 * nudged[:, 2]),
        atol=1e-9,
    )


def test_boundary_loops_of_an_open_box():
    v, f = _box()
    keep = ~np.all(v[f][:, :, 2] > 0.49, axis=1)  # remove the +z face: one opening
    loops = boundary_loops(f[keep])
    assert len(loops) == 1
    assert np.all(np.isclose(v[loops[0], 2], 0.5))
    assert len(loops[0]) == 4 * 6  # the rim of a 6 x 6 face


def test_thin_plate_is_found_and_a_thick_block_is_not():
    for size, thin in (((1.0, 1.0, 0.05), True), ((1.0, 1.0, 1.0), False)):
        v, f = _box(size, n=8)
        vn = vertex_normals(v, f)
        flags = thin_vertices(v, vn, np.arange(len(v)), 0.1)
        big_faces = np.abs(v[:, 2]) > 0.02  # the vertices on the two large faces
        if thin:
            assert flags[big_faces].mean() > 0.9
        else:
            assert not flags.any()


def test_thin_plate_on_a_dense_mesh_with_subsampled_partners():
    v, f = _box((1.0, 1.0, 0.2), n=24)  # ~3500 vertices: the partners are subsampled
    vn = vertex_normals(v, f)
    flags = thin_vertices(v, vn, np.arange(len(v)), 0.3)
    full = thin_vertices(v, vn, np.arange(len(v)), 0.3, max_partners=len(v))
    plate = np.abs(v[:, 2]) > 0.09
    assert flags[plate].mean() > 0.8  # all but the vertices at the rim, whose normals turn
    assert flags[plate].mean() >= 0.98 * full[plate].mean()


def slit_sheet(n: int = 20, slit: tuple[int, int] = (6, 14)):
    """A flat n x n grid in [0, 1]^2 (z = 0) cut open along the middle row between columns
    ``slit``: the faces below the cut use copies of its inner vertices. Returns the vertices,
    faces, the two corner ids and the upper and lower inner ids of the cut."""
    xs = np.linspace(0.0, 1.0, n + 1)
    v = np.array([(x, y, 0.0) for y in xs for x in xs])
    idx = lambda i, j: j * (n + 1) + i  # noqa: E731  column i, row j
    mid = n // 2
    inner = [idx(i, mid) for i in range(slit[0] + 1, slit[1])]
    copy = {k: len(v) + t for t, k in enumerate(inner)}
    v = np.vstack([v, v[inner]])
    faces = []
    for j in range(n):
        for i in range(n):
            a, b, c, d = idx(i, j), idx(i + 1, j), idx(i, j + 1), idx(i + 1, j + 1)
            if j == mid - 1:  # the row of faces below the cut
                c, d = copy.get(c, c), copy.get(d, d)
            faces.extend([(a, b, d), (a, d, c)])
    corners = (idx(slit[0], mid), idx(slit[1], mid))
    return v, np.asarray(faces), corners, np.asarray(inner), np.asarray(list(copy.values()))


def test_slit_margins_split_an_opening_at_its_corners():
    v, f, corners, upper, lower = slit_sheet()
    loops = boundary_loops(f)
    slit = min(loops, key=len)
    assert len(slit) == 2 + len(upper) + len(lower)
    a, b = slit_margins(v, f, slit)
    for arc in (a, b):  # both run from one corner to the other, each corner on both
        assert {int(arc[0]), int(arc[-1])} == set(corners)
        np.testing.assert_allclose(np.linalg.norm(np.diff(v[arc], axis=0), axis=1), 0.05)
    assert {frozenset(a[1:-1].tolist()), frozenset(b[1:-1].tolist())} == {
        frozenset(upper.tolist()),
        frozenset(lower.tolist()),
    }
    # vertices that are not one cycle of open edges are not split
    assert slit_margins(v, f, np.concatenate([slit, [0]])) is None
