"""`make bench`: run every benchmark script under bench/ and write bench/RESULTS.md.

Each script prints its own figures (with the baseline measured in the same run and the ratio
against its goal); this runner records them verbatim with the machine they ran on.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

BENCH_DIR = Path(__file__).resolve().parent


def main() -> int:
    scripts = sorted(p for p in BENCH_DIR.glob("*.py") if not p.name.startswith(("_", "run_all")))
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
        sections.append(f"## {script.name}: {status}, {wall:.1f} s\n\n```\n{body}\n```\n")
    header = (
        "# Benchmark results\n\n"
        f"Written by `make bench` on {datetime.now(UTC):%Y-%m-%d %H:%M} UTC; "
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
