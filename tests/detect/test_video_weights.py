"""The video path on frames the tool renders itself from known weights: the ICT face wearing
its own ARKit blendshapes at known weights, rendered off-screen, written as a video, read back
through MediaPipe's face landmarker; the recovered weights follow the known ones."""

from __future__ import annotations

import numpy as np
import pytest

from app.core.resources import ROOT
from app.detect.video_weights import video_info, weights_from_video, write_video
from app.model.arkit import arkit_name
from app.model.capture import read_examples
from app.model.character import Character
from app.model.landmarks import load_landmarks

ICT = ROOT / "tools" / "data" / "ict_arkit" / "ict_generic_arkit53.glb"
LANDMARKS = ROOT / "resources" / "blendshapes" / "ict_generic.landmarks.json"
FRAMES = 16
FPS = 24.0


def known_weights() -> dict[str, np.ndarray]:
    t = np.arange(FRAMES) / FRAMES
    blink = np.clip(np.sin(4 * np.pi * t), 0, 1)
    smile = np.clip(np.sin(2 * np.pi * (t + 0.25)), 0, 1)
    return {
        "jawOpen": 0.5 - 0.5 * np.cos(2 * np.pi * t),
        "eyeBlinkLeft": blink,
        "eyeBlinkRight": blink,
        "mouthSmileLeft": smile,
        "mouthSmileRight": smile,
    }


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    from app.render.sheets import Renderer

    neutral, examples = read_examples(ICT)
    deltas = {arkit_name(n): v - neutral.vertices for n, v in examples}
    char = Character(neutral, load_landmarks(LANDMARKS, mesh=neutral), "ict")
    known = known_weights()
    r = Renderer(char, size=256)
    try:
        frames = [
            r.image(neutral.vertices + sum(w[i] * deltas[k] for k, w in known.items()))[:, :, :3]
            for i in range(FRAMES)
        ]
    finally:
        r.close()
    path = tmp_path_factory.mktemp("video") / "known.avi"
    write_video(path, frames, FPS)
    return path


def test_the_recovered_weights_follow_the_known_ones(video):
    assert video_info(video) == (FRAMES, FPS)
    seen = []
    perf = weights_from_video(video, lambda done, total: seen.append(done))
    assert perf.n_frames == FRAMES and perf.fps == FPS and not perf.notes
    assert seen[-1] == FRAMES
    np.testing.assert_allclose(perf.times, np.arange(FRAMES) / FPS)
    assert len(perf.names) == 51 and "tongueOut" not in perf.names  # MediaPipe's 51
    for name, w in known_weights().items():
        got = perf.column(name)
        r = np.corrcoef(got, w)[0, 1]
        assert r > 0.85, (name, r, got.round(2))
    # a shape the frames never show stays low
    assert perf.column("jawLeft").max() < 0.3


def test_a_file_that_is_not_a_video_is_one_line(tmp_path):
    from app.core.errors import InputError

    p = tmp_path / "x.mp4"
    p.write_text("not a video")
    with pytest.raises(InputError, match="not a video"):
        weights_from_video(p)
