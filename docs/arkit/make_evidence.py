"""Reproduce the evidence of the ARKit library and the performances (README, "ARKit 52 and
performances").

    .venv/bin/python docs/arkit/make_evidence.py grids      # after `main.py render` (README)
    .venv/bin/python docs/arkit/make_evidence.py perform [--validator V.js] [--blender blender]

``grids``: the ARKit contact sheet's per-model rows (52 cells wide, written by
``python main.py render --library arkit ... --out docs/arkit/arkit_sheet.png``) cut into
grids of 13 columns, one image per model (``docs/arkit/arkit_grid_<model>.png``), which one
can read (the rows themselves, 8,100 pixels wide, are not kept in the repository; they are
read from ``docs/arkit/`` or ``out/arkit/``).

``screenshot`` (under Xvfb, after ``perform``): the application playing that performance
on the cat, ``docs/arkit/timeline.png``.

``perform``: a performance played on the bundled cat, the whole way a user runs it:

1. renders 48 frames (24 fps) of the ICT face wearing its own ARKit blendshapes at known
   weights (a jaw opening and closing, a smile, blinks, a brow raise, a pucker, the jaw to
   the left) and writes them as a video (``out/arkit/performance_source.avi``);
2. runs ``python main.py perform --video ... --mesh resources/models/cat_head.obj`` on it
   (MediaPipe's scores -> the ARKit library cloned onto the cat -> an animated GLB,
   ``out/arkit/cat_performance.glb``; the recovered weights in
   ``docs/arkit/cat_performance_weights.json``);
3. imports the GLB in Blender (``tools/blender_check_animation.py``:
   ``docs/arkit/cat_performance_blender.json``) and validates it with glTF-Validator when
   ``--validator`` names its node script (``docs/arkit/cat_performance_validator.txt``);
4. renders a frame grid: every 6th frame, the source video above and the cat below, at the
   weights the GLB's animation holds (``docs/arkit/cat_performance_frames.png``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(ROOT))

from app.model.arkit import ARKIT_NAMES, arkit_name  # noqa: E402
from app.render.sheets import Renderer, font  # noqa: E402

ICT = ROOT / "tools" / "data" / "ict_arkit" / "ict_generic_arkit53.glb"
ICT_LANDMARKS = ROOT / "resources" / "blendshapes" / "ict_generic.landmarks.json"
CAT = ROOT / "resources" / "models" / "cat_head.obj"
OUT = ROOT / "out" / "arkit"
FRAMES, FPS = 48, 24.0


def grids(size: int = 150, columns: int = 13) -> list[Path]:
    written = []
    rows_dir = HERE if any(HERE.glob("arkit_sheet_*.png")) else OUT
    for row in sorted(rows_dir.glob("arkit_sheet_*.png")):
        img = Image.open(row)
        n = (img.width - 150) // size
        labels = (["neutral"] if n == len(ARKIT_NAMES) + 1 else []) + list(ARKIT_NAMES)
        rows = -(-n // columns)
        cap = 18
        grid = Image.new("RGB", (columns * size, rows * (size + cap) + 30), "white")
        draw = ImageDraw.Draw(grid)
        model = row.stem[len("arkit_sheet_") :]
        draw.text((8, 6), f"ARKit library on {model}", fill="black", font=font(16, bold=True))
        for k in range(n):
            cell = img.crop((150 + k * size, 28, 150 + (k + 1) * size, 28 + size))
            x, y = (k % columns) * size, 30 + (k // columns) * (size + cap)
            grid.paste(cell, (x, y))
            draw.text((x + size // 2, y + size + 2), labels[k], fill="black", font=font(11),
                      anchor="ma")  # fmt: skip
        out = HERE / f"arkit_grid_{model}.png"
        grid.save(out)
        written.append(out)
    return written


def known_weights() -> dict[str, np.ndarray]:
    t = np.arange(FRAMES) / FRAMES

    def bump(centre, width):
        return np.clip(1 - np.abs(t - centre) / width, 0, 1)

    return {
        "jawOpen": 0.9 * bump(0.15, 0.12),
        "mouthSmileLeft": bump(0.38, 0.12),
        "mouthSmileRight": bump(0.38, 0.12),
        "eyeBlinkLeft": bump(0.30, 0.04) + bump(0.78, 0.04),
        "eyeBlinkRight": bump(0.30, 0.04) + bump(0.78, 0.04),
        "browInnerUp": bump(0.58, 0.12),
        "browOuterUpLeft": bump(0.58, 0.12),
        "browOuterUpRight": bump(0.58, 0.12),
        "mouthPucker": bump(0.70, 0.1),
        "jawLeft": 0.8 * bump(0.90, 0.08),
    }


def source_video() -> tuple[Path, list[np.ndarray]]:
    from app.detect.video_weights import write_video
    from app.model.capture import read_examples
    from app.model.character import Character
    from app.model.landmarks import load_landmarks

    neutral, examples = read_examples(ICT)
    ex = dict(examples)
    deltas = {arkit_name(n): v - neutral.vertices for n, v in examples}
    deltas["browInnerUp"] = ex["browInnerUp_L"] + ex["browInnerUp_R"] - 2 * neutral.vertices
    char = Character(neutral, load_landmarks(ICT_LANDMARKS, mesh=neutral), "ict")
    r = Renderer(char, size=320)
    known = known_weights()
    try:
        frames = [
            r.image(neutral.vertices + sum(w[i] * deltas[k] for k, w in known.items()))[:, :, :3]
            for i in range(FRAMES)
        ]
    finally:
        r.close()
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / "performance_source.avi"
    write_video(path, frames, FPS)
    return path, frames


def perform(validator: str | None, blender: str) -> None:
    video, frames = source_video()
    glb = OUT / "cat_performance.glb"
    weights = HERE / "cat_performance_weights.json"
    cmd = [sys.executable, str(ROOT / "main.py"), "perform", "--video", str(video)]
    cmd += ["--mesh", str(CAT), "--out", str(glb), "--save-weights", str(weights)]
    subprocess.run(cmd, check=True)
    bl = HERE / "cat_performance_blender.json"
    subprocess.run(
        [blender, "-b", "--factory-startup", "--python",
         str(ROOT / "tools" / "blender_check_animation.py"), "--",
         str(glb.relative_to(ROOT)), str(bl)],
        check=True, stdout=subprocess.DEVNULL, cwd=ROOT,
    )  # fmt: skip
    if validator:
        cmd = ["node", validator, str(glb.relative_to(ROOT))]
        got = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        (HERE / "cat_performance_validator.txt").write_text(got.stdout + got.stderr)
    frame_grid(glb, frames)
    _compare(weights)


def frame_grid(glb: Path, frames: list[np.ndarray], every: int = 6) -> Path:
    """Source frames above, the cat at the GLB's animated weights below."""
    import pygltflib

    from app.io.meshes import read_glb_targets
    from app.jobs import load_character

    doc = pygltflib.GLTF2().load(str(glb))
    anim = doc.animations[0]
    sampler = anim.samplers[0]
    blob = doc.binary_blob()

    def accessor(i):
        a = doc.accessors[i]
        v = doc.bufferViews[a.bufferView]
        return np.frombuffer(blob, np.float32, a.count, v.byteOffset + (a.byteOffset or 0))

    times = accessor(sampler.input)
    mesh, targets = read_glb_targets(glb)
    keys = accessor(sampler.output).reshape(len(times), len(targets))
    cat = load_character(CAT)
    r = Renderer(cat, size=240)
    picks = list(range(0, len(times), every))
    size = 240
    sheet = Image.new("RGB", (len(picks) * size, 2 * size + 40), "white")
    draw = ImageDraw.Draw(sheet)
    try:
        for j, i in enumerate(picks):
            v = mesh.vertices + sum(keys[i, k] * (t - mesh.vertices) for k, (_, t) in
                                    enumerate(targets))  # fmt: skip
            src = Image.fromarray(frames[i]).resize((size, size))
            sheet.paste(src, (j * size, 20))
            sheet.paste(Image.fromarray(r.image(v)[:, :, :3]), (j * size, 20 + size))
            draw.text((j * size + 6, 3), f"frame {i} ({times[i]:.2f} s)", fill="black",
                      font=font(13))  # fmt: skip
    finally:
        r.close()
    out = HERE / "cat_performance_frames.png"
    sheet.save(out)
    return out


def _compare(weights: Path) -> None:
    got = json.loads(weights.read_text())
    names, w = got["names"], np.array(got["frames"])
    lines = ["| shape | correlation of MediaPipe's score with the known weight |", "|---|---:|"]
    for k, known in known_weights().items():
        r = np.corrcoef(w[:, names.index(k)], known)[0, 1]
        lines.append(f"| `{k}` | {r:.3f} |")
    (HERE / "cat_performance_recovery.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def screenshot() -> Path:
    """The application with the ARKit library, the cat as target and the cat performance's
    weights in the timeline at frame 18 (run under Xvfb): ``docs/arkit/timeline.png``."""
    from PySide6.QtCore import QSettings
    from PySide6.QtWidgets import QApplication

    from app.ui.document import default_project
    from app.ui.main_window import MainWindow

    app = QApplication.instance() or QApplication([])
    settings = QSettings(str(OUT / "settings.ini"), QSettings.Format.IniFormat)
    win = MainWindow(default_project(), settings=settings, recovery_dir=OUT / "recovery",
                     thumbnails=False, autosave_ms=10**9)  # fmt: skip
    try:
        win.show()
        from app.io.meshes import read_mesh
        from app.ui.document import entry_from_mesh

        win.doc.add_target(entry_from_mesh(CAT, read_mesh(CAT)))
        win.doc.set_current_target(len(win.doc.project.targets) - 1)
        win.library.follow.setChecked(False)
        win.library.use_bundled("arkit")
        win.timeline.load(HERE / "cat_performance_weights.json")
        win.timeline_dock.raise_()
        for act in (win.act_zones, win.act_markers, win.act_labels):
            act.setChecked(False)  # the faces, not the overlays
        win.timeline.slider.setValue(18)
        for _ in range(50):
            app.processEvents()
        win.preview.ensure(win.doc.base, win.preview.weights, wait=True)
        win.preview.ensure(win.doc.target, win.preview.weights, wait=True)
        win.flush()
        app.processEvents()
        out = HERE / "timeline.png"
        win.grab().save(str(out))
        return out
    finally:
        win.doc.stack.setClean()
        win.shutdown()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("what", choices=("grids", "perform", "screenshot"))
    ap.add_argument("--validator", help="glTF-Validator node script (prints errors/warnings)")
    ap.add_argument("--blender", default="blender")
    args = ap.parse_args(argv)
    if args.what == "grids":
        for p in grids():
            print(p)
    elif args.what == "screenshot":
        print(screenshot())
    else:
        perform(args.validator, args.blender)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
