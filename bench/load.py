"""Load benchmark: a real server process on loopback, scripted participants over HTTP.

Per backend (SQLite and, when reachable, PostgreSQL), two latency workloads, each with human
think times and prints of p50 and p99 per endpoint, errors, and choices stored against choices
acknowledged:

- `single`: P participants (default 500) arriving over A seconds, each doing the single-trial
  flow (pages, the first 64 KiB of each video by Range, batched view events, the choice);
- `study`: 200 participants over 300 s, each taking a study of 8 trials (2 blocks x 4 sets of 10
  levels, Williams orders, a break page between the blocks): per trial the page, the state, a
  Range request per video, two event batches and the choice.

Goal for both: p99 under 250 ms on every API call, no errors, stored = acknowledged. Throughput
under saturation is bench/saturation.py's (wrk, which outruns the server).

Only loopback addresses are used; every loop is bounded in count and time.
"""

from __future__ import annotations

import argparse
import asyncio
import re
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import httpx
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from app.config import Settings  # noqa: E402
from bench._backends import (  # noqa: E402
    SLUG,
    backend_urls,
    open_study_database,
    stored_choices,
)
from tests.support.participants import client_id, event_batch  # noqa: E402
from tests.support.server import ServerProcess  # noqa: E402

API_ENDPOINTS = ("state", "events", "choice")
STUDY_TRIALS = 8
CONSENT_RE = r'name="consent_version" value="(\d+)"'
HARD_LIMIT_S = 1800


class Recorder:
    def __init__(self) -> None:
        self.latencies_s: dict[str, list[float]] = defaultdict(list)
        self.errors: dict[str, int] = defaultdict(int)
        self.acknowledged = 0

    async def call(self, name: str, coro) -> httpx.Response | None:  # noqa: ANN001
        start = time.perf_counter()
        try:
            response = await coro
        except httpx.HTTPError:
            self.errors[name] += 1
            return None
        self.latencies_s[name].append(time.perf_counter() - start)
        if response.status_code >= 400:
            self.errors[name] += 1
        return response


async def _enroll(http: httpx.AsyncClient, base: str, pid: str, rec: Recorder) -> str | None:

    page = await rec.call(
        "consent_page", http.get(f"{base}/e/{SLUG}", params={"PROLIFIC_PID": pid})
    )
    if page is None or page.status_code != 200:
        return None
    match = re.search(CONSENT_RE, page.text)
    if match is None:
        rec.errors["consent_page"] += 1
        return None
    form = {"consent_version": match.group(1), "agree": "yes", "PROLIFIC_PID": pid}
    resp = await rec.call("consent_post", http.post(f"{base}/e/{SLUG}", data=form))
    if resp is None or resp.status_code != 303:
        return None
    return resp.headers["location"].rsplit("/", 1)[-1]


async def _participant(
    base: str,
    index: int,
    start_s: float,
    rng: np.random.Generator,
    rec: Recorder,
    think_scale: float,
) -> None:
    think = rng.uniform(0.5, 3.0, size=8) * think_scale
    await asyncio.sleep(start_s)
    async with httpx.AsyncClient(timeout=30.0, follow_redirects=False) as http:
        token = await _enroll(http, base, f"load{index:06d}", rec)
        if token is None:
            return
        await asyncio.sleep(think[0])
        await rec.call("choice_page", http.get(f"{base}/p/{token}"))
        api = f"{base}/api/v1/participants/{token}"
        state = await rec.call("state", http.get(api))
        if state is None or state.status_code != 200:
            return
        stimuli = state.json()["stimuli"]
        for stim in stimuli:
            await rec.call(
                "video_range",
                http.get(f"{base}{stim['video_url']}", headers={"Range": "bytes=0-65535"}),
            )
        for round_ in range(3):
            await asyncio.sleep(think[1 + round_])
            await rec.call(
                "events", http.post(f"{api}/events", json=event_batch(8, round_ % len(stimuli)))
            )
        await asyncio.sleep(think[5])
        body = {"id": client_id(), "position": int(rng.integers(len(stimuli))), "comment": ""}
        resp = await rec.call("choice", http.post(f"{api}/choice", json=body))
        if resp is not None and resp.status_code in (200, 201):
            rec.acknowledged += 1
        await rec.call("done", http.get(f"{base}/p/{token}/done"))


async def _study_participant(
    base: str,
    index: int,
    start_s: float,
    rng: np.random.Generator,
    rec: Recorder,
    think_scale: float,
) -> None:
    """One participant through the whole study: trial after trial until the end page."""
    await asyncio.sleep(start_s)
    async with httpx.AsyncClient(timeout=30.0, follow_redirects=False) as http:
        token = await _enroll(http, base, f"study{index:06d}", rec)
        if token is None:
            return
        api = f"{base}/api/v1/participants/{token}"
        for _step in range(3 * STUDY_TRIALS):
            page = await rec.call("trial_page", http.get(f"{base}/p/{token}"))
            if page is None:
                return
            if page.status_code == 303 and page.headers["location"].endswith("/done"):
                break
            if "/continue" in page.text:
                await asyncio.sleep(float(rng.uniform(1.0, 3.0)) * think_scale)
                block = re.search(r'name="block" value="([^"]*)"', page.text)
                await rec.call("break_continue", http.post(
                    f"{base}/p/{token}/continue", data={"block": block.group(1) if block else ""}))
                continue
            state = await rec.call("state", http.get(api))
            if state is None or state.status_code != 200:
                return
            body = state.json()
            stimuli = body["stimuli"]
            for stim in stimuli:
                await rec.call("video_range", http.get(
                    f"{base}{stim['video_url']}", headers={"Range": "bytes=0-65535"}))
            for round_ in range(2):
                await asyncio.sleep(float(rng.uniform(0.5, 2.0)) * think_scale)
                batch = event_batch(8, round_ % len(stimuli))
                batch["trial_index"] = body["trial_index"]
                await rec.call("events", http.post(f"{api}/events", json=batch))
            await asyncio.sleep(float(rng.uniform(0.5, 2.0)) * think_scale)
            choice = {"id": client_id(), "position": int(rng.integers(len(stimuli))),
                      "trial_index": body["trial_index"]}
            resp = await rec.call("choice", http.post(f"{api}/choice", json=choice))
            if resp is not None and resp.status_code in (200, 201):
                rec.acknowledged += 1
        await rec.call("done", http.get(f"{base}/p/{token}/done"))


def _percentiles(values: list[float]) -> tuple[float, float]:
    if not values:
        return float("nan"), float("nan")
    arr = np.asarray(values)
    return float(np.percentile(arr, 50)), float(np.percentile(arr, 99))


def latency(
    settings: Settings, participants: int, arrival_s: float, seed: int, think_scale: float,
    workload: str = "single", server_workers: int = 1,
) -> bool:
    server = ServerProcess(settings, workers=server_workers)
    server.start()
    rec = Recorder()
    rng = np.random.default_rng(seed)
    flow = _study_participant if workload == "study" else _participant
    starts = np.sort(rng.uniform(0, arrival_s, size=participants))
    children = rng.spawn(participants)

    async def run() -> None:
        await asyncio.wait_for(
            asyncio.gather(
                *(
                    flow(server.url, i, float(s), children[i], rec, think_scale)
                    for i, s in enumerate(starts)
                )
            ),
            timeout=HARD_LIMIT_S,
        )

    t0 = time.perf_counter()
    try:
        asyncio.run(run())
    finally:
        server.stop()
    wall = time.perf_counter() - t0
    stored = stored_choices(settings)
    print(
        f"  {workload} workload: {participants} participants over {arrival_s:.0f} s, "
        f"{server_workers} server worker(s) (wall {wall:.0f} s)"
    )
    worst_api_p99 = 0.0
    for name in sorted(rec.latencies_s):
        p50, p99 = _percentiles(rec.latencies_s[name])
        if name in API_ENDPOINTS:
            worst_api_p99 = max(worst_api_p99, p99)
        print(
            f"    {name:13s} n={len(rec.latencies_s[name]):6d} p50={1000 * p50:7.1f} ms "
            f"p99={1000 * p99:7.1f} ms errors={rec.errors.get(name, 0)}"
        )
    errors = sum(rec.errors.values())
    print(f"    errors: {errors}; choices acknowledged {rec.acknowledged}, stored {stored}")
    ok = worst_api_p99 < 0.25 and errors == 0 and stored == rec.acknowledged
    print(
        f"    worst API p99 {1000 * worst_api_p99:.1f} ms (goal < 250 ms): "
        f"{'PASS' if ok else 'FAIL'}"
    )
    return ok


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--backend", choices=("sqlite", "postgresql", "both"), default="both")
    parser.add_argument("--workload", choices=("single", "study", "both"), default="both")
    parser.add_argument("--participants", type=int, default=500,
                        help="single workload's participants (the study workload's: 200)")
    parser.add_argument("--study-participants", type=int, default=200)
    parser.add_argument("--arrival-s", type=float, default=300.0)
    parser.add_argument("--think-scale", type=float, default=1.0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--server-workers", type=int, nargs="+", default=[1],
                        help="uvicorn worker processes, each count in turn (default 1; "
                        "docker-compose.yml runs 2)")
    args = parser.parse_args()
    if args.participants < 1 or args.study_participants < 1 or args.arrival_s <= 0:
        parser.error("--participants, --study-participants and --arrival-s must be positive")
    workloads = ("single", "study") if args.workload == "both" else (args.workload,)
    ok = True
    with tempfile.TemporaryDirectory(prefix="stridelab-load-") as tmp_name:
        tmp = Path(tmp_name)
        for backend, base_url in backend_urls(args.backend, tmp):
            for workload in workloads:
                for workers in args.server_workers:
                    # A fresh database per run: the participants of a run arrive as new people.
                    study = workload == "study"
                    settings, drop = open_study_database(
                        backend, base_url, tmp, f"latency-{workload}-{workers}",
                        multi_trial=study)
                    print(f"{backend}:")
                    n = args.study_participants if study else args.participants
                    try:
                        ok &= latency(settings, n, args.arrival_s, args.seed, args.think_scale,
                                      workload, workers)
                    finally:
                        if drop:
                            drop()
    print(f"load: {'all goals met' if ok else 'some goals missed'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
