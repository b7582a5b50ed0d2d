"""The off-screen contact sheet: real pixels, one cell per expression and model."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from app.core.mesh import TriMesh
from app.model.cloning import record_library
from app.render.sheets import compose, expression_images, render_contact_sheet

from ..conftest import landmark_points, make_character, similarity


def test_contact_sheet_has_a_cell_per_model_and_expression(
    base, small_library, face_mesh, tmp_path
):
    lib, _ = record_library(small_library, base)
    pts = {c: similarity(p) for c, p in landmark_points(face_mesh).items()}
    target = make_character(
        TriMesh(similarity(face_mesh.vertices), face_mesh.faces, "t"), pts, "copy"
    )
    out = tmp_path / "sheet.png"
    files = render_contact_sheet(
        lib, base, [target], lib.expression_names(), out, size=96, quiet=True
    )
    assert out in files and len(files) == 3  # the sheet and one image per model
    img = np.asarray(Image.open(out).convert("L"), dtype=float)
    label_w, head_h, size = 150, 28, 96
    assert img.shape == (head_h + 2 * size, label_w + 4 * size)
    cells = [
        [
            img[
                head_h + r * size : head_h + (r + 1) * size,
                label_w + c * size : label_w + (c + 1) * size,
            ]
            for c in range(4)
        ]
        for r in range(2)
    ]
    for row in cells:
        for cell in row:
            assert cell.std() > 10  # a shaded face, not an empty or black frame
        # Every expression looks different from the neutral face.
        for cell in row[1:]:
            assert (np.abs(cell - row[0]) > 8).mean() > 0.003
    # The target is the base rotated, scaled and moved: seen through its own face frame,
    # each of its cells looks like the base's.
    for c in range(4):
        assert np.abs(cells[0][c] - cells[1][c]).mean() < 6


def test_compose_labels_and_layout():
    cells = [
        ("neutral", np.zeros((20, 20, 3), np.uint8)),
        ("smile", np.full((20, 20, 3), 255, np.uint8)),
    ]
    sheet = compose([("model", cells)], 20)
    assert sheet.size == (150 + 40, 28 + 20)


def test_expression_images_on_base_use_rules(base, small_library):
    imgs = expression_images(small_library, base, ["brow_up_r"], True, 64)
    assert [n for n, _ in imgs] == ["neutral", "brow_up_r"]
    assert imgs[0][1].shape[:2] == (64, 64)


def test_region_close_ups_frame_the_mouth_and_the_eyes(base, small_library):
    from app.render.sheets import face_camera

    pos, focus, _ = face_camera(base)
    distance = {"face": np.linalg.norm(np.subtract(pos, focus))}
    for region in ("mouth", "eyes"):
        pos, focus, _ = face_camera(base, region=region)
        distance[region] = np.linalg.norm(np.subtract(pos, focus))
        focus_y = base.frame.point_to_frame(np.asarray(focus))[1] / base.frame.scale
        # The mouth close-up looks at a point below the eyes, the eyes' at them.
        if region == "mouth":
            assert focus_y < -0.5
        else:
            assert abs(focus_y) < 0.3
    assert distance["mouth"] < 0.7 * distance["face"]
    assert distance["eyes"] < 0.9 * distance["face"]
    # A mouth expression changes more of a mouth close-up than of the whole face.
    face = expression_images(small_library, base, ["smile"], True, 96)
    mouth = expression_images(small_library, base, ["smile"], True, 96, region="mouth")

    def changed(imgs):
        a, b = (np.asarray(i[1][:, :, :3], float).mean(axis=2) for i in imgs)
        return (np.abs(a - b) > 8).mean()

    assert changed(mouth) > 1.5 * changed(face)


def test_region_close_up_names_the_model_lacking_its_landmarks(base, small_library, tmp_path):
    from app.core.errors import InputError
    from app.model.landmarks import LandmarkSet

    bare = type(base)(
        base.mesh,
        LandmarkSet(points={c: base.landmarks[c] for c in ("ex_r", "ex_l", "sn", "n", "prn")}),
        "bare",
    )
    with pytest.raises(InputError, match="bare: too few landmarks for a close-up of the mouth"):
        render_contact_sheet(
            small_library, bare, [], ["smile"], tmp_path / "s.png", quiet=True, region="mouth"
        )
    assert not (tmp_path / "s.png").exists()
    with pytest.raises(InputError, match="unknown region 'nose'"):
        render_contact_sheet(
            small_library, base, [], ["smile"], tmp_path / "s.png", quiet=True, region="nose"
        )


def _render_base_only(folder, lib, base) -> list[str]:
    """Write ``lib`` and the landmarked ``base`` into ``folder``; the ``render`` command line
    of their contact sheet on the base alone, in 64-pixel cells (no output named yet)."""
    from app.io.meshes import write_obj
    from app.model.landmarks import save_landmarks
    from app.model.library import save_library

    save_library(folder / "lib.json", lib)
    write_obj(folder / "base.obj", base.mesh)
    save_landmarks(folder / "base.landmarks.json", base.landmarks, "base.obj")
    return [
        "render",
        "--library",
        str(folder / "lib.json"),
        "--base",
        str(folder / "base.obj"),
        "--base-only",
        "--cell",
        "64",
        "--no-per-model",
    ]


def test_render_command_writes_a_mouth_sheet(base, small_library, tmp_path, capsys):
    from app.cli import main

    lib, _ = record_library(small_library, base)
    args = _render_base_only(tmp_path, lib, base) + ["-q"]
    assert main(args + ["--region", "mouth", "--out", str(tmp_path / "mouth.png")]) == 0
    assert main(args + ["--out", str(tmp_path / "face.png")]) == 0
    mouth = np.asarray(Image.open(tmp_path / "mouth.png").convert("L"), dtype=float)
    face = np.asarray(Image.open(tmp_path / "face.png").convert("L"), dtype=float)
    assert mouth.shape == face.shape
    assert np.abs(mouth - face).mean() > 5  # another framing, not the same picture
    with pytest.raises(SystemExit):
        main(args + ["--region", "nose", "--out", str(tmp_path / "nose.png")])
    assert "invalid choice: 'nose'" in capsys.readouterr().err


def test_a_captured_residual_is_added_to_the_sheet_only_when_given(
    base, small_library, tmp_path, capsys
):
    """``render --residuals``: the cells of an expression with a residual field change, the
    others do not; a file matching no expression is a one-line error."""
    from app.cli import main
    from app.model.capture import ResidualField, load_residuals, save_residuals

    lib, _ = record_library(small_library, base)
    fr = base.frame
    # A field on the lower half of the face: every vertex there pushed forward 0.05 iod.
    local = fr.to_frame(base.mesh.vertices - fr.origin) / fr.scale
    low = local[:, 1] < -0.4
    field = ResidualField(local[low], np.tile([0.0, 0.0, 0.05], (int(low.sum()), 1)))
    npz = tmp_path / "lib.residuals.npz"
    save_residuals(npz, base, {"smile": field})
    residuals = load_residuals(npz)
    plain = expression_images(lib, base, ["smile", "brow_up_r"], True, 96, region="mouth")
    extra = expression_images(
        lib, base, ["smile", "brow_up_r"], True, 96, region="mouth", residuals=residuals
    )

    def gray(cell):
        return np.asarray(cell[1][:, :, :3], float).mean(axis=2)

    assert np.abs(gray(extra[1]) - gray(plain[1])).mean() > 1.0  # smile: its residual added
    np.testing.assert_array_equal(gray(extra[2]), gray(plain[2]))  # no field: unchanged
    np.testing.assert_array_equal(gray(extra[0]), gray(plain[0]))  # neutral: unchanged

    args = _render_base_only(tmp_path, lib, base) + ["--out", str(tmp_path / "s.png")]
    assert main(args + ["--residuals", str(npz)]) == 0
    assert "per-vertex residual (not rules) added to: smile" in capsys.readouterr().err
    save_residuals(npz, base, {"nothing_like_it": field})
    assert main(args + ["--residuals", str(npz)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no residual for any expression of the library" in err[0]


def test_closed_lips_meet_at_a_drawn_line_that_follows_the_expression():
    """The cat's mouth is a closed cut: shaded alone its lips meet without a line. The
    renderer draws the margins of its mouth and eye openings, and the line moves with them."""
    from app.core.resources import MODELS
    from app.jobs import load_character
    from app.render.sheets import Renderer, opening_lines

    cat = load_character(MODELS / "cat_head.obj")
    cells = opening_lines(cat).reshape(-1, 3)
    assert np.all(cells[:, 0] == 2)
    drawn = set(cells[:, 1:].ravel().tolist())
    for a, b in (("li", "ls"), ("pi_r", "ps_r"), ("pi_l", "ps_l")):
        for margin in cat.opening_margins(a, b):
            assert set(margin.tolist()) <= drawn
    # a sheet with no opening (a closed grid) draws nothing
    grid = TriMesh(
        np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0]]),
        np.array([[0, 1, 3], [0, 3, 2]]),
        "grid",
    )
    assert (
        len(
            opening_lines(
                make_character(
                    grid, {"li": np.array([0.5, 0.2, 0]), "ls": np.array([0.5, 0.8, 0])}, "g"
                )
            )
        )
        == 0
    )

    r = Renderer(cat, 160, region="mouth")
    try:
        plain = r.image(cat.mesh.vertices)
        r.plotter.actors["openings"].SetVisibility(False)
        r.plotter.render()
        hidden = r.plotter.screenshot(return_img=True)
        r.plotter.actors["openings"].SetVisibility(True)
        moved = cat.mesh.vertices.copy()
        lower = cat.opening_margins("li", "ls")[0][1:-1]
        moved[lower] -= 0.08 * cat.frame.scale * cat.frame.axis("y")
        opened = r.image(moved)
    finally:
        r.close()
    line = np.abs(plain.astype(float) - hidden).sum(axis=2) > 30
    assert line.mean() > 0.002  # the line is seen in the neutral close-up
    np.testing.assert_allclose(r.lines.points, moved)  # and it follows the vertices
    assert (np.abs(opened.astype(float) - plain).sum(axis=2) > 30).mean() > 0.01
