"""Benchmark of the first `make demo`: a fresh clone of this repository's HEAD, `make demo` in it
(the virtual environment installed from the package cache, the default set built, the demo served),
timed until the demo's participant page answers; then the server is stopped and the clone removed.

    python bench/demo.py [--timeout-s 1200] [--port 8000]

Prints the install time (until .venv/.installed exists), the time until the page answers, the
build's own stage times from the set's manifest, and the load average before and after. The clone
sees the motion-capture clips through a `shared` folder beside it, as a checkout does. Goal: the
whole first run under 5 minutes on a quiet 2-core machine with a warm package cache.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
GOAL_S = 300.0


def _answers(url: str) -> bool:
    try:
        with urllib.request.urlopen(url, timeout=2) as response:  # noqa: S310 - our own server
            return response.status == 200
    except OSError:
        return False


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--timeout-s", type=float, default=1200.0)
    parser.add_argument("--port", type=int, default=8000)
    args = parser.parse_args(argv)
    if _answers(f"http://127.0.0.1:{args.port}/health/live"):
        print(f"port {args.port} already serves something: stop it first", file=sys.stderr)
        return 2
    shared = (REPO.parent / "shared").resolve()
    root = Path(tempfile.mkdtemp(prefix="stridelab-demo-bench-"))
    clone = root / "main"
    load_before = os.getloadavg()
    try:
        subprocess.run(["git", "clone", "-q", str(REPO), str(clone)], check=True)
        if shared.is_dir():
            (root / "shared").symlink_to(shared)
        env = {k: v for k, v in os.environ.items()
               if not k.startswith(("STRIDELAB_", "VIRTUAL_ENV"))}
        env["PATH"] = ":".join(p for p in env.get("PATH", "").split(":") if ".venv" not in p)
        log = (root / "demo.log").open("wb")
        start = time.perf_counter()
        proc = subprocess.Popen(["make", "demo"], cwd=clone, env=env, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True)
        installed_s = served_s = None
        page = f"http://127.0.0.1:{args.port}/e/demo"
        while time.perf_counter() - start < args.timeout_s and proc.poll() is None:
            now = time.perf_counter() - start
            if installed_s is None and (clone / ".venv" / ".installed").exists():
                installed_s = now
            if _answers(page):
                served_s = now
                break
            time.sleep(0.5)
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
        log.close()
        load_after = os.getloadavg()
        if served_s is None:
            tail = (root / "demo.log").read_text(errors="replace")[-3000:]
            print(f"the demo did not serve within {args.timeout_s:g} s; its output ends:\n{tail}")
            return 1
        manifests = list((clone / "var").glob("**/manifest.json"))
        print(f"cpu cores: {os.cpu_count()}")
        print(f"load average before (1, 5, 15 min): "
              f"{load_before[0]:.1f}, {load_before[1]:.1f}, {load_before[2]:.1f}")
        print(f"install (venv and packages from the cache): {installed_s:.1f} s")
        for path in manifests:
            manifest = json.loads(path.read_text())
            source = manifest.get("source", {})
            print(f"set {manifest.get('set_id')}: {source.get('kind')} "
                  f"{source.get('runner') or source.get('clip') or ''}, "
                  f"{len(manifest.get('levels', []))} levels")
            for stage, seconds in sorted(manifest.get("timings_s", {}).items()):
                print(f"    {stage}: {float(seconds):.1f} s")
        print(f"first page served after: {served_s:.1f} s (goal < {GOAL_S:.0f} s: "
              f"{'pass' if served_s < GOAL_S else 'FAIL'})")
        print(f"load average after (1, 5, 15 min): "
              f"{load_after[0]:.1f}, {load_after[1]:.1f}, {load_after[2]:.1f}")
        return 0
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
