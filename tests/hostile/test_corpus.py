"""Every hostile input of the corpus through every command and loader (issue 17): refused in one
line with exit status 2, nothing written or changed on disk, no warning, within time and
memory (``tests/hostile/runner.py`` says what each run must keep)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tests.hostile.corpus import FINDINGS

ROOT = Path(__file__).resolve().parents[2]


def test_every_bad_input_is_refused_by_every_command_and_loader(tmp_path):
    out = tmp_path / "runs.json"
    done = subprocess.run(
        [sys.executable, "-m", "tests.hostile.runner", "--json", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=1200,
    )
    assert out.exists(), done.stdout[-2000:] + done.stderr[-2000:]
    result = json.loads(out.read_text())
    cases, runs = result["cases"], result["runs"]
    assert len(cases) >= 100
    for finding in FINDINGS:  # every finding of the issue has inputs
        assert any(c["finding"] == finding for c in cases), finding
    commands = {r["command"] for r in runs}
    for command in ("measure", "clone", "apply", "record", "landmarks", "openings", "capture",
                    "render", "validate", "read_mesh", "load_project"):  # fmt: skip
        assert any(c.startswith(command) for c in commands), command
    ran = {r["case"] for r in runs}
    assert ran == {c["name"] for c in cases}
    failed = [f"{r['case']} [{r['command']}]: {r['problem']}" for r in runs if r["problem"]]
    assert not failed, "\n".join(failed[:30])
    assert done.returncode == 0, done.stdout[-2000:]
