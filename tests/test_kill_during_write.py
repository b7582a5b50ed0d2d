"""SIGKILL during writes, many times at seeded random moments, bounded in time: after the
next start every file is the old run's or the new run's, whole (a target's files all from one
run, the report saying which), and no temporary is left.

The process killed is ``tests/kill_loop.py``: it writes two variants in turn until killed.
``KILL_TEST_KILLS`` and ``KILL_TEST_SECONDS`` change how many kills and how long (defaults:
at least 8 kills, and more until a kill landed in a write; no new one after 60 s).
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from app.cli import main
from app.io.atomic import remove_stale_temporaries

from .kill_loop import CLONE_VARIANTS, autosave, clone_args, projects
from .test_cli_batch import make_batch_workspace

ROOT = Path(__file__).resolve().parent.parent
KILLS = int(os.environ.get("KILL_TEST_KILLS", "8"))
SECONDS = float(os.environ.get("KILL_TEST_SECONDS", "60"))


def _start(kind: str, workspace: Path, out: Path) -> subprocess.Popen:
    p = subprocess.Popen(
        [sys.executable, "-m", "tests.kill_loop", kind, str(workspace), str(out)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    assert p.stdout is not None and p.stdout.readline().strip() == "ready"
    return p


def _kill_at_random(p: subprocess.Popen, rng: random.Random, longest: float) -> float:
    wait = rng.uniform(0.0, longest)
    time.sleep(wait)
    p.send_signal(signal.SIGKILL)
    p.wait()
    return wait


def _temporaries(folder: Path) -> list[str]:
    return sorted(
        str(p.relative_to(folder))
        for p in folder.rglob("*")
        if p.name.endswith(".tmp") or p.name.startswith(".staging-")
    )


def test_clone_killed_anywhere_leaves_whole_targets_after_the_next_start(tmp_path):
    from app.cli.clone import recover_output

    ws = make_batch_workspace(tmp_path / "ws")
    # The reference of each variant: its files, byte for byte, per target.
    refs = {}
    for v in CLONE_VARIANTS:
        ref = tmp_path / f"ref_{v}"
        assert main(clone_args(ws, ref, v)) == 0
        refs[v] = {p.name: p.read_bytes() for p in ref.iterdir() if p.name != "clone_report.json"}
    report_of = {v: json.loads((tmp_path / f"ref_{v}/clone_report.json").read_text()) for v in refs}
    out = tmp_path / "out"
    rng = random.Random(1917)
    deadline = time.monotonic() + SECONDS
    kills, seen = 0, set()
    # at least KILLS kills, and on until both variants were seen committed (within the time)
    while (kills < KILLS or seen != set(CLONE_VARIANTS)) and time.monotonic() < deadline:
        p = _start("clone", ws, out)
        # After a first whole run (variant a everywhere), somewhere in the next two and a half
        # runs: the time of one is measured, the machine may be busy.
        t = time.monotonic()
        assert p.stdout is not None and p.stdout.readline().strip() == "done"
        _kill_at_random(p, rng, 2.5 * (time.monotonic() - t))
        kills += 1
        # The next start: what clone does first in its folder.
        recover_output(out, out / "clone_report.json")
        assert _temporaries(out) == []
        if not (out / "clone_report.json").exists():
            assert list(out.iterdir()) == []  # killed before any target was committed
            continue
        report = json.loads((out / "clone_report.json").read_text())
        on_disk = {f.name for f in out.iterdir()} - {"clone_report.json"}
        listed = set()
        for entry in report["targets"]:
            # which run wrote this target: its files say, and every one of them agrees
            names = [e["expression"] for e in entry["expressions"]]
            v = next(v for v in refs if list(CLONE_VARIANTS[v][0]) == names)
            seen.add(v)
            mine = {n for n in refs[v] if n.startswith(entry["target"] + ".")} | {
                n for n in refs[v] if n.startswith(entry["target"] + "_")
            }
            assert set(entry["files"]) == mine
            for name in mine:
                assert (out / name).read_bytes() == refs[v][name], (kills, name)
            ref_entry = next(t for t in report_of[v]["targets"] if t["target"] == entry["target"])
            assert [e["verdict"] for e in entry["expressions"]] == [
                e["verdict"] for e in ref_entry["expressions"]
            ]
            listed |= mine
        assert on_disk == listed  # no file that the report does not account for
    assert kills >= min(KILLS, 3)
    assert seen == set(CLONE_VARIANTS), "the kills never caught both variants committed"


def test_project_save_and_autosave_killed_anywhere_leave_old_or_new(tmp_path):
    from app.model.project import load_project, project_to_json

    ws = make_batch_workspace(tmp_path / "ws")
    folder = tmp_path / "proj"
    folder.mkdir()
    pair = projects(ws)
    texts = {project_to_json(p, folder / "project.json") for p in pair}
    recovery_texts = {project_to_json(p, folder / "recovery" / "recovery.json") for p in pair}
    assert len(texts) == 2
    # an old one, as a previous session left it
    from app.model.project import save_project

    save_project(folder / "project.json", pair[0])
    autosave(folder, pair[0])
    rng = random.Random(2026)
    deadline = time.monotonic() + SECONDS
    kills, caught = 0, set()
    # at least KILLS kills, and on until one landed during a write (within the time): on a
    # quiet machine a write is short and a few random kills can all miss it
    while (kills < KILLS or True not in caught) and time.monotonic() < deadline:
        p = _start("project", ws, folder)
        _kill_at_random(p, rng, 1.0)
        kills += 1
        left = _temporaries(folder)
        caught.add(bool(left))
        # The next start: the application sweeps its recovery folder, opening the project
        # sweeps the project's own temporaries (app.ui.window.files).
        remove_stale_temporaries(folder / "recovery")
        remove_stale_temporaries(folder, "project.json")
        assert _temporaries(folder) == []
        assert (folder / "project.json").read_text() in texts
        assert (folder / "recovery" / "recovery.json").read_text() in recovery_texts
        meta = json.loads((folder / "recovery" / "recovery.meta.json").read_text())
        assert meta["time"] in {"first", "second"}
        assert load_project(folder / "project.json").library.name in {"first", "second"}
    assert kills >= min(KILLS, 3)
    assert True in caught, "no kill landed during a write (no temporary was ever left)"


@pytest.mark.parametrize("alive", [False, True])
def test_a_temporary_is_removed_only_when_its_writer_is_gone(tmp_path, alive):
    from app.io.atomic import writer_tag

    p = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        if not alive:
            p.kill()
            p.wait()
        host = writer_tag().rpartition("-")[0]
        theirs = tmp_path / f".recovery.json.{host}-{p.pid}.abcd1234.tmp"
        old_style = tmp_path / ".recovery.json.k3j4h5g6.tmp"  # before writers were tagged
        other_host = tmp_path / ".recovery.json.elsewhere-1.abcd1234.tmp"  # young: kept
        users = tmp_path / ".notes.tmp"  # not one of ours
        for f in (theirs, old_style, other_host, users):
            f.write_text("x")
        removed = remove_stale_temporaries(tmp_path)
        assert sorted(removed) == sorted([old_style] + ([] if alive else [theirs]))
        assert other_host.exists() and users.exists()
    finally:
        p.kill()
        p.wait()
