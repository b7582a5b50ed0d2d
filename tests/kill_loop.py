"""A process for the kill tests to SIGKILL: it writes the same files over and over, two
variants in turn, until it is killed (``tests/test_kill_during_write.py``).

``python -m tests.kill_loop clone WORKSPACE OUT`` runs ``clone`` (variants
:data:`CLONE_VARIANTS`) into ``OUT``; ``python -m tests.kill_loop project WORKSPACE FOLDER``
saves two projects in turn to ``FOLDER/project.json`` and autosaves them as the application
does (``FOLDER/recovery/recovery.json`` and its ``.meta.json``). It prints ``ready`` once its
imports are done (for ``clone``, after a first run elsewhere, and ``done`` after each run), so
that a kill lands in the writing loop.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

#: Two runs that write different files for the same targets: (expressions, format option).
CLONE_VARIANTS = {
    "a": (("smile", "jaw_open"), "--obj"),
    "b": (("brow_up_r",), "--ply"),
}


def clone_args(workspace: Path, out: Path, variant: str) -> list[str]:
    ws = Path(workspace)
    expressions, fmt = CLONE_VARIANTS[variant]
    return [
        "clone",
        "--library",
        str(ws / "library.json"),
        "--mesh",
        str(ws / "one" / "target.obj"),
        str(ws / "two" / "target.obj"),
        "--out",
        str(out),
        "--name",
        "folder",
        "-q",
        "--expression",
        *expressions,
        fmt,
    ]


def projects(workspace: Path):
    """Two projects of the workspace that differ (their current target and library name)."""
    from app.io.meshes import read_mesh
    from app.model.landmarks import load_landmarks
    from app.model.library import load_library
    from app.model.project import ModelEntry, Project

    ws = Path(workspace)
    out = []
    for k, name in enumerate(("first", "second")):
        entries = []
        for sub in ("one", "two"):
            mesh = read_mesh(ws / sub / "target.obj")
            lms = load_landmarks(ws / sub / "target.landmarks.json", mesh=mesh)
            entries.append(ModelEntry(sub, ws / sub / "target.obj", mesh, lms))
        library = dataclasses.replace(load_library(ws / "library.json"), name=name)
        out.append(Project(entries[0], entries[1:] * 3, library, None, k))
    return out


def autosave(folder: Path, project) -> None:
    """What the application's autosave writes (``ProjectFiles.write_recovery``)."""
    from app.io.atomic import atomic_write_text
    from app.model.project import write_project

    f = folder / "recovery" / "recovery.json"
    f.parent.mkdir(parents=True, exist_ok=True)
    write_project(f, project)
    meta = {"project_path": str(folder / "project.json"), "time": project.library.name}
    atomic_write_text(f.with_suffix(".meta.json"), json.dumps(meta) + "\n")


def main(argv: list[str]) -> None:
    kind, workspace, out = argv[0], Path(argv[1]), Path(argv[2])
    if kind == "clone":
        import tempfile

        from app.cli import main as cli

        with tempfile.TemporaryDirectory() as scratch:  # imports and compiled kernels loaded
            cli(clone_args(workspace, Path(scratch), "a"))
        print("ready", flush=True)
        k = 0
        while True:
            cli(clone_args(workspace, out, "ab"[k % 2]))
            print("done", flush=True)
            k += 1
    else:
        from app.model.project import save_project

        pair = projects(workspace)
        print("ready", flush=True)
        k = 0
        while True:
            project = pair[k % 2]
            save_project(out / "project.json", project)
            autosave(out, project)
            k += 1


if __name__ == "__main__":
    main(sys.argv[1:])
