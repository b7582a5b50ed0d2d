"""``perform``: a track played on a character and written as an animated GLB; ``clone
--library arkit --rename``."""

from __future__ import annotations

import json

import numpy as np

from app.cli import main
from app.core.resources import MODELS
from tests.io.test_gltf import parse_glb

BASE = str(MODELS / "base_face.obj")


def _accessor(doc, blob, i):
    acc = doc["accessors"][i]
    view = doc["bufferViews"][acc["bufferView"]]
    n = acc["count"] * {"SCALAR": 1, "VEC3": 3}[acc["type"]]
    return np.frombuffer(blob, np.float32, n, view["byteOffset"] + acc.get("byteOffset", 0))


def test_perform_writes_the_track_as_an_animation_of_the_cloned_shapes(tmp_path, capsys):
    csv = tmp_path / "take.csv"
    rows = ["Timecode,BlendShapeCount,JawOpen,EyeBlinkLeft,MouthSmileRight,HeadYaw"]
    jaw = [0.0, 0.3, 0.8, 1.0, 0.4, 0.0]
    for i, j in enumerate(jaw):
        rows.append(f"01:02:03:{i:02d}.000,52,{j},{1 - j},0,0.2")
    csv.write_text("\n".join(rows) + "\n")
    out = tmp_path / "take.glb"
    rc = main(["perform", "--weights", str(csv), "--mesh", BASE, "--out", str(out), "--fps", "30"])
    assert rc == 0, capsys.readouterr().err
    printed = capsys.readouterr().out
    assert "6 frames at 30 fps" in printed and "2 morph targets" in printed
    doc, blob = parse_glb(out.read_bytes())
    names = doc["meshes"][0]["extras"]["targetNames"]
    # mouthSmileRight never moves: no target for it
    assert names == ["jawOpen", "eyeBlinkLeft"]
    (anim,) = doc["animations"]
    sampler = anim["samplers"][0]
    assert sampler["interpolation"] == "LINEAR"
    np.testing.assert_allclose(_accessor(doc, blob, sampler["input"]), np.arange(6) / 30, 1e-6)
    keys = _accessor(doc, blob, sampler["output"]).reshape(6, 2)
    np.testing.assert_allclose(keys[:, 0], jaw, atol=1e-6)
    np.testing.assert_allclose(keys[:, 1], 1 - np.array(jaw), atol=1e-6)


def test_perform_refuses_a_track_that_drives_nothing(tmp_path, capsys):
    csv = tmp_path / "w.csv"
    csv.write_text("frame,notAShape\n0,0.5\n1,0.2\n")
    rc = main(["perform", "--weights", str(csv), "--mesh", BASE, "--out", str(tmp_path / "o.glb")])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "none of its shapes" in err


def test_clone_with_the_arkit_library_and_a_rename_map(tmp_path, capsys):
    names = tmp_path / "map.json"
    names.write_text(json.dumps({"eyeBlinkLeft": "Blink_L", "eyeBlinkRight": "Blink_R"}))
    out = tmp_path / "out"
    cat = str(MODELS / "cat_head.obj")
    argv = ["clone", "--library", "arkit", "--mesh", cat, "--out", str(out), "--rename"]
    argv += [str(names), "--expression", "Blink_L", "Blink_R", "-q"]
    assert main(argv) == 0, capsys.readouterr().err
    doc, _ = parse_glb((out / "cat_head.glb").read_bytes())
    assert doc["meshes"][0]["extras"]["targetNames"] == ["Blink_L", "Blink_R"]
    names.write_text(json.dumps({"noSuchShape": "x"}))
    assert main(argv) == 2
    assert "noSuchShape" in capsys.readouterr().err
