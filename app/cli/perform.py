"""``python main.py perform``: a performance (weights per frame) played on a character, as an
animated GLB.

    python main.py perform --weights take.csv --mesh cat.obj --out cat_take.glb
    python main.py perform --video face.mp4 --mesh cat.obj --out cat_take.glb \\
        [--save-weights W.json]

``--weights``: a Live Link Face CSV (``Timecode``, ``BlendShapeCount``, ARKit's names), a CSV
of weights (optional ``time`` or ``frame`` column, then shape names) or a weights JSON
(:mod:`app.model.performance`). ``--video``: any video OpenCV reads; MediaPipe's face
landmarker turns each frame into ARKit weights (:mod:`app.detect.video_weights`). The
library defaults to the bundled ARKit one; each of the track's shapes drives the expression of
the same (ARKit) name. The GLB has one morph target per expression the track moves and one
animation of their weights at the track's frame times (``--step``: held, not interpolated).
"""

from __future__ import annotations

import sys
from pathlib import Path

from app.cli.common import Command, progress_bar
from app.core.errors import InputError


def add_arguments(p) -> None:
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--weights", metavar="FILE", help="Live Link Face CSV, weights CSV or JSON")
    src.add_argument("--video", metavar="FILE", help="a video of a face (MediaPipe's scores)")
    p.add_argument("--mesh", required=True, help="the character's mesh")
    p.add_argument("--landmarks", help="its landmarks (default: <mesh>.landmarks.json)")
    p.add_argument("--out", required=True, help="the animated GLB")
    p.add_argument(
        "--fps",
        type=float,
        help="the track's frame rate, when the file does not say it (default: from the "
        "timecode or time column, the video's own, else 30)",
    )
    p.add_argument(
        "--step", action="store_true", help="hold each frame's weights (STEP, not LINEAR)"
    )
    p.add_argument("--save-weights", metavar="JSON", help="also write the track read as JSON")


def run(args) -> int:
    from tqdm import tqdm

    from app.jobs import export_performance, load_character, load_default_or
    from app.model.performance import read_performance, save_performance

    out = Path(args.out)
    if out.suffix.lower() != ".glb":
        raise InputError(f"{out}: the animation is written as a .glb file")
    library = load_default_or(args.library or "arkit")
    char = load_character(args.mesh, args.landmarks)  # a bad mesh is said before the video
    if args.video:
        from app.detect.video_weights import video_info, weights_from_video

        frames, _ = video_info(args.video)
        bar = tqdm(
            total=frames or None,
            desc="reading the face",
            unit="frame",
            file=sys.stderr,
            disable=args.quiet,
            leave=False,
        )

        def tick(done, total):
            bar.total = max(total, done)
            bar.n = done
            bar.refresh()

        try:
            perf = weights_from_video(args.video, tick)
        finally:
            bar.close()
    else:
        perf = read_performance(args.weights, args.fps)
    if args.video and args.fps:
        from dataclasses import replace

        perf = replace(perf, times=perf.times * perf.fps / args.fps, fps=args.fps)
    if args.save_weights:
        save_performance(args.save_weights, perf)
    from app.model.performance import library_weights

    n_clones = len(library_weights(perf, library.expression_names())[0])
    bar = progress_bar(n_clones, "cloning", args.quiet)

    def tick2(done, _total, label):
        bar.n = done
        bar.set_postfix_str(label, refresh=True)

    try:
        done = export_performance(
            library, char, perf, out, "STEP" if args.step else "LINEAR", tick2
        )
    finally:
        bar.close()
    if not args.quiet:
        for note in perf.notes:
            print(f"note: {note}", file=sys.stderr)
        if done.unmatched:
            print(
                f"note: no expression of {library.name!r} for {len(done.unmatched)} shapes: "
                f"{', '.join(done.unmatched)}",
                file=sys.stderr,
            )
        print(
            f"{out}: {perf.n_frames} frames at {perf.fps:g} fps ({perf.duration:.2f} s), "
            f"{len(done.names)} morph targets animated on {char.name}"
        )
    return 0


COMMAND = Command(
    "perform",
    help="play a performance (Live Link Face CSV, weights, or a video) on a character: "
    "an animated GLB",
    add_arguments=add_arguments,
    run=run,
    description=__doc__.split("\n\n")[0],
)
