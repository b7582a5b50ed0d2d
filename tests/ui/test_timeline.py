"""The timeline plays a weights track on the previews (scrub, play at the track's rate, export
as an animated GLB); the library panel mirrors an expression and swaps in a bundled library,
each one undo step."""

from __future__ import annotations

import json
import time

import numpy as np

from app.core.resources import DEFAULT_LIBRARY
from app.model.library import load_library
from tests.io.test_gltf import parse_glb


def _track(tmp_path, frames=10, fps=30):
    t = np.arange(frames) / (frames - 1)
    doc = {
        "fps": fps,
        "names": ["smile", "jaw_open"],
        "frames": [[float(a), float(1 - a)] for a in t],
    }
    p = tmp_path / "track.json"
    p.write_text(json.dumps(doc))
    return p


def test_scrubbing_shows_each_frame_s_mix_and_is_no_edit(window, tmp_path):
    win = window
    tl = win.timeline
    assert tl.load(_track(tmp_path))
    tl.slider.setValue(3)
    win.flush()
    w = tl.performance.weights[3]
    assert dict(win.preview.active()) == {"smile": w[0], "jaw_open": w[1]}
    mixer = win.preview.mixer(win.doc.base)
    expected = mixer.neutral + w[0] * mixer.displacement("smile")
    expected = expected + w[1] * mixer.displacement("jaw_open")
    np.testing.assert_allclose(win.base_view.displayed_vertices(), expected, atol=1e-12)
    assert "Frame 4 / 10" in tl.label.text() and "30 fps" in tl.label.text()
    assert win.doc.stack.count() == 0  # playing is a view, not an edit


def test_playing_keeps_the_track_s_frame_rate(window, tmp_path, qtbot):
    tl = window.timeline
    tl.load(_track(tmp_path, frames=10, fps=20))  # 0.45 s
    tl.loop.setChecked(False)
    seen = []
    tl.frame_changed.connect(seen.append)
    start = time.perf_counter()
    tl.play_button.click()
    assert tl.playing()
    qtbot.waitUntil(lambda: not tl.playing(), timeout=10_000)
    elapsed = time.perf_counter() - start
    assert tl.frame == 9 and seen[-1] == 9
    assert elapsed >= 0.45 - 0.03  # never faster than the track
    assert seen == sorted(seen)  # forwards only (slow frames may be skipped)
    assert tl.play_button.text() == "Play"


def test_the_timeline_exports_the_target_with_the_animation(window, tmp_path, qtbot):
    tl = window.timeline
    window.library.record_all()  # a clone needs the proportions recorded on the base
    tl.load(_track(tmp_path))
    out = tmp_path / "anim.glb"
    tl.export(out)
    qtbot.waitUntil(lambda: tl.last_export == out, timeout=60_000)
    doc, _ = parse_glb(out.read_bytes())
    assert doc["meshes"][0]["extras"]["targetNames"] == ["smile", "jaw_open"]
    (anim,) = doc["animations"]
    assert anim["extras"]["fps"] == 30.0
    assert doc["accessors"][anim["samplers"][0]["input"]]["count"] == 10


def test_mirror_is_one_undo_step(window):
    win, doc = window, window.doc
    before = doc.library
    win.library.select("brow_up_r")
    n = doc.stack.count()
    win.library.mirror_action.trigger()
    assert doc.stack.count() == n + 1
    assert "brow_up_l" in doc.library.expression_names()
    assert win.library.selected() == "brow_up_l"
    mirrored = doc.library.expression("brow_up_l")
    assert mirrored.zones[0].centre.landmarks == ("sci_l",)
    doc.stack.undo()
    assert doc.library == before
    doc.stack.redo()
    assert doc.library.expression("brow_up_l") == mirrored


def test_a_bundled_library_replaces_the_library_undoably(window):
    win, doc = window, window.doc
    before = doc.library
    labels = [a.text() for a in win.library.library_actions]
    assert any("ARKit 52" in t for t in labels)
    # The default library (13 expressions) stands for the others here: the panel records
    # every expression on the base to show its state, which for the ARKit library's 52
    # expressions of up to 48 zones takes long; the CLI tests clone with the ARKit one.
    (default,) = [a for a in win.library.library_actions if "Default" in a.text()]
    default.trigger()
    assert doc.library == load_library(DEFAULT_LIBRARY)
    assert win.library.names() == doc.library.expression_names()
    doc.stack.undo()
    assert doc.library == before
    assert win.library.names() == before.expression_names()
