"""Load benchmark: a real server process on loopback, scripted participants over HTTP.

Two workloads per backend (SQLite and, when reachable, PostgreSQL):
- latency: P participants arriving over A seconds, each doing the whole flow with human think
  times (pages, the first 64 KiB of each video by Range, batched view events, the choice); prints
  p50 and p99 per endpoint, errors, and choices stored against choices acknowledged.
  Goal: p99 under 250 ms on the API calls, no errors, stored = acknowledged.
- saturation: `wrk` (C, pinned to its own core; one server worker pinned to the other) posting
  choices of distinct participants enrolled beforehand, and in the same run the no-op endpoint
  `/health/live` driven the same way as the ceiling, for several connection-pool sizes. Goal:
  choice throughput >= 0.3 of the ceiling, every sent choice stored. (A Python client saturates
  before a one-worker server does, so it cannot measure the ceiling.)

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


def _enroll_direct(settings: Settings, prefix: str, n: int) -> list[str]:
    """Enrol n participants through the service (as the consent POST does), before the run, so
    the saturation run measures choices only."""
    from app.participation.assignment import Identity, consent_texts, enroll, experiment_by_slug

    engine = make_engine(settings)
    factory = make_sessionmaker(engine)
    tokens: list[str] = []
    for start in range(0, n, 500):
        with factory() as session:
            experiment = experiment_by_slug(session, SLUG)
            version = consent_texts(session, experiment).version
            for i in range(start, min(n, start + 500)):
                identity = Identity(prolific_pid=f"{prefix}{i:07d}", session_id=f"s{i}",
                                    browser_key=f"{prefix}-browser-{i:07d}-{'x' * 12}",
                                    user_agent="wrk")  # fmt: skip
                tokens.append(enroll(session, experiment, identity,
                                     consent_version=version).participant.token)  # fmt: skip
            session.commit()
    engine.dispose()
    return tokens


def _saturate(settings: Settings, pool: int, seconds: float, connections: int,
              participants: int, tmp: Path) -> bool:  # fmt: skip
    """wrk on core 1 against one server worker pinned to core 0: the no-op ceiling
    (/health/live) and choice POSTs of distinct participants, in the same run."""
    from bench._wrk import CHOICE_LUA, WrkError, wrk_run

    pooled = settings.model_copy(update={"db_pool_size": pool, "db_max_overflow": 0})
    tokens = _enroll_direct(pooled, f"sat{pool}x", participants)
    token_file = tmp / f"tokens-{pool}.txt"
    token_file.write_text("\n".join(tokens) + "\n")
    script = tmp / "choice.lua"
    script.write_text(CHOICE_LUA)
    server = ServerProcess(pooled)
    server.start()
    cores = sorted(os.sched_getaffinity(0))
    pinned = len(cores) >= 2
    if pinned:
        os.sched_setaffinity(server.proc.pid, {cores[0]})  # type: ignore[union-attr]
    wrk_cpu = cores[1] if pinned else None
    before = _stored_choices(pooled)
    try:
        noop = wrk_run(f"{server.url}/health/live", seconds=seconds, connections=connections,
                       cpu=wrk_cpu)  # fmt: skip
        choice = wrk_run(server.url, seconds=seconds, connections=connections, script=script,
                         env={"STRIDELAB_WRK_TOKENS": str(token_file)}, cpu=wrk_cpu)  # fmt: skip
    except WrkError as exc:
        print(f"  saturation pool={pool}: {exc}")
        return False
    finally:
        server.stop()
    stored = _stored_choices(pooled) - before
    ratio = choice.requests_per_s / noop.requests_per_s
    enough = choice.requests <= participants
    ok = (ratio >= 0.3 and choice.non_2xx == 0 and choice.socket_errors == 0
          and stored == choice.requests and enough)  # fmt: skip
    where = f"server on core {cores[0]}, wrk on core {cores[1]}" if pinned else "unpinned"
    print(f"  saturation pool={pool:3d} connections={connections} ({where}):")
    print(f"    no-op ceiling (/health/live): {noop.line()}")
    print(f"    choice POSTs:                 {choice.line()}")
    print(f"    choices stored {stored} of {choice.requests} sent"
          f"{'' if enough else ' (more requests than enrolled participants: repeats got 409)'}")
    print(f"    ratio {ratio:.2f} (goal >= 0.3): {'PASS' if ok else 'FAIL'}")
    return ok


def saturation(settings: Settings, seconds: float, connections: int, pools: list[int],
               participants: int, tmp: Path) -> bool:  # fmt: skip
    results = [_saturate(settings, pool, seconds, connections, participants, tmp)
               for pool in pools]  # fmt: skip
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
    parser.add_argument("--saturation-s", type=float, default=10.0,
                        help="seconds per wrk run (no-op and choices)")
    parser.add_argument("--saturation-participants", type=int, default=12000,
                        help="participants enrolled before each choice run (one choice each)")
    parser.add_argument("--connections", type=int, default=32, help="wrk's open connections")
    parser.add_argument("--pools", default="1,5,20")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    if (args.participants < 1 or args.arrival_s <= 0 or args.connections < 1
            or args.saturation_s <= 0 or args.saturation_participants < 1):
        parser.error("--participants, --arrival-s, --connections, --saturation-s and "
                     "--saturation-participants must be positive")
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
                        ok &= saturation(settings, args.saturation_s, args.connections, pools,
                                         args.saturation_participants, tmp)
                finally:
                    if drop:
                        drop()
    print(f"load: {'all goals met' if ok else 'some goals missed'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
