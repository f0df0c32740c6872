"""Load benchmark: a real server process on loopback, scripted participants over HTTP.

Two workloads per backend (SQLite and, when reachable, PostgreSQL):
- latency: P participants arriving over A seconds, each doing the whole flow with human think
  times (pages, the first 64 KiB of each video by Range, batched view events, the choice); prints
  p50 and p99 per endpoint, errors, and choices stored against choices acknowledged.
  Goal: p99 under 250 ms on the API calls, no errors, stored = acknowledged.
- saturation: choice POSTs at concurrency C, and in the same run a no-op endpoint's throughput as
  the ceiling, for several connection-pool sizes. Goal: choice throughput >= 0.3 of the ceiling.

Only loopback addresses are used; every loop is bounded in count and time.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import httpx
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sqlalchemy import func, select  # noqa: E402

from app.config import Settings, load_settings  # noqa: E402
from app.db import make_engine, make_sessionmaker  # noqa: E402
from app.models import Choice  # noqa: E402
from tests.support.participants import client_id, event_batch  # noqa: E402
from tests.support.server import ServerProcess, setup_open_study  # noqa: E402

API_ENDPOINTS = ("state", "events", "choice")
SLUG = "load"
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
    import re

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


def _percentiles(values: list[float]) -> tuple[float, float]:
    if not values:
        return float("nan"), float("nan")
    arr = np.asarray(values)
    return float(np.percentile(arr, 50)), float(np.percentile(arr, 99))


def _stored_choices(settings: Settings) -> int:
    engine = make_engine(settings)
    with make_sessionmaker(engine)() as session:
        n = session.scalar(select(func.count()).select_from(Choice))
    engine.dispose()
    return int(n or 0)


def latency(
    settings: Settings, participants: int, arrival_s: float, seed: int, think_scale: float
) -> bool:
    server = ServerProcess(settings)
    server.start()
    rec = Recorder()
    rng = np.random.default_rng(seed)
    starts = np.sort(rng.uniform(0, arrival_s, size=participants))
    children = rng.spawn(participants)

    async def run() -> None:
        await asyncio.wait_for(
            asyncio.gather(
                *(
                    _participant(server.url, i, float(s), children[i], rec, think_scale)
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
    stored = _stored_choices(settings)
    print(
        f"  latency workload: {participants} participants over {arrival_s:.0f} s "
        f"(wall {wall:.0f} s)"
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


async def _enroll_many(base: str, prefix: str, n: int, rec: Recorder) -> list[str]:
    sem = asyncio.Semaphore(16)

    async def one(i: int) -> str | None:
        async with sem, httpx.AsyncClient(timeout=30.0) as http:
            return await _enroll(http, base, f"{prefix}-{i:06d}", rec)

    tokens = await asyncio.gather(*(one(i) for i in range(n)))
    return [t for t in tokens if t]


async def _blast(
    jobs: list[tuple[str, dict | None]], concurrency: int, rec: Recorder
) -> tuple[float, list[float]]:
    """Send every request with at most `concurrency` in flight; wall time and latencies."""
    sem = asyncio.Semaphore(concurrency)
    lat: list[float] = []
    limits = httpx.Limits(max_connections=concurrency)
    async with httpx.AsyncClient(timeout=30.0, limits=limits) as http:

        async def one(url: str, body: dict | None) -> None:
            async with sem:
                t = time.perf_counter()
                try:
                    r = await (http.post(url, json=body) if body is not None else http.get(url))
                except httpx.HTTPError as exc:
                    rec.errors[f"saturation {type(exc).__name__}"] += 1
                    return
                lat.append(time.perf_counter() - t)
                if r.status_code >= 400:
                    rec.errors["saturation"] += 1

        t0 = time.perf_counter()
        await asyncio.gather(*(one(u, b) for u, b in jobs))
        return time.perf_counter() - t0, lat


def _saturate(settings: Settings, pool: int, requests: int, concurrency: int) -> bool:
    pooled = settings.model_copy(update={"db_pool_size": pool, "db_max_overflow": 0})
    server = ServerProcess(pooled)
    server.start()
    rec = Recorder()
    try:
        tokens = asyncio.run(_enroll_many(server.url, f"sat{pool}", requests, rec))
        if len(tokens) < requests:
            print(f"  enrolment: only {len(tokens)} of {requests} participants enrolled; "
                  f"errors {dict(rec.errors)}")
        choice_jobs: list[tuple[str, dict | None]] = [
            (f"{server.url}/api/v1/participants/{t}/choice",
             {"id": client_id(), "position": 0, "comment": ""}) for t in tokens
        ]
        wall_c, lat_c = asyncio.run(_blast(choice_jobs, concurrency, rec))
        noop_jobs: list[tuple[str, dict | None]] = [(f"{server.url}/health/live", None)] * len(
            tokens
        )
        wall_n, lat_n = asyncio.run(_blast(noop_jobs, concurrency, rec))
    finally:
        server.stop()
    if not lat_c or not lat_n:
        print(f"  saturation pool={pool}: no request succeeded; errors {dict(rec.errors)}")
        return False
    thr_c, thr_n = len(lat_c) / wall_c, len(lat_n) / wall_n
    p50, p99 = _percentiles(lat_c)
    ratio = thr_c / thr_n
    ok = ratio >= 0.3 and not rec.errors
    print(f"  saturation pool={pool:3d} concurrency={concurrency}: choices {thr_c:7.1f}/s "
          f"(p50 {1000 * p50:.0f} ms, p99 {1000 * p99:.0f} ms), no-op ceiling "
          f"{thr_n:7.1f}/s; ratio {ratio:.2f} (goal >= 0.3) errors={sum(rec.errors.values())}"
          f": {'PASS' if ok else 'FAIL'}")
    return ok


def saturation(settings: Settings, requests: int, concurrency: int, pools: list[int]) -> bool:
    results = [_saturate(settings, pool, requests, concurrency) for pool in pools]
    return all(results)


def _backend_urls(which: str, tmp: Path) -> list[tuple[str, str]]:
    out = []
    if which in ("sqlite", "both"):
        out.append(("sqlite", f"sqlite:///{tmp / 'load.db'}"))
    if which in ("postgresql", "both"):
        sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))
        base = (
            os.environ.get("STRIDELAB_TEST_DATABASE_URL")
            or os.popen(f"{sys.executable} scripts/probe_postgres.py").read().strip()
        )
        if base:
            out.append(("postgresql", base))
        elif which == "postgresql":
            raise SystemExit("PostgreSQL not reachable on 127.0.0.1:5432")
        else:
            print("PostgreSQL not reachable: SQLite only")
    return out


def _fresh_pg(base: str) -> tuple[str, callable]:
    import uuid

    from sqlalchemy import create_engine, text
    from sqlalchemy.engine import make_url

    url = make_url(base.replace("postgresql://", "postgresql+psycopg://", 1))
    name = f"stridelab_bench_{uuid.uuid4().hex[:8]}"
    admin = create_engine(url, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'CREATE DATABASE "{name}"'))

    def drop() -> None:
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()

    return url.set(database=name).render_as_string(hide_password=False), drop


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--backend", choices=("sqlite", "postgresql", "both"), default="both")
    parser.add_argument("--participants", type=int, default=500)
    parser.add_argument("--arrival-s", type=float, default=300.0)
    parser.add_argument("--think-scale", type=float, default=1.0)
    parser.add_argument("--saturation-requests", type=int, default=600)
    parser.add_argument("--concurrency", type=int, default=50)
    parser.add_argument("--pools", default="1,5,20")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    if args.participants < 1 or args.arrival_s <= 0 or args.concurrency < 1:
        parser.error("--participants, --arrival-s and --concurrency must be positive")
    pools = [int(p) for p in args.pools.split(",")]
    ok = True
    with tempfile.TemporaryDirectory(prefix="stridelab-load-") as tmp_name:
        tmp = Path(tmp_name)
        for backend, base_url in _backend_urls(args.backend, tmp):
            for workload in ("latency", "saturation"):
                drop = None
                if backend == "postgresql":
                    url, drop = _fresh_pg(base_url)
                else:
                    url = f"sqlite:///{tmp / f'{workload}.db'}"
                media = tmp / f"{backend}-{workload}-media"
                settings = load_settings(
                    env="test",
                    database_url=url,
                    media_dir=media,
                    var_dir=tmp / "var",
                    secret_key="bench-" + "k" * 40,
                )
                setup_open_study(settings, tmp / f"{backend}-{workload}-sets", slug=SLUG)
                print(f"{backend}:")
                try:
                    if workload == "latency":
                        ok &= latency(
                            settings, args.participants, args.arrival_s, args.seed, args.think_scale
                        )
                    else:
                        ok &= saturation(
                            settings, args.saturation_requests, args.concurrency, pools
                        )
                finally:
                    if drop:
                        drop()
    print(f"load: {'all goals met' if ok else 'some goals missed'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
