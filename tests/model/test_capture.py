"""Capture of example meshes as library expressions (app.model.capture) and its command.

Uses the MediaPipe test face with the small library of ``conftest`` (round trip: expressions
applied to the base are captured back) and the ICT-FaceKit fixture in
``tests/data/blendshapes`` (a real sculpted blendshape set, MIT, cropped to the face).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.core.errors import InputError
from app.core.progress import Cancelled
from app.io.meshes import read_glb_targets, write_glb, write_obj
from app.model.capture import (
    CaptureOptions,
    CaptureSetup,
    candidate_rules,
    capture_expression,
    capture_library,
    opening_gap,
    read_examples,
)
from app.model.catalog import default_catalog
from app.model.character import Character
from app.model.cloning import apply_expression, clone_expression
from app.model.landmarks import load_landmarks
from app.model.library import library_from_dict, load_library

from .conftest import make_character, similarity

FIXTURE = Path(__file__).resolve().parent.parent / "data" / "blendshapes"
ICT_GLB = FIXTURE / "ict_face.glb"
ICT_LANDMARKS = FIXTURE / "ict_face.landmarks.json"


def _capture_ict(out, *extra) -> int:
    """``capture`` of the ICT fixture into ``out`` with the options ``extra``; the exit code."""
    fixture = ["--examples", str(ICT_GLB), "--landmarks", str(ICT_LANDMARKS)]
    return main(["capture", *fixture, "--out", str(out), *extra])


def _on_ict(command, lib_path, *extra) -> int:
    """``clone`` or ``apply`` of the library ``lib_path`` onto the ICT fixture; the exit code."""
    target = ["--mesh", str(ICT_GLB), "--landmarks", str(ICT_LANDMARKS)]
    return main([command, "--library", str(lib_path), *target, *extra])


@pytest.fixture(scope="module")
def ict():
    """The ICT fixture: (base character, {name: vertices})."""
    neutral, targets = read_glb_targets(ICT_GLB)
    lms = load_landmarks(ICT_LANDMARKS, mesh=neutral)
    return Character(neutral, lms, "ict_face"), dict(targets)


def test_candidates_are_valid_rules_with_readable_ids():
    rules = candidate_rules()
    ids = [r.id for r in rules]
    assert len(ids) == len(set(ids))
    doc = {
        "format": "expression-cloning/library",
        "version": 1,
        "name": "c",
        "measures": [],
        "expressions": [{"name": "all", "steps": 10, "zones": [r.to_dict() for r in rules]}],
    }
    lib = library_from_dict(doc, "candidates", default_catalog())  # schema + landmark codes
    assert len(lib.expressions[0].zones) == len(rules)
    kinds = {r.motion for r in rules}
    assert kinds == {"line", "arc"}
    assert any(r.shape is not None for r in rules)
    assert any(r.restriction is not None and r.restriction.softness > 0 for r in rules)


def test_round_trip_of_library_expressions(base, small_library):
    """An expression applied to the base is captured back as an ordinary library expression
    that reads back and records the same proportions. (The test library's jaw uses a hard
    restriction no candidate has, hence 0.93 there; the bundled library is tested below.)"""
    setup = CaptureSetup(base, small_library)
    for expr in small_library.expressions:
        moved = apply_expression(expr, base, small_library)
        res = capture_expression(setup, expr.name, moved, CaptureOptions(steps=expr.steps))
        assert res.quality.share >= (0.93 if expr.name == "jaw_open" else 0.95), (
            expr.name,
            res.quality,
        )
        assert res.expression.steps == expr.steps
        again = apply_expression(res.expression, base, small_library)
        np.testing.assert_allclose(again, res.vertices, atol=1e-9)
        # proportions recorded with the library's measures, like a hand-written expression
        # (a measure about zero long on the base is refused, never divided by)
        assert set(res.expression.proportions) | set(res.refused) == set(
            small_library.measure_names()
        )
        assert "corner_level" in res.refused
        doc = {
            "format": "expression-cloning/library",
            "version": 1,
            "name": "t",
            "measures": [m.to_dict() for m in small_library.measures],
            "expressions": [res.expression.to_dict()],
        }
        lib2 = library_from_dict(json.loads(json.dumps(doc)), "captured", default_catalog())
        np.testing.assert_allclose(
            apply_expression(lib2.expressions[0], base, lib2), res.vertices, atol=1e-9
        )


@pytest.mark.parametrize("name", ["jaw_open", "eye_blink_left", "disgust"])
def test_round_trip_of_the_bundled_library(name):
    """Issue evidence: the default library's expressions, applied to the bundled base and
    captured back, reproduce >= 95 % of their displacement."""
    from app.jobs import load_default_or

    library = load_default_or(None)
    base = _bundled_base()
    expr = library.expression(name)
    moved = apply_expression(expr, base, library)
    res = capture_expression(
        _bundled_setup(base, library), name, moved, CaptureOptions(steps=expr.steps)
    )
    assert res.quality.share >= 0.95, res.quality


_BUNDLED = {}


def _bundled_base():
    from app.core.resources import DEFAULT_BASE_MESH
    from app.jobs import load_character

    if "base" not in _BUNDLED:
        _BUNDLED["base"] = load_character(DEFAULT_BASE_MESH)
    return _BUNDLED["base"]


def _bundled_setup(base, library):
    if "setup" not in _BUNDLED:
        _BUNDLED["setup"] = CaptureSetup(base, library)
    return _BUNDLED["setup"]


def test_captured_expression_clones_onto_another_model(base, face_mesh, small_library):
    """Cloning works on a captured expression: onto a similar copy of the base (a rotation,
    scale and shift) it reproduces the base's expression exactly, transformed alike."""
    expr = small_library.expression("smile")
    moved = apply_expression(expr, base, small_library)
    lib, results = capture_library(base, [("captured_smile", moved)], small_library)
    from .conftest import landmark_points

    pts = landmark_points(face_mesh)
    target_mesh = face_mesh.with_vertices(similarity(face_mesh.vertices))
    target = make_character(
        target_mesh, {k: similarity(v[None])[0] for k, v in pts.items()}, "similar"
    )
    clone = clone_expression(lib.expression("captured_smile"), lib, target)
    from app.deform.compression import guard_compression  # a similarity does not change it

    fit = guard_compression(face_mesh.vertices, results[0].vertices, face_mesh.faces)[0]
    np.testing.assert_allclose(clone.vertices, similarity(fit), atol=1e-6)


def test_ict_blink_lids_meet_without_crossing(ict):
    """The real blink: zones reproduce most of it, and the lids close like the example's."""
    base, targets = ict
    from app.jobs import load_default_or

    setup = CaptureSetup(base, load_default_or(None))
    res = capture_expression(setup, "blink", targets["blink"])
    assert res.quality.share >= 0.85, res.quality
    assert res.quality.zones <= CaptureOptions().max_zones
    for s in "rl":
        neutral = opening_gap(base, base.mesh.vertices, f"en_{s}", f"ex_{s}")
        example = opening_gap(base, targets["blink"], f"en_{s}", f"ex_{s}")
        fitted = opening_gap(base, res.vertices, f"en_{s}", f"ex_{s}")
        assert neutral[1] > 0.08  # the neutral eye is open ...
        assert example[1] < 0.02  # ... and the example's lids meet
        assert fitted[1] < 0.025, (s, fitted)  # the captured lids meet too
        assert fitted[0] > -0.02, (s, fitted)  # without crossing (the example: -0.01)


def test_ict_jaw_open_uses_the_jaw_and_parts_the_lips(ict):
    base, targets = ict
    from app.jobs import load_default_or

    setup = CaptureSetup(base, load_default_or(None))
    res = capture_expression(setup, "jawOpen", targets["jawOpen"])
    assert res.quality.share >= 0.88, res.quality
    mouth_n = opening_gap(base, base.mesh.vertices, "ch_r", "ch_l")
    mouth_e = opening_gap(base, targets["jawOpen"], "ch_r", "ch_l")
    mouth_f = opening_gap(base, res.vertices, "ch_r", "ch_l")
    assert mouth_f[1] > mouth_n[1] + 0.5 * (mouth_e[1] - mouth_n[1])
    assert "mouth_opening" in res.expression.reached


def test_read_examples_folder_and_glb(tmp_path, ict):
    base, targets = ict
    folder = tmp_path / "shapes"
    write_obj(folder / "neutral.obj", base.mesh)
    for name in ("blink", "smile_L"):
        write_obj(folder / f"{name}.obj", base.mesh.with_vertices(targets[name]))
    neutral, ex = read_examples(folder)
    assert neutral is not None and neutral.n_vertices == base.mesh.n_vertices
    assert [n for n, _ in ex] == ["blink", "smile_L"]
    np.testing.assert_allclose(ex[0][1], targets["blink"])
    glb = tmp_path / "shapes.glb"
    write_glb(glb, base.mesh, [("eyeBlink", targets["blink"])])
    neutral, ex = read_examples(glb)
    assert [n for n, _ in ex] == ["eyeBlink"]
    (tmp_path / "empty").mkdir()
    with pytest.raises(Exception, match="no mesh files"):
        read_examples(tmp_path / "empty")
    with pytest.raises(Exception, match="no such file"):
        read_examples(tmp_path / "missing")


def test_capture_library_progress_cancel_and_bad_input(base, small_library):
    moved = apply_expression(small_library.expression("brow_up_r"), base, small_library)
    calls = []
    lib, results = capture_library(
        base,
        [("brow", moved)],
        small_library,
        CaptureOptions(steps=6),
        progress=lambda d, t, label: calls.append((d, t, label)),
    )
    assert calls[0][0] == 0 and calls[-1][0] == calls[-1][1]
    assert all(t == calls[0][1] for _, t, _ in calls)
    assert [c[0] for c in calls] == sorted(c[0] for c in calls)
    assert lib.expression_names() == ["brow"] and lib.base_name == base.name
    with pytest.raises(Cancelled):
        capture_library(
            base,
            [("brow", moved)],
            small_library,
            progress=lambda d, t, label: False if d > 5 else None,
        )
    with pytest.raises(Exception, match="vertices"):
        capture_library(base, [("short", moved[:-1])], small_library)
    with pytest.raises(Exception, match="twice|two examples"):
        capture_library(base, [("a", moved), ("a", moved)], small_library)


def test_command_line_capture(tmp_path, capsys):
    out = tmp_path / "captured.json"
    code = _capture_ict(out, "--expression", "smile_L", "--max-zones", "16", "-q")
    assert code == 0
    lib = load_library(out)
    assert lib.expression_names() == ["smile_L"]
    report = json.loads(out.with_name("captured.report.json").read_text())
    assert report["format"] == "expression-cloning/capture-report"
    q = report["expressions"][0]
    assert q["expression"] == "smile_L" and q["share"] > 0.85
    assert {"mean_error_iod", "max_error_iod", "zones", "seconds"} <= set(q)
    # a one-sided smile is not tied unless asked
    assert report["symmetry"] == "auto" and q["symmetric"] is False
    code = _capture_ict(out, "--expression", "smile_L", "--max-zones", "8", "--symmetry", "on")
    assert code == 0
    table = capsys.readouterr().out
    assert "symmetric" in table and "smile_L" in table
    row = next(line for line in table.splitlines() if line.startswith("smile_L"))
    assert row.split()[-1] == "yes"
    report = json.loads(out.with_name("captured.report.json").read_text())
    assert report["symmetry"] == "on" and report["expressions"][0]["symmetric"] is True


def test_capture_jobs_gives_the_serial_library(tmp_path, capsys):
    """``capture --jobs 2`` fits the examples in two worker processes: the library is the
    serial run's byte for byte, and so is the report but for the seconds."""
    names = ["--expression", "smile_L", "blink", "--max-zones", "4", "-q"]
    serial, parallel = tmp_path / "serial.json", tmp_path / "parallel.json"
    assert _capture_ict(serial, *names) == 0
    assert _capture_ict(parallel, *names, "--jobs", "2") == 0
    assert serial.read_bytes() == parallel.read_bytes().replace(b"parallel", b"serial")

    def report(path):
        doc = json.loads(path.with_name(path.stem + ".report.json").read_text())
        doc.pop("library", None)
        doc["summary"].pop("seconds")
        for q in doc["expressions"]:
            q.pop("seconds")
        return doc

    assert report(serial) == report(parallel)
    in_file_order = ["blink", "smile_L"]
    assert [e["expression"] for e in report(serial)["expressions"]] == in_file_order
    assert _capture_ict(parallel, *names, "--jobs", "0") == 2
    assert "--jobs" in capsys.readouterr().err


def test_command_line_errors_are_one_line(tmp_path, capsys):
    code = main(["capture", "--examples", str(FIXTURE), "--out", str(tmp_path / "x.json")])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--base" in err
    code = _capture_ict(tmp_path / "x.json", "--expression", "nope")
    assert code == 2
    assert "nope" in capsys.readouterr().err


def test_residual_option_is_off_by_default_and_carried_through_landmarks(
    tmp_path, base, face_mesh, small_library
):
    """The per-vertex residual is not part of the rules: off by default; with it, the base
    gets the example back exactly, and a similar copy of the base gets it transformed alike."""
    from app.model.capture import load_residuals, save_residuals, transfer_residual

    from .conftest import landmark_points

    expr = small_library.expression("jaw_open")
    moved = apply_expression(expr, base, small_library)
    wobble = moved + 0.002 * np.sin(7 * base.mesh.vertices)  # detail no zone can follow
    setup = CaptureSetup(base, small_library)
    plain = capture_expression(setup, "j", wobble, CaptureOptions(steps=expr.steps))
    assert plain.residual is None
    res = capture_expression(setup, "j", wobble, CaptureOptions(steps=expr.steps, residual=True))
    path = tmp_path / "lib.residuals.npz"
    save_residuals(path, base, {"j": res.residual})
    lms, fields = load_residuals(path)
    back = res.vertices + transfer_residual(fields["j"], lms, base)
    assert np.abs(back - wobble).max() < 1e-3 * base.frame.scale
    pts = landmark_points(face_mesh)
    target = make_character(
        face_mesh.with_vertices(similarity(face_mesh.vertices)),
        {k: similarity(v[None])[0] for k, v in pts.items()},
        "similar",
    )
    carried = transfer_residual(fields["j"], lms, target)
    expected = similarity(wobble) - similarity(res.vertices)
    assert np.abs(carried - expected).max() < 2e-3 * target.frame.scale
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(Exception, match="cannot read"):
        load_residuals(tmp_path / "bad.npz")
    # The same residual from the stored expression and its example, without capturing again
    # (what the evidence sheet with residuals uses); an example with no expression is skipped.
    from dataclasses import replace

    from app.model.capture import library_residuals

    stored = replace(small_library, expressions=(replace(res.expression, name="j"),))
    lms2, fields2 = library_residuals(base, stored, [("j", wobble), ("unknown", wobble)])
    assert set(fields2) == {"j"}
    np.testing.assert_allclose(fields2["j"].points, res.residual.points)
    np.testing.assert_allclose(fields2["j"].vectors, res.residual.vectors)
    assert set(lms2) == set(lms)
    for c in lms:
        np.testing.assert_allclose(lms2[c], lms[c])


def test_mouth_zones_are_written_in_the_mouths_measures(ict):
    """A captured half smile, its mouth zones in mouth widths: the same expression on the base,
    and on a character with a narrow mouth (Suzanne's is 0.38 of the ICT face's, in iod) the
    clone widens the mouth closer to the stored proportion than with the zones in iod."""
    import dataclasses

    from app.core.resources import MODELS
    from app.jobs import load_character, load_default_or
    from app.model.capture import feature_unit

    base, targets = ict
    setup = CaptureSetup(base, load_default_or(None))
    local = capture_expression(setup, "smile_L", targets["smile_L"])
    plain = capture_expression(
        setup, "smile_L", targets["smile_L"], CaptureOptions(feature_units=False)
    )
    assert abs(local.quality.share - plain.quality.share) < 1e-3
    np.testing.assert_allclose(local.vertices, plain.vertices, atol=1e-4 * setup.iod)
    units = {z.id: z.radius.measure for z in local.expression.zones}
    assert any(m == "mouth_width" for m in units.values()), units
    for zid, m in units.items():
        assert m == (feature_unit(zid) or "iod"), zid
    assert all(z.radius.measure == "iod" for z in plain.expression.zones)
    free = {z.id for z in local.expression.zones if z.solve_direction}
    assert free and all(z.startswith("mouth_corner") for z in free), free

    monkey = load_character(MODELS / "suzanne.obj")
    lib = load_default_or(None)
    errors = []
    for res in (local, plain):
        # the units alone: both with the rules' directions (FREE_DIRECTIONS lets the solve
        # tilt the mouth corners, which also reaches the tilt from iod zones)
        expr = dataclasses.replace(
            res.expression,
            zones=tuple(
                dataclasses.replace(z, solve_direction=False) for z in res.expression.zones
            ),
        )
        clone = clone_expression(expr, lib, monkey)
        errors.append(
            {
                r.measure: abs(r.error) / r.tolerance
                for r in clone.residuals
                if r.role == "reached" and not r.refused
            }
        )
    local_err, plain_err = errors
    # the tilt of the corner-to-corner line is what a half smile does: 0.8 -> 0.5 tolerances
    # (5.4 -> 0.8 while Suzanne's lower lip was only half on the lower side of her mouth)
    assert local_err["lip_line_tilt"] < min(1.0, plain_err["lip_line_tilt"]), errors
    within = [sum(e <= 1.0 for e in err.values()) for err in errors]
    assert within[0] > within[1], errors


def test_clone_adds_a_captured_residual_only_when_asked(tmp_path, capsys, ict):
    """``capture --residual`` then ``clone --residuals``: onto the capture's own base the
    clone with the residual is the example (nearly), without it the zones' fit; the report and
    the output say which expressions got it. A residual file that fits no expression is a
    one-line error."""
    _, targets = ict
    lib_path = tmp_path / "captured.json"
    assert (
        _capture_ict(lib_path, "--expression", "smile_L", "--max-zones", "16", "--residual", "-q")
        == 0
    )
    npz = lib_path.with_name("captured.residuals.npz")
    assert npz.exists()
    errors = {}
    for label, extra in (("zones", []), ("residual", ["--residuals", str(npz)])):
        out = tmp_path / label
        assert _on_ict("clone", lib_path, "--out", str(out), *extra) == 0
        glb = next(out.glob("*.glb"))
        _, morphs = read_glb_targets(glb)
        verts = dict(morphs)["smile_L"]
        errors[label] = float(np.abs(verts - targets["smile_L"]).max())
        report = json.loads((out / "clone_report.json").read_text())
        flag = report["targets"][0]["expressions"][0]["residual_applied"]
        assert flag is (label == "residual")
    printed = capsys.readouterr()
    assert "per-vertex residual (not rules) added to: smile_L" in printed.err
    assert "+ per-vertex residual" in printed.out
    assert errors["residual"] < 0.2 * errors["zones"], errors

    # apply: the same residual, scaled by the intensity
    halves = []
    for extra in ([], ["--residuals", str(npz)]):
        path = tmp_path / f"half{len(extra)}.glb"
        assert (
            _on_ict(
                "apply",
                lib_path,
                "--expression",
                "smile_L",
                "--intensity",
                "0.5",
                "--rules-only",
                "--out",
                str(path),
                "-q",
                *extra,
            )
            == 0
        )
        halves.append(dict(read_glb_targets(path)[1])["smile_L"])
    # (the clones above pass the squeeze guard after the residual, so the residual itself is
    # asked of the file rather than taken as their difference)
    from app.model.capture import load_residuals
    from app.model.library import load_library

    lib = load_library(lib_path)
    field = load_residuals(npz).displacement(lib.expression("smile_L"), ict[0])
    np.testing.assert_allclose(halves[1] - halves[0], 0.5 * field, atol=1e-5)

    other = tmp_path / "other.residuals.npz"
    from app.model.capture import ResidualField, save_residuals

    base, _ = ict
    save_residuals(other, base, {"nothing_here": ResidualField(np.zeros((0, 3)), np.zeros((0, 3)))})
    code = _on_ict("clone", lib_path, "--out", str(tmp_path / "x"), "--residuals", str(other))
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "nothing_here" in err

    # a residual file cut short (a copy that did not finish) is one line naming it
    data = npz.read_bytes()
    cut = tmp_path / "cut.residuals.npz"
    cut.write_bytes(data[: len(data) // 2])
    code = _on_ict("clone", lib_path, "--out", str(tmp_path / "y"), "--residuals", str(cut))
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "cut.residuals.npz" in err and "cannot read" in err


def _twin(rule, rules, catalog):
    """The rule of ``rules`` at ``rule``'s mirror image (centre and pivot mirrored, same
    radius and motion), or None."""
    from app.model.cloning import mirror_ref

    want = mirror_ref(rule.centre, catalog)
    for other in rules:
        c = other.centre
        if (
            c.landmarks != want.landmarks and c.landmarks != want.landmarks[::-1]
        ) or other.motion != rule.motion:
            continue
        if np.abs(np.subtract(c.offset, want.offset)).max() > 0.01:
            continue
        if abs(other.radius.factor / rule.radius.factor - 1.0) > 0.02:
            continue
        if rule.motion == "arc":
            if abs(other.angle_deg - rule.angle_deg) > 0.02 * abs(rule.angle_deg) + 1e-3:
                continue
        elif (
            abs(other.amount.factor - rule.amount.factor) > 0.02 * rule.amount.factor + 1e-6
            or abs(other.direction.vector[0] + rule.direction.vector[0]) > 0.01
            or np.abs(np.subtract(other.direction.vector[1:], rule.direction.vector[1:])).max()
            > 0.01
        ):
            continue
        return other
    return None


def test_symmetric_examples_are_captured_with_mirror_image_zones(ict):
    """The blink is its own mirror image: every captured zone has its twin at the mirror
    image, so both eyes close alike (on the base and on a clone); smile_L is one-sided and
    is fitted freely, and 'off' / 'on' override the choice."""
    base, targets = ict
    from app.jobs import load_default_or

    library = load_default_or(None)
    setup = CaptureSetup(base, library)
    neutral = base.mesh.vertices
    assert setup.asymmetry(targets["blink"] - neutral) < 0.1
    assert setup.asymmetry(targets["smile_L"] - neutral) > 0.5
    res = capture_expression(setup, "blink", targets["blink"])
    assert res.symmetric
    rules = res.expression.zones
    catalog = base.landmarks.catalog
    lonely = [r.id for r in rules if _twin(r, rules, catalog) is None]
    assert not lonely, lonely
    p = res.expression.proportions
    assert abs(p["eye_opening_r"] - p["eye_opening_l"]) < 0.01
    # the clone keeps both eyes alike
    from app.model.cloning import measure_mirrors

    target = _bundled_base()
    lib = library_from_dict({**library.to_dict(), "expressions": [res.expression.to_dict()]})
    clone = clone_expression(lib.expression("blink"), lib, target)
    got = {r.measure: r.achieved for r in clone.residuals}
    assert "eye_opening_r" in measure_mirrors(lib)
    assert abs(got["eye_opening_r"] - got["eye_opening_l"]) < 0.02
    one_sided = capture_expression(
        setup, "smile_L", targets["smile_L"], CaptureOptions(iterations=30)
    )
    assert not one_sided.symmetric
    assert not capture_expression(
        setup, "blink", targets["blink"], CaptureOptions(symmetry="off", iterations=20)
    ).symmetric
    assert capture_expression(
        setup, "smile_L", targets["smile_L"], CaptureOptions(symmetry="on", iterations=20)
    ).symmetric
    with pytest.raises(InputError, match="symmetry"):
        CaptureOptions(symmetry="both")
