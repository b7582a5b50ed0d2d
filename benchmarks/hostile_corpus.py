"""The hostile-input corpus's table for the README: inputs by kind, outcomes, worst time and
memory (every input through every command and loader, as ``tests/hostile/test_corpus.py``).

    .venv/bin/python benchmarks/hostile_corpus.py [--readme]

With ``--readme`` the table between the ``hostile-corpus`` markers of README.md is replaced.
"""

from __future__ import annotations

import argparse
import platform
import re
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.hostile.runner import MEMORY_LIMIT, TIME_LIMIT, run_all, table  # noqa: E402

BEGIN, END = "<!-- hostile-corpus -->", "<!-- /hostile-corpus -->"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--readme", action="store_true", help="write the table into README.md")
    args = p.parse_args()
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        cases, runs = run_all(Path(tmp) / "corpus")
    seconds = time.perf_counter() - start
    failed = [r for r in runs if r.problem]
    for r in failed:
        print(f"FAIL {r.case} [{r.command}]: {r.problem}")
    text = (
        f"{table(cases, runs)}\n\n"
        f"*{len(cases)} inputs, {len(runs)} runs, {len(failed)} failed; bounds per run "
        f"{TIME_LIMIT:.0f} s and {MEMORY_LIMIT >> 20} MiB of resident memory added; "
        f"{seconds:.0f} s in all ({platform.machine()}, {time.strftime('%Y-%m-%d')}, "
        f"`.venv/bin/python benchmarks/hostile_corpus.py --readme`).*"
    )
    print(text)
    if args.readme:
        readme = ROOT / "README.md"
        old = readme.read_text()
        if BEGIN not in old:
            raise SystemExit(f"README.md has no {BEGIN} marker")
        new = re.sub(
            re.escape(BEGIN) + ".*?" + re.escape(END),
            lambda _: f"{BEGIN}\n{text}\n{END}",
            old,
            flags=re.S,
        )
        readme.write_text(new)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
