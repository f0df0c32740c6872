"""`make bench`: run every benchmark script under bench/ and write bench/RESULTS.md.

Each script prints its own figures (with the baseline measured in the same run and the ratio
against its goal); this runner records them verbatim with the machine they ran on.
"""

from __future__ import annotations

import os
import platform
import re
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

BENCH_DIR = Path(__file__).resolve().parent


def _sections(text: str) -> dict[str, str]:
    """The `## <script>.py:` sections of an existing RESULTS.md, by script name (a script's own
    output sits in a code fence and may hold `##` lines of its own)."""
    out: dict[str, str] = {}
    name: str | None = None
    fenced = False
    for line in text.splitlines(keepends=True):
        if line.startswith("```"):
            fenced = not fenced
        heading = None if fenced else re.match(r"## (\S+\.py): ", line)
        if heading:
            name = heading.group(1)
            out[name] = ""
        if name is not None:
            out[name] += line
    return {k: v.rstrip("\n") + "\n" for k, v in out.items()}


def main(argv: list[str] | None = None) -> int:
    """Run every script (no arguments) or only the named ones; a partial run replaces those
    scripts' sections of RESULTS.md and keeps the others, each section stamped with its time."""
    names = list(sys.argv[1:] if argv is None else argv)
    every = sorted(p for p in BENCH_DIR.glob("*.py") if not p.name.startswith(("_", "run_all")))
    unknown = sorted(set(names) - {p.name for p in every})
    if unknown:
        print(f"unknown benchmark(s): {', '.join(unknown)}; known: "
              f"{', '.join(p.name for p in every)}", file=sys.stderr)  # fmt: skip
        return 2
    scripts = [p for p in every if not names or p.name in names]
    results = BENCH_DIR / "RESULTS.md"
    kept = _sections(results.read_text()) if names and results.exists() else {}
    if kept:
        # Sections written before headings carried a time keep the old file's run time.
        found = re.search(r"on (\d{4}-\d\d-\d\d \d\d:\d\d) UTC", results.read_text())
        when = f"{found.group(1)} UTC" if found else "an earlier run"
        for name, text in kept.items():
            head, rest = text.split("\n", 1)
            if not re.search(r"\d\d:\d\d UTC$", head):
                kept[name] = f"{head}, {when}\n{rest}"
    sections = []
    failed = []
    for script in scripts:
        print(f"== {script.name}", flush=True)
        start = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, str(script)], capture_output=True, text=True, cwd=BENCH_DIR.parent
        )
        wall = time.perf_counter() - start
        print(proc.stdout, end="")
        if proc.returncode != 0:
            failed.append(script.name)
            print(proc.stderr, file=sys.stderr)
        status = "ok" if proc.returncode == 0 else f"FAILED (exit {proc.returncode})"
        body = proc.stdout.strip() or "(no output)"
        if proc.returncode != 0:
            body += "\n" + proc.stderr.strip()[-2000:]
        stamp = f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC"
        kept[script.name] = (
            f"## {script.name}: {status}, {wall:.1f} s, {stamp}\n\n```\n{body}\n```\n"
        )
    sections = [kept[name] for name in sorted(kept)]
    header = (
        "# Benchmark results\n\n"
        f"Written by `make bench` (last run {datetime.now(UTC):%Y-%m-%d %H:%M} UTC; a section's "
        "own time is in its heading); "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}. "
        "Each script measures its baseline in the same run.\n\n"
    )
    (BENCH_DIR / "RESULTS.md").write_text(header + "\n".join(sections))
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
