"""Cloning the library onto the current target (for the preview and the residuals panel)
and exporting targets × expressions, both in worker threads."""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import QObject

from app.core.errors import InputError
from app.ui.dialogs import ExportDialog
from app.ui.modal import run_loop
from app.ui.workers import Job


class Exporter(QObject):
    """Clone and export for ``win`` (its document, preview, residuals panel and settings).

    Attributes
    ----------
    last_export : list of Path or None
        The files the last export wrote.
    """

    def __init__(self, win, settings):
        super().__init__(win)
        self.win = win
        self.doc = win.doc
        self.preview = win.preview
        self.settings = settings
        self.last_export: list[Path] | None = None

    def clone(self, names: list[str]) -> Job | None:
        """Clone the named expressions onto the current target, in a worker thread."""
        win, doc = self.win, self.doc
        target = doc.target
        if target is None:
            win.tasks.error_dialog("Clone", "There is no target: import a mesh as a target first.")
            return None
        lib = doc.library
        names = [n for n in names if n in lib.expression_names()]
        if not names:
            return None
        char = doc.character(target)
        keys = {n: self.preview.clone_key(target, n) for n in names}
        from app.jobs import clone_to_target

        def work(progress):
            return clone_to_target(lib, char, names, progress)

        def done(result):
            live = any(t is target for t in doc.project.targets)
            for c in result.clones:
                if live:
                    self.preview.store_clone(target, keys[c.expression], c)
            win.residuals.show_results(target.name, result.clones)
            win.residuals_dock.raise_()
            ok = sum(c.ok for c in result.clones)
            win.statusBar().showMessage(
                f"Cloned {len(result.clones)} expression(s) onto "
                f"{target.name}: {ok} within tolerance",
                8000,
            )

        return win.tasks.start_job(f"Cloning onto {target.name}", work, done)

    def export_dialog(self) -> None:
        doc = self.doc
        if not doc.project.targets:
            self.win.tasks.error_dialog(
                "Export", "There is no target to export: import a mesh as a target first."
            )
            return
        folder = self.settings.value("export_folder", str(Path.home() / "exports"))
        d = ExportDialog(
            [t.name for t in doc.project.targets],
            doc.target.name if doc.target else None,
            doc.library.expression_names(),
            str(folder),
            self.win,
            with_residuals=doc.project.residuals.names(doc.library),
            residuals_on=self.preview.with_residuals,
        )
        if run_loop(d):
            c = d.choices()
            self.settings.setValue("export_folder", str(c["folder"]))
            self.export(
                c["targets"],
                c["expressions"],
                c["folder"],
                glb=c["glb"],
                obj=c["obj"],
                ply=c["ply"],
                usd=c.get("usd", False),
                library=c["library"],
                residuals=c["residuals"],
            )

    def export(
        self,
        targets: list[str],
        expressions: list[str],
        folder: Path,
        glb: bool = True,
        obj: bool = False,
        ply: bool = False,
        library: bool = True,
        residuals: bool = False,
        usd: bool = False,
    ) -> Job | None:
        """Clone and write the chosen targets × expressions, in a worker thread; with
        ``residuals``, the project's kept per-vertex residuals are added (not rules)."""
        from app.core.errors import MeshError
        from app.jobs import clone_to_target, export_target
        from app.model.library import save_library

        doc = self.doc
        lib = doc.library
        chars = [doc.character(t) for t in doc.project.targets if t.name in targets]
        names = [n for n in lib.expression_names() if n in expressions]
        if not chars or not (names or library):
            return None
        folder = Path(folder)
        store = doc.project.residuals if residuals else None

        def work(progress):
            written = []
            total = len(chars) * len(names)
            if library:
                p = folder / "library.json"
                save_library(p, lib)
                written.append(p)
            for i, char in enumerate(chars):
                if not names:
                    break
                try:
                    res = clone_to_target(
                        lib,
                        char,
                        names,
                        progress,
                        offset=i * len(names),
                        total=total,
                        residuals=store,
                    )
                except InputError as exc:
                    raise InputError(f"{char.name}: {exc}") from None
                try:
                    written += export_target(
                        res, folder, glb=glb, obj=obj, ply=ply, usd="usda" if usd else None
                    )
                except MeshError:
                    raise
                except OSError as exc:
                    raise InputError(f"{folder}: {exc}") from None
            progress(total, total, "done")
            return written

        def done(written):
            self.last_export = written
            self.win.statusBar().showMessage(f"Exported {len(written)} file(s) to {folder}", 10000)

        return self.win.tasks.start_job("Exporting", work, done)
