"""``python main.py landmarks``: detect or propose a model's landmarks, for batch use.

    python main.py landmarks --mesh head.obj --out head.landmarks.json
    python main.py landmarks --mesh cat.obj --picks cat_picks.json --out cat.landmarks.json

1. The picks (a landmarks document, e.g. saved from the application), if given, are kept as
   they are: they are the artist's.
2. Unless ``--no-detect``, automatic detection runs (human-like faces; see
   :mod:`app.detect.pipeline`). A face that fails the gates is reported "not detected".
3. With 4 or more picks, every landmark still missing is proposed from the picks and a
   template (the base face's landmarks by default), with the geometric rules of
   :mod:`app.model.landmark_rules` when the template's mesh is known (``--template-mesh``, or the
   bundled base face's).

Every landmark written is reported with where it came from and its confidence. The output is
an ordinary landmarks document; ``--report`` also writes the confidences as JSON.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from app.cli.common import Command
from app.core.errors import InputError

HELP = "detect or propose a model's landmarks (MediaPipe on human faces, or from 4+ picks)"


def add_arguments(p) -> None:
    p.add_argument("--mesh", required=True, help="the model's mesh")
    p.add_argument("--picks", help="landmarks already placed (a landmarks JSON document)")
    p.add_argument("--out", required=True, help="the landmarks JSON to write")
    p.add_argument(
        "--template",
        help="landmarks of the template model the proposals are "
        "carried from (default: the bundled base face's)",
    )
    p.add_argument(
        "--template-mesh",
        help="the template's mesh, for the geometric rules "
        "(default: the bundled base face's for the default "
        "template; without one a --template is carried by "
        "the plain transfer)",
    )
    p.add_argument("--no-detect", action="store_true", help="skip automatic detection")
    p.add_argument(
        "--min-confidence",
        type=float,
        default=0.0,
        help="leave out proposals below this confidence (0-1, default 0)",
    )
    p.add_argument("--report", help="also write codes, sources and confidences as JSON")


def default_template():
    """The base face's landmarks if shipped, else the codes of MediaPipe's canonical face."""
    from app.core.resources import DEFAULT_BASE_MESH, landmarks_beside
    from app.detect.mapping import default_table
    from app.model.landmarks import LandmarkSet, SurfacePoint
    from app.model.proposals import bundled_template

    bundled = bundled_template()
    if bundled is not None:
        return bundled, str(landmarks_beside(DEFAULT_BASE_MESH))
    table = default_table()
    pts = table.combine(table.canonical)
    return (
        LandmarkSet(points={c: SurfacePoint(p) for c, p in zip(table.codes, pts, strict=True)}),
        "MediaPipe canonical face",
    )


def run(args) -> int:
    from app.io.meshes import read_mesh
    from app.model.landmarks import LandmarkSet, load_landmarks, save_landmarks
    from app.model.proposals import Review, proposals_from_detection, propose_from_picks

    if not 0.0 <= args.min_confidence <= 1.0:
        raise InputError(f"--min-confidence must be between 0 and 1, got {args.min_confidence}")
    mesh = read_mesh(args.mesh)
    picks = load_landmarks(args.picks, mesh=mesh) if args.picks else LandmarkSet()
    review = Review(picks)
    say = (lambda *a: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr))
    name = Path(args.mesh).name
    detection = None
    if not args.no_detect:
        detection = _detect(mesh)
        say(f"{name}: {detection.message} in {detection.seconds:.1f} s")
        review = review.with_proposals(proposals_from_detection(detection))
    if len(picks) >= 4:
        template, source = args.template, None
        tmesh = read_mesh(args.template_mesh) if args.template_mesh else None
        if template:
            tmpl = load_landmarks(template, mesh=tmesh)
            source = template
        else:
            tmpl, source = default_template()
        props = propose_from_picks(mesh, picks, tmpl, template_mesh=tmesh)
        review = review.with_proposals(props, replace_existing=False)
        say(f"{name}: {len(props)} landmarks proposed from {len(picks)} picks (template: {source})")
    elif not (detection is not None and detection.detected):
        why = "detection was skipped" if args.no_detect else "the face was not detected"
        have = f"{len(picks)} picked" if len(picks) else "no picks"
        raise InputError(
            f"{name}: {why} and there are {have}: place at least 4 landmarks "
            "that are not coplanar (e.g. both outer eye corners, the nose tip, "
            "both mouth corners) and pass them with --picks"
        )
    dropped = [c for c, p in review.proposals.items() if p.confidence < args.min_confidence]
    review = review.reject(dropped)
    rows = {c: {"source": "picked", "confidence": 1.0} for c in picks}
    rows |= {
        c: {"source": p.source, "confidence": p.confidence} for c, p in review.proposals.items()
    }
    final = review.accept_all().confirmed
    rows = {c: rows[c] for c in final}  # catalog order
    save_landmarks(args.out, final, name, mesh)
    if args.report:
        from app.io.atomic import atomic_write_text

        atomic_write_text(
            args.report,
            json.dumps(
                {
                    "mesh": name,
                    "landmarks": rows,
                    "detection": _detection_doc(detection),
                    "left_out": dropped,
                },
                indent=1,
            )
            + "\n",
        )
    if not args.quiet:
        for code, row in rows.items():
            print(f"  {code:<7} {row['source']:<9} confidence {row['confidence']:.2f}")
        low = [c for c, r in rows.items() if r["confidence"] < 0.5]
        note = f"; check {', '.join(low)} (confidence < 0.5)" if low else ""
        more = f"; left out below {args.min_confidence:g}: {', '.join(dropped)}" if dropped else ""
        print(f"{len(rows)} landmarks -> {args.out}{note}{more}")
    return 0


def _detect(mesh):
    from app.detect.pipeline import detect

    try:
        from app.render.detection import DetectionRenderer
    except ImportError as exc:  # VTK missing its system libraries
        raise InputError(f"off-screen rendering is not available: {exc}") from None
    with DetectionRenderer(mesh.vertices, mesh.faces) as renderer:
        return detect(mesh, renderer)


def _detection_doc(detection):
    if detection is None:
        return None
    return {
        "detected": detection.detected,
        "message": detection.message,
        "seconds": round(detection.seconds, 3),
        "scores": {
            k: (round(v, 4) if isinstance(v, float) else v) for k, v in detection.scores.items()
        },
    }


COMMAND = Command(
    "landmarks",
    help=HELP,
    description=__doc__.split("\n\n")[0] + " Detection on human-like faces, "
    "proposals from 4 or more picks on any model.",
    add_arguments=add_arguments,
    run=run,
)
