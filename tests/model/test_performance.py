"""Performances read from Live Link Face CSV, weights CSV and JSON; names matched to a library;
rename maps."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.core.errors import DocumentError, InputError
from app.model.arkit import ARKIT_NAMES, arkit_name, pairs
from app.model.performance import (
    library_weights,
    match_names,
    performance_to_dict,
    read_performance,
    save_performance,
)
from app.model.rename import load_name_map, rename_expressions

LLF_HEADER = (
    ["Timecode", "BlendShapeCount"]
    + [n[0].upper() + n[1:] for n in ARKIT_NAMES]
    + [
        "HeadYaw",
        "HeadPitch",
        "HeadRoll",
    ]
)


def _llf(path, frames=12, first_frame=55, rate=60):
    rows = [",".join(LLF_HEADER)]
    for i in range(frames):
        f = first_frame + i
        s, f = divmod(f, rate)
        w = [0.0] * len(ARKIT_NAMES)
        w[ARKIT_NAMES.index("jawOpen")] = i / (frames - 1)
        w[ARKIT_NAMES.index("eyeBlinkLeft")] = 1.0 - i / (frames - 1)
        rows.append(
            ",".join([f"10:20:{30 + s:02d}:{f:02d}.250", "61"] + [f"{v:.4f}" for v in w])
            + ",0.1,0.2,0.3"
        )
    path.write_text("\n".join(rows) + "\n")
    return path


def test_arkit_names_in_every_spelling():
    assert len(ARKIT_NAMES) == len(set(ARKIT_NAMES)) == 52
    assert len(pairs()) == 20
    assert arkit_name("EyeBlinkLeft") == "eyeBlinkLeft"
    assert arkit_name("mouthSmile_R") == "mouthSmileRight"
    assert arkit_name("HeadYaw") is None


def test_live_link_face_csv_keeps_the_shapes_the_times_and_the_rate(tmp_path):
    perf = read_performance(_llf(tmp_path / "take.csv"))
    assert perf.names == ARKIT_NAMES
    assert perf.ignored == ("HeadYaw", "HeadPitch", "HeadRoll")
    # frames 55..66 at 60 fps cross a second boundary: the times stay evenly spaced
    assert perf.fps == 60.0
    np.testing.assert_allclose(perf.times, np.arange(12) / 60.0, atol=1e-9)
    np.testing.assert_allclose(perf.column("jawOpen"), np.linspace(0, 1, 12), atol=1e-4)
    assert perf.frame_at(5.5 / 60) == 5
    # an explicit rate wins
    assert read_performance(tmp_path / "take.csv", fps=100).fps == 100.0


def test_a_bad_cell_names_its_row_and_column(tmp_path):
    p = _llf(tmp_path / "take.csv")
    lines = p.read_text().splitlines()
    cells = lines[3].split(",")
    cells[2 + ARKIT_NAMES.index("jawOpen")] = "abc"
    lines[3] = ",".join(cells)
    p.write_text("\n".join(lines))
    with pytest.raises(DocumentError, match="row 4, column JawOpen"):
        read_performance(p)
    lines[3] = "10:20:30:xx," + ",".join(cells[1:])
    p.write_text("\n".join(lines))
    with pytest.raises(DocumentError, match="row 4, column Timecode"):
        read_performance(p)


def test_weights_csv_with_a_time_column_or_none(tmp_path):
    p = tmp_path / "w.csv"
    p.write_text("time,jawOpen,smile\n0.0,0,1\n0.04,0.5,0.5\n0.08,1,0\n")
    perf = read_performance(p)
    assert perf.names == ("jawOpen", "smile") and perf.fps == 25.0
    np.testing.assert_allclose(perf.times, [0, 0.04, 0.08])
    p.write_text("jawOpen\n0\n1\n0\n")
    perf = read_performance(p, fps=12)
    np.testing.assert_allclose(perf.times, [0, 1 / 12, 2 / 12])
    p.write_text("time,jawOpen\n0.0,0\n0.0,1\n")
    with pytest.raises(DocumentError, match="row 3"):
        read_performance(p)


def test_json_round_trip_and_object_frames(tmp_path):
    p = tmp_path / "w.json"
    p.write_text(json.dumps({"fps": 24, "frames": [{"jawOpen": 0.2}, {"smile": 1.0}]}))
    perf = read_performance(p)
    assert perf.names == ("jawOpen", "smile")
    np.testing.assert_allclose(perf.weights, [[0.2, 0.0], [0.0, 1.0]])
    out = tmp_path / "back.json"
    save_performance(out, perf)
    back = read_performance(out)
    assert back.names == perf.names and back.fps == 24
    np.testing.assert_allclose(back.weights, perf.weights)
    np.testing.assert_allclose(back.times, perf.times)
    assert performance_to_dict(back)["format"] == "expression-cloning/weights"
    p.write_text(json.dumps({"fps": 24, "names": ["a"], "frames": [[0.1], [True]]}))
    with pytest.raises(DocumentError, match=r"\$\.frames\[1\]\[0\]"):
        read_performance(p)


def test_shapes_drive_the_expressions_of_their_arkit_name(tmp_path):
    perf = read_performance(_llf(tmp_path / "take.csv"))
    mapping, missing = match_names(perf, ["jawOpen", "eyeBlink_L", "smile"])
    assert mapping["jawOpen"] == "jawOpen"
    assert mapping["eyeBlinkLeft"] == "eyeBlink_L"
    assert "mouthSmileLeft" in missing
    names, w, _ = library_weights(perf, ["jawOpen", "eyeBlink_L"])
    assert names == ["eyeBlink_L", "jawOpen"]  # in the track's order
    np.testing.assert_allclose(w[:, 1], perf.column("jawOpen"))
    np.testing.assert_allclose(w[:, 0], perf.column("eyeBlinkLeft"))


def test_a_name_map_renames_and_refuses_what_it_cannot(tmp_path, small_library):
    p = tmp_path / "map.json"
    p.write_text(json.dumps({"smile": "Smile_01", "jaw_open": "JawOpen"}))
    lib = rename_expressions(small_library, load_name_map(p))
    assert lib.expression_names() == ["Smile_01", "JawOpen", "brow_up_r"]
    assert lib.expression("Smile_01").zones == small_library.expression("smile").zones
    with pytest.raises(InputError, match="'nope'"):
        rename_expressions(small_library, {"nope": "x"})
    with pytest.raises(InputError, match="both be named 'brow_up_r'"):
        rename_expressions(small_library, {"smile": "brow_up_r"})
    p.write_text("[1, 2]")
    with pytest.raises(DocumentError, match="expected an object"):
        load_name_map(p)
