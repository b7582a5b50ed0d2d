"""Start-up time: from ``python main.py`` to the first window on the screen, against a bare
PySide6 window in the same run (the floor no Qt application can go below).

A script, not a test::

    xvfb-run -a -s "-screen 0 1600x1000x24" .venv/bin/python benchmarks/bench_startup.py
    ... bench_startup.py --before da8b4f6 --repeat 5 [--project P.json]

Each start is a fresh child process (cold interpreter, warm disk cache: the first run of each
is a warm-up and not counted). The child runs ``main.py`` through a small probe that wraps
``QWidget.show``: once the first top-level window is shown, the probe waits for its native
window to be exposed (mapped and painted by the X server) and prints the wall clock; the parent
takes the difference from the moment it started the child. Then the probe ends the child.
``--before REV`` runs the same on a commit's tree (``git archive`` into
``benchmarks/.cache/startup/``), the runs alternating so that the shared machine's load falls on
both alike. ``--importtime`` prints the slowest imports of the current tree's start instead.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CACHE = ROOT / "benchmarks" / ".cache" / "startup"
sys.path.insert(0, str(ROOT))
from benchmarks.bench_big import checkout  # noqa: E402

PROBE = r"""
import os, sys, time
sys.path.insert(0, os.getcwd())
sys.argv = ["main.py", *sys.argv[1:]]
from PySide6.QtCore import QTimer
from PySide6.QtWidgets import QApplication, QWidget

_show = QWidget.show
_seen = []

def _check(w):
    h = w.windowHandle()
    if h is not None and h.isExposed():
        print(f"SHOWN {time.time():.6f} {type(w).__name__}", flush=True)
        os._exit(0)
    QTimer.singleShot(2, lambda: _check(w))

def show(self):
    _show(self)
    if self.isWindow() and not _seen:
        _seen.append(self)
        QTimer.singleShot(0, lambda: _check(self))

QWidget.show = show
if os.environ.get("PROBE_BARE"):
    app = QApplication(sys.argv[:1])
    w = QWidget()
    w.resize(1560, 960)
    w.show()
    app.exec()
else:
    from app.cli import main
    sys.exit(main(sys.argv[1:]))
"""


def one_start(tree: Path, args: list[str], bare: bool, settings: Path) -> float:
    env = dict(os.environ, XDG_CONFIG_HOME=str(settings), PYTHONDONTWRITEBYTECODE="1")
    env.pop("PROBE_BARE", None)
    if bare:
        env["PROBE_BARE"] = "1"
    py = str(ROOT / ".venv" / "bin" / "python")
    t0 = time.time()
    p = subprocess.run(
        [py, "-c", PROBE, *args], cwd=tree, env=env, capture_output=True, text=True, timeout=120
    )
    for line in p.stdout.splitlines():
        if line.startswith("SHOWN "):
            return float(line.split()[1]) - t0
    raise RuntimeError(f"no window shown (exit {p.returncode}): {p.stderr.strip()[-400:]}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--before", metavar="REV", help="also start the application at this commit")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--project", help="a project file to open (default: the bundled project)")
    ap.add_argument("--importtime", action="store_true", help="the slowest imports instead")
    args = ap.parse_args(argv)
    if not os.environ.get("DISPLAY"):
        print("needs a display: run under xvfb-run (see the docstring)", file=sys.stderr)
        return 2
    app_args = [args.project] if args.project else []
    settings = CACHE / "settings"  # no recovery offer, no recent files of the user's
    settings.mkdir(parents=True, exist_ok=True)
    if args.importtime:
        return importtime(app_args, settings)
    runs: list[tuple[str, Path, bool]] = [("bare PySide6 window", ROOT, True)]
    if args.before:
        runs.append((f"before ({args.before})", checkout(args.before, CACHE), False))
    runs.append(("after (this tree)", ROOT, False))
    times: dict[str, list[float]] = {label: [] for label, _, _ in runs}
    for _label, tree, bare in runs:  # warm-up: disk cache, numba's on-disk kernels
        one_start(tree, app_args, bare, settings)
    for _ in range(args.repeat):
        for label, tree, bare in runs:
            times[label].append(one_start(tree, app_args, bare, settings))
    print(f"time to the first window shown, {args.repeat} starts each (after a warm-up)")
    print(f"{'':<24} {'median':>8} {'min':>8} {'max':>8}   all")
    bare_median = statistics.median(times[runs[0][0]])
    for label, _, _ in runs:
        t = times[label]
        med = statistics.median(t)
        extra = "" if label == runs[0][0] else f"   (bare + {med - bare_median:.2f} s)"
        print(
            f"{label:<24} {med:>7.2f}s {min(t):>7.2f}s {max(t):>7.2f}s   "
            + " ".join(f"{x:.2f}" for x in t)
            + extra
        )
    print(f"load average {os.getloadavg()[0]:.1f}, nproc {os.cpu_count()}")
    return 0


def importtime(app_args: list[str], settings: Path) -> int:
    env = dict(os.environ, XDG_CONFIG_HOME=str(settings), PYTHONDONTWRITEBYTECODE="1")
    py = str(ROOT / ".venv" / "bin" / "python")
    p = subprocess.run(
        [py, "-X", "importtime", "-c", PROBE, *app_args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    rows = []
    for line in p.stderr.splitlines():
        if line.startswith("import time:") and "|" in line:
            _, cum_us, name = (x.strip() for x in line.split("|"))
            try:
                rows.append((int(cum_us), name))
            except ValueError:
                continue
    for cum, name in sorted(rows, reverse=True)[:30]:
        print(f"{cum / 1e6:7.3f} s  {name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
