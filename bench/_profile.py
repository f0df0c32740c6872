"""Where a server's time goes during a benchmark run: `py-spy` (a sampling profiler, dev
dependency) records the server process, and `breakdown` sums the samples under one function by
the functions it calls."""

from __future__ import annotations

import collections
import re
import shutil
import subprocess
import sys
from pathlib import Path


def start_recording(pid: int, seconds: float, out: Path) -> subprocess.Popen[bytes] | None:
    """py-spy sampling `pid` for `seconds` into `out` (collapsed stacks); None without py-spy."""
    beside = Path(sys.executable).with_name("py-spy")  # the venv's, when PATH does not hold it
    spy = str(beside) if beside.is_file() else shutil.which("py-spy")
    if spy is None:
        return None
    return subprocess.Popen(
        [spy, "record", "--pid", str(pid), "--duration", str(max(1, round(seconds))),
         "--rate", "200", "--format", "raw", "--nonblocking", "-o", str(out)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip


def _name(frame: str) -> str:
    m = re.match(r"(.*) \((.*):\d+\)", frame)
    if not m:
        return frame
    where = m.group(2).split("site-packages/")[-1]
    return f"{m.group(1)} ({where.split('/app/', 1)[-1] if '/app/' in where else where})"


def breakdown(raw: Path, roots: list[str], top: int = 8) -> list[str]:
    """Per root function (a name as `_name` writes it, matched as a prefix), its share of all
    samples and its callees' shares of its own."""
    stacks = []
    for line in raw.read_text().splitlines():
        stack, _sep, n = line.strip().rpartition(" ")
        if stack and n.isdigit():  # py-spy can leave a torn last line when stopped
            stacks.append(([_name(f) for f in stack.split(";")], int(n)))
    total = sum(n for _, n in stacks) or 1
    out = []
    for root in roots:
        below: collections.Counter[str] = collections.Counter()
        inside = 0
        for frames, n in stacks:
            hit = next((i for i, f in enumerate(frames) if f.startswith(root)), None)
            if hit is None:
                continue
            inside += n
            below[frames[hit + 1] if hit + 1 < len(frames) else "(its own code)"] += n
        out.append(f"    {root}: {100 * inside / total:.1f}% of the server's samples")
        for name, n in below.most_common(top):
            out.append(f"      {100 * n / max(inside, 1):5.1f}% {name}")
    return out
