"""Driving a server with `wrk` (Debian package; `scripts/system_deps.sh bench` installs it): a
load generator in C that outruns a one-worker Python server, so what it measures is the server.

`wrk_run` runs it pinned to its own core (`taskset`) and parses its summary; `CHOICE_LUA` posts
one choice per request, each for a different participant enrolled beforehand, read from a file
of tokens (every thread takes every n-th token, so no participant is posted twice).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

CHOICE_LUA = r"""
local tokens = {}
for line in io.lines(os.getenv("STRIDELAB_WRK_TOKENS")) do tokens[#tokens + 1] = line end
local threads = {}
function setup(thread)
  thread:set("tid", #threads)
  table.insert(threads, thread)
end
function init(args)
  nthreads = tonumber(os.getenv("STRIDELAB_WRK_THREADS"))
  counter = 0
  wrk.method = "POST"
  wrk.headers["Content-Type"] = "application/json"
end
function request()
  local k = tid + counter * nthreads + 1
  counter = counter + 1
  if k > #tokens then k = ((k - 1) % #tokens) + 1 end
  local body = string.format('{"id": "wrk-choice-%08d", "position": 0}', k)
  return wrk.format(nil, "/api/v1/participants/" .. tokens[k] .. "/choice", nil, body)
end
"""


class WrkError(RuntimeError):
    """wrk is missing or its run failed; the message says how to fix it."""


@dataclass(frozen=True)
class WrkResult:
    requests: int
    seconds: float
    requests_per_s: float
    non_2xx: int
    socket_errors: int
    latency_ms: dict[str, float]  # p50, p90, p99

    def line(self) -> str:
        lat = self.latency_ms
        return (f"{self.requests_per_s:8.1f} req/s ({self.requests} in {self.seconds:.1f} s; "
                f"p50 {lat.get('50', float('nan')):.1f} ms, p99 {lat.get('99', float('nan')):.1f} "
                f"ms; non-2xx {self.non_2xx}, socket errors {self.socket_errors})")  # fmt: skip


def wrk_path() -> str:
    found = shutil.which("wrk")
    if not found:
        raise WrkError("wrk is not installed: run `scripts/system_deps.sh bench` (Debian's wrk)")
    return found


def _ms(value: str, unit: str) -> float:
    return float(value) * {"us": 0.001, "ms": 1.0, "s": 1000.0, "m": 60000.0}[unit]


def parse(output: str) -> WrkResult:
    total = re.search(r"(\d+) requests in ([\d.]+)(us|ms|s|m)", output)
    rate = re.search(r"Requests/sec:\s+([\d.]+)", output)
    if not total or not rate:
        raise WrkError(f"wrk: unexpected output:\n{output[-1500:]}")
    non2xx = re.search(r"Non-2xx or 3xx responses: (\d+)", output)
    sock = re.search(r"Socket errors: connect (\d+), read (\d+), write (\d+), timeout (\d+)",
                     output)  # fmt: skip
    latency = {m.group(1): _ms(m.group(2), m.group(3))
               for m in re.finditer(r"^\s+(50|75|90|99)%\s+([\d.]+)(us|ms|s|m)\s*$", output,
                                    re.MULTILINE)}  # fmt: skip
    return WrkResult(
        requests=int(total.group(1)),
        seconds=_ms(total.group(2), total.group(3)) / 1000.0,
        requests_per_s=float(rate.group(1)),
        non_2xx=int(non2xx.group(1)) if non2xx else 0,
        socket_errors=sum(int(x) for x in sock.groups()) if sock else 0,
        latency_ms=latency,
    )


def wrk_run(url: str, *, seconds: float, connections: int, threads: int = 1,
            script: Path | None = None, env: dict[str, str] | None = None,
            cpu: int | None = None) -> WrkResult:  # fmt: skip
    """One wrk run against `url`; `cpu` pins wrk to that core (the server runs on another)."""
    cmd = [wrk_path(), "--latency", "-t", str(threads), "-c", str(connections),
           "-d", f"{max(1, round(seconds))}s"]  # fmt: skip
    if script is not None:
        cmd += ["-s", str(script)]
    cmd.append(url)
    if cpu is not None and shutil.which("taskset"):
        cmd = ["taskset", "-c", str(cpu), *cmd]
    full_env = {**os.environ, "STRIDELAB_WRK_THREADS": str(threads), **(env or {})}
    done = subprocess.run(cmd, capture_output=True, text=True, env=full_env,
                          timeout=seconds + 60)  # fmt: skip
    if done.returncode != 0:
        raise WrkError(f"wrk exited with {done.returncode}: {done.stderr[-1500:]}")
    return parse(done.stdout)
