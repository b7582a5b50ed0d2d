"""Files dropped on the window: a project (``.json``) is opened, a mesh is imported as a
target (several meshes, several targets); anything else is refused in one line."""

from __future__ import annotations

from pathlib import Path

from PySide6.QtGui import QDragEnterEvent, QDropEvent


def _paths(event) -> list[Path]:
    mime = event.mimeData()
    if not mime.hasUrls():
        return []
    return [Path(u.toLocalFile()) for u in mime.urls() if u.isLocalFile()]


def kind_of(path: Path) -> str | None:
    """ "project", "mesh" or ``None`` (not something the window opens)."""
    from app.io.meshes import SUPPORTED_READ

    suffix = path.suffix.lower()
    if suffix == ".json":
        return "project"
    if suffix in SUPPORTED_READ:
        return "mesh"
    return None


def drag_enter(win, event: QDragEnterEvent) -> None:
    if any(kind_of(p) for p in _paths(event)):
        event.acceptProposedAction()
    else:
        event.ignore()


def open_paths(win, paths: list[Path]) -> list[str]:
    """Open what ``paths`` are (see the module); returns what was done, per file."""
    done = []
    projects = [p for p in paths if kind_of(p) == "project"]
    meshes = [p for p in paths if kind_of(p) == "mesh"]
    refused = [p for p in paths if kind_of(p) is None]
    if projects:
        if win.files.maybe_save() and win.load(projects[0]):
            done.append(f"opened {projects[0].name}")
    for m in meshes:
        win.import_target_path(m)
        done.append(f"importing {m.name} as a target")
    if refused:
        names = ", ".join(p.name for p in refused)
        done.append(f"not a project or a mesh: {names}")
    win.statusBar().showMessage("Dropped: " + "; ".join(done), 8000)
    return done


def drop(win, event: QDropEvent) -> None:
    paths = _paths(event)
    if not paths:
        event.ignore()
        return
    event.acceptProposedAction()
    open_paths(win, paths)
