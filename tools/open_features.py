"""Give a character closed-groove eyes and mouth real openings, with a preview picture.

The same as ``python main.py openings`` (:mod:`app.model.openings`), plus ``--preview PNG``:
the cut paths on the closed model beside the opened neutral. The shipped targets were made
with the commands of ``resources/models/README.md`` ("Openings"), e.g.::

    python tools/open_features.py resources/models/source/cat_head_closed.obj \\
        resources/models/source/cat_head_closed.landmarks.json \\
        --out resources/models/cat_head.obj --subdivide 1 --eye-angle 30 --lower-angle 8
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.cli.openings import add_arguments, run  # noqa: E402


def _preview(path: Path, opened) -> None:
    import pyvista as pv
    from PIL import Image

    from app.model.character import Character
    from app.render.sheets import Renderer

    images = []
    for mesh, lms, draw_paths in (
        (opened.closed_mesh, opened.closed_landmarks, True),
        (opened.mesh, opened.landmarks, False),
    ):
        r = Renderer(Character(mesh, lms, mesh.name), 700)
        if draw_paths:
            for ids in opened.cut_paths.values():
                r.plotter.add_mesh(
                    pv.lines_from_points(mesh.vertices[ids]), color="red", line_width=4
                )
        images.append(r.image(mesh.vertices)[:, :, :3])
        r.close()
    Image.fromarray(np.concatenate(images, axis=1)).save(path)


#: The command lines that made the shipped characters from their closed originals (also listed
#: in resources/models/README.md, "Openings"); tests/test_bundled_content.py rebuilds each one and
#: compares it with the shipped files.
SHIPPED = {
    "cat_head": [
        "resources/models/source/cat_head_closed.obj",
        "resources/models/source/cat_head_closed.landmarks.json",
        "--out", "resources/models/cat_head.obj",
        "--subdivide", "1", "--eye-angle", "30", "--lower-angle", "8",
    ],
    "suzanne": [
        "resources/models/source/suzanne_closed.obj",
        "resources/models/source/suzanne_closed.landmarks.json",
        "--out", "resources/models/suzanne.obj",
        "--cut", "mouth",
    ],
    "lee_perry_smith": [
        "resources/models/source/lee_perry_smith_closed.obj",
        "resources/models/source/lee_perry_smith_closed.landmarks.json",
        "--out", "resources/models/lee_perry_smith.obj",
        "--pockets", "eye", "mouth", "--cut", "--eye-angle", "25", "--lower-angle", "6",
    ],
}  # fmt: skip


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(ap)
    ap.add_argument("--preview", help="PNG of the cut paths and the opened neutral")
    args = ap.parse_args(argv)
    opened = run(args)
    if args.preview:
        _preview(Path(args.preview), opened)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
