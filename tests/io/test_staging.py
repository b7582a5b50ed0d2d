"""Groups of files committed together, and the recovery after a killed run."""

from __future__ import annotations

import json
import subprocess
import sys

from app.io import staging
from app.io.atomic import atomic_write_text, writer_tag


def _dead_tag() -> str:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return f"{writer_tag().rpartition('-')[0]}-{p.pid}"


def test_a_committed_group_replaces_its_files_and_removes_its_older_ones(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "a.glb").write_text("old")
    (out / "a_smile.obj").write_text("old")  # the older run's, not written again
    (out / "b.glb").write_text("another target's")
    area = staging.new_staging_area(out)
    group = staging.group_folder(area, "a")
    (group / "a.glb").write_text("new")
    staging.commit_group(group, out, ["a.glb"], ["a_smile.obj"], {"entry": 1})
    assert (out / "a.glb").read_text() == "new"
    assert not (out / "a_smile.obj").exists()
    assert (out / "b.glb").read_text() == "another target's"
    assert json.loads((group / staging.READY).read_text())["payload"] == {"entry": 1}
    staging.release_group(group)
    staging.discard_area(area)
    assert sorted(p.name for p in out.iterdir()) == ["a.glb", "b.glb"]


def test_recovery_finishes_committed_groups_and_discards_the_rest(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    for name in ("a.glb", "a.obj", "b.glb"):
        (out / name).write_text("old")
    # a killed run: "a" committed and half moved, "b" still being written
    area = out / f"{staging.STAGING_PREFIX}{_dead_tag()}-0000abcd"
    a, b = area / "a", area / "b"
    a.mkdir(parents=True)
    b.mkdir()
    (a / "a.glb").write_text("new")
    note = {"files": ["a.glb", "a.obj"], "remove": [], "payload": {"target": "a"}}
    atomic_write_text(a / staging.READY, json.dumps(note))
    (out / "a.obj").write_text("new")  # already moved before the kill
    (b / "b.glb").write_text("half")
    (out / f".b.glb.{_dead_tag()}.abcd1234.tmp").write_text("half")
    # and a live run's area (this process): not touched
    live = staging.new_staging_area(out)
    (staging.group_folder(live, "c") / "c.glb").write_text("in progress")
    seen = []
    counts = staging.recover_folder(out, seen.extend)
    assert counts == {"finished": 1, "discarded": 1, "temporaries": 1}
    assert seen == [{"target": "a"}]
    assert {p.name: p.read_text() for p in out.iterdir() if p.is_file()} == {
        "a.glb": "new",
        "a.obj": "new",
        "b.glb": "old",
    }
    assert [p.name for p in out.iterdir() if p.is_dir()] == [live.name]
    # run again (a recovery killed half way): nothing more to do, nothing changes
    assert staging.recover_folder(out, seen.extend) == {
        "finished": 0,
        "discarded": 0,
        "temporaries": 0,
    }
