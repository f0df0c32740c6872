"""Saturation benchmark: how many choices per second one server worker stores, as a ratio of the
same worker's no-op ceiling measured the same way in the same run (goal: at least 0.3).

`wrk` (C; `scripts/system_deps.sh bench` installs Debian's) drives a real server process on
loopback: the server pinned to one core, wrk to the other, so the load generator is never the
limit (a Python client saturates near 110-150 req/s, a tenth of this server's ceiling). For each
backend (SQLite, and PostgreSQL when reachable) and connection-pool size:
- enrol P participants through the consent service before the run;
- the no-op ceiling: `GET /health/live` (no database) for S seconds at C connections;
- choices: one `POST /api/v1/participants/<token>/choice` per participant (a Lua script walks the
  tokens; no participant is posted twice) for S seconds at C connections;
- every choice wrk saw acknowledged must be stored.

    python bench/saturation.py [--backend both] [--seconds 10] [--connections 32] [--pools 1,5]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from app.config import Settings  # noqa: E402
from app.db import make_engine, make_sessionmaker  # noqa: E402
from bench._backends import (  # noqa: E402
    SLUG,
    backend_urls,
    open_study_database,
    stored_choices,
)
from bench._profile import breakdown, start_recording  # noqa: E402
from bench._wrk import CHOICE_LUA, WrkError, wrk_path, wrk_run  # noqa: E402
from tests.support.server import ServerProcess  # noqa: E402

GOAL = 0.3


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
              participants: int, tmp: Path, profile: bool = False) -> bool:  # fmt: skip
    """wrk on core 1 against one server worker pinned to core 0: the no-op ceiling
    (/health/live) and choice POSTs of distinct participants, in the same run."""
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
    before = stored_choices(pooled)
    try:
        noop = wrk_run(f"{server.url}/health/live", seconds=seconds, connections=connections,
                       cpu=wrk_cpu)  # fmt: skip
        raw = tmp / f"profile-{pool}.txt"
        spy = start_recording(server.proc.pid, seconds, raw) if profile else None  # type: ignore[union-attr]
        choice = wrk_run(server.url, seconds=seconds, connections=connections, script=script,
                         env={"STRIDELAB_WRK_TOKENS": str(token_file)}, cpu=wrk_cpu)  # fmt: skip
        if spy is not None:
            spy.wait(timeout=seconds + 60)
    except WrkError as exc:
        print(f"  saturation pool={pool}: {exc}")
        return False
    finally:
        server.stop()
    stored = stored_choices(pooled) - before
    ratio = choice.requests_per_s / noop.requests_per_s
    enough = choice.requests + connections <= participants
    # wrk counts the responses it read in its window; the requests still in flight at its end
    # (at most one per connection) are stored too.
    all_stored = choice.requests <= stored <= choice.requests + connections
    ok = (ratio >= GOAL and choice.non_2xx == 0 and choice.socket_errors == 0
          and all_stored and enough)  # fmt: skip
    where = f"server on core {cores[0]}, wrk on core {cores[1]}" if pinned else "unpinned"
    print(f"  saturation pool={pool:3d} connections={connections} ({where}):")
    print(f"    no-op ceiling (/health/live): {noop.line()}")
    print(f"    choice POSTs:                 {choice.line()}")
    print(f"    choices stored {stored} for {choice.requests} answered (+ at most {connections} "
          "in flight at the end)"
          f"{'' if enough else '; more requests than enrolled participants'}")
    print(f"    ratio {ratio:.2f} (goal >= {GOAL}): {'PASS' if ok else 'FAIL'}")
    if profile and raw.is_file():
        print("    profile of the server during the choice run (py-spy):")
        print("\n".join(breakdown(raw, ["post_choice", "record_choice", "trial_view"])))
    return ok


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--backend", choices=("sqlite", "postgresql", "both"), default="both")
    parser.add_argument("--seconds", type=float, default=10.0, help="seconds per wrk run")
    parser.add_argument("--participants", type=int, default=3000,
                        help="participants enrolled before each choice run (one choice each)")
    parser.add_argument("--connections", type=int, default=32, help="wrk's open connections")
    parser.add_argument("--pools", default="1,5", help="connection-pool sizes to run")
    parser.add_argument("--no-profile", action="store_true",
                        help="skip the py-spy profile of the choice run")
    args = parser.parse_args()
    if args.seconds <= 0 or args.participants < 1 or args.connections < 1:
        parser.error("--seconds, --participants and --connections must be positive")
    try:
        pools = [int(p) for p in args.pools.split(",")]
    except ValueError:
        parser.error(f"--pools: comma-separated integers, got {args.pools!r}")
    try:
        wrk_path()
    except WrkError as exc:
        print(f"saturation: {exc}", file=sys.stderr)
        return 2
    ok = True
    with tempfile.TemporaryDirectory(prefix="stridelab-saturation-") as tmp_name:
        tmp = Path(tmp_name)
        for backend, base_url in backend_urls(args.backend, tmp):
            for pool in pools:
                settings, drop = open_study_database(backend, base_url, tmp, f"saturation-{pool}")
                print(f"{backend}:")
                try:
                    ok &= _saturate(settings, pool, args.seconds, args.connections,
                                    args.participants, tmp,
                                    profile=not args.no_profile)  # fmt: skip
                finally:
                    if drop:
                        drop()
    print(f"saturation: {'all goals met' if ok else 'some goals missed'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
