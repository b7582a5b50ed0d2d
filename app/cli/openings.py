"""``python main.py openings``: cut a character's closed eyes and mouth open.

    python main.py openings MESH LANDMARKS --out OPENED.obj [--cut eye mouth] \\
        [--pockets eye mouth] [--eye-angle 14] [--lower-angle 4] [--subdivide N]

Writes ``OPENED.obj`` and ``OPENED.landmarks.json`` (the landmarks moved with the surface;
``ps``/``pi``/``sto`` put on the new lid and lip margins). See :mod:`app.model.openings`.
"""

from __future__ import annotations

from pathlib import Path

from app.cli.common import Command
from app.model.opening_defaults import EYE_ANGLE, LOWER_ANGLE


def add_arguments(p) -> None:
    p.add_argument("mesh", help="the character's mesh (any readable format)")
    p.add_argument("landmarks", help="its landmarks JSON")
    p.add_argument("--out", required=True, help="mesh to write (OBJ); landmarks beside it")
    p.add_argument(
        "--cut",
        nargs="*",
        default=["eye", "mouth"],
        choices=["eye", "mouth"],
        help="grooves to cut open (default: eye mouth; --cut alone: none)",
    )
    p.add_argument(
        "--pockets",
        nargs="*",
        default=[],
        choices=["eye", "mouth"],
        help="delete the skin pocket a scan models between closed lids (lips) instead of cutting",
    )
    p.add_argument(
        "--eye-angle",
        type=float,
        default=EYE_ANGLE,
        help="degrees the upper lids are raised (0: leave the eyes closed)",
    )
    p.add_argument(
        "--lower-angle", type=float, default=LOWER_ANGLE, help="degrees the lower lids are lowered"
    )
    p.add_argument(
        "--subdivide",
        type=int,
        default=None,
        help="Loop subdivisions first (default: as many as a slit needs to have "
        "enough vertices; none on a fine mesh)",
    )
    p.add_argument(
        "--groove-weight",
        type=float,
        default=2.0,
        help="with --follow-groove: how strongly a cut keeps to the groove",
    )
    p.add_argument(
        "--follow-groove",
        nargs="*",
        default=[],
        choices=["eye", "mouth"],
        help="slits that follow the mesh's own groove instead of a smooth curve "
        "through the landmarks",
    )


def run(args, quiet: bool = False):
    from app.core.mesh import TriMesh
    from app.io.meshes import read_mesh, write_obj
    from app.model.landmarks import load_landmarks, save_landmarks
    from app.model.openings import open_character

    mesh = read_mesh(args.mesh)
    lms = load_landmarks(args.landmarks)
    opened = open_character(
        mesh,
        lms,
        cut=args.cut,
        pockets=args.pockets,
        eye_angle=args.eye_angle,
        lower_angle=args.lower_angle,
        subdivisions=args.subdivide,
        groove_weight=args.groove_weight,
        follow_groove=args.follow_groove,
    )
    out = Path(args.out)
    result = TriMesh(opened.mesh.vertices, opened.mesh.faces, out.name, opened.mesh.attributes)
    write_obj(out, result)
    save_landmarks(out.with_name(out.stem + ".landmarks.json"), opened.landmarks, out.name, result)
    if not quiet:
        if opened.subdivisions:
            print(f"subdivided {opened.subdivisions}x first (the slits were too coarse to cut)")
        for name, ids in opened.cut_paths.items():
            print(f"{name}: cut along {len(ids)} vertices")
        if opened.removed_faces:
            print(
                f"removed {opened.removed_faces} hidden faces behind the "
                f"{' and '.join(args.pockets)} openings"
            )
        print(f"wrote {out} and {out.stem}.landmarks.json")
    return opened


def cmd_openings(args) -> int:
    run(args, quiet=args.quiet)
    return 0


COMMAND = Command(
    "openings",
    help="cut a character's closed eyes and mouth open",
    description="Cut the grooves of closed eyes and mouth open (or delete a scan's skin "
    "pockets between closed lids and lips), open the eyes with lid zones, and "
    "write the mesh with its landmarks.",
    add_arguments=add_arguments,
    run=cmd_openings,
)
