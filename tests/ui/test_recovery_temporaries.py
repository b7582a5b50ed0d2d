"""The application's next start sweeps what a killed autosave or save left (issue 17)."""

from __future__ import annotations

import subprocess
import sys

from app.io.atomic import writer_tag
from app.model.project import load_project

from .test_project import edit_something


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_the_next_start_removes_a_killed_autosave_s_temporaries(window_factory, project, tmp_path):
    win = window_factory(project)
    path = tmp_path / "p.json"
    win.save_to(path)
    edit_something(win)
    assert win.write_recovery()
    # a later autosave and a save were killed before their rename
    host = writer_tag().rpartition("-")[0]
    pid = _dead_pid()
    left = [
        tmp_path / "recovery" / f".recovery.json.{host}-{pid}.abcd1234.tmp",
        tmp_path / "recovery" / f".recovery.meta.json.{host}-{pid}.efgh5678.tmp",
        tmp_path / f".p.json.{host}-{pid}.ijkl9012.tmp",
    ]
    for f in left:
        f.write_text('{"half": ')
    fresh = window_factory(load_project(path))
    assert not left[0].exists() and not left[1].exists()  # swept at start
    assert fresh.recovery_available() is not None  # the autosave itself is kept
    assert fresh.load(path)
    assert not left[2].exists()  # opening the project sweeps its own
    assert sorted(p.name for p in tmp_path.glob(".*.tmp")) == []
