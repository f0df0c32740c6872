"""Analysis benchmark: the time of `GET /api/v1/experiments/{slug}/analysis` (the dashboard's
numbers: Table 2 per condition and pooled, bootstrap CIs, funnel, median time to choose, views,
distribution checks, comparisons, planner) for experiments with 1,000, 10,000 and 100,000
choices, on SQLite and (when reachable) PostgreSQL. One line each: `100000 choices: 0.12 s`.

Goal: under 0.5 s at 100,000 choices, and t(100,000) / t(10,000) at most 12.

Data: one experiment, two conditions on one 10-level set, choices drawn from a seeded
generator; participants, trials and choices are bulk-inserted (no view events, no exclusion
rules: the rules' cost is measured separately at 10,000 choices with one `ended` event per
participant). Timing: the median of 5 requests after one warm-up, through the full HTTP stack
(TestClient), on a freshly migrated database per size.
"""

from __future__ import annotations

import argparse
import os
import secrets
import statistics
import sys
import tempfile
import time
from datetime import timedelta
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sqlalchemy import create_engine, insert, select, text  # noqa: E402
from sqlalchemy.engine import make_url  # noqa: E402

from app.config import Settings, load_settings  # noqa: E402
from app.db import make_engine, make_sessionmaker, utcnow  # noqa: E402
from app.migrate import upgrade  # noqa: E402

SIZES = (1_000, 10_000, 100_000)
SEED = 8
N_LEVELS = 10
SLUG = "bench"
GOAL_S = 0.5
GOAL_RATIO = 12.0
PG_URL_DEFAULT = "postgresql+psycopg://postgres@127.0.0.1:5432/test"


def _seed_data(settings: Settings, n: int, rng: np.random.Generator, events: bool) -> str:
    """Bulk-insert an experiment with n choices; returns an API token."""
    from app import auth
    from app import experiments as svc
    from app.models import (
        AdminUser,
        Choice,
        Participant,
        Stimulus,
        StimulusSet,
        Trial,
        TrialStimulus,
        ViewEvent,
    )

    engine = make_engine(settings)
    upgrade(engine)
    factory = make_sessionmaker(engine)
    with factory() as session:
        admin = AdminUser(
            username="bench", password_hash=auth.hash_password("bench password"), failed_logins=0
        )
        session.add(admin)
        session.flush()
        _, token = auth.create_api_token(session, admin, "bench")
        set_id = "b" * 16
        session.add(
            StimulusSet(
                id=set_id,
                title="bench",
                source_kind="simulation",
                source_name="male",
                noise_type="in_phase_sine",
                injection="sensor",
                seed=1,
                n_levels=N_LEVELS,
                reference_dof="shoulder_r_y",
                reference_nominal_p2p_rad=1.5,
                maximum_rad_p2p=0.65,
                maximum_pct_p2p=43.3,
                manifest={"set_id": set_id},
                manifest_sha256="0" * 64,
                folder="bench",
            )
        )
        session.flush()
        for k in range(N_LEVELS):
            session.add(
                Stimulus(
                    set_id=set_id,
                    level=k,
                    amplitude_rad_p2p=0.65 * k / 9,
                    amplitude_pct_p2p=43.3 * k / 9,
                    fraction_of_maximum=k / 9,
                    fell=False,
                    video=f"level-{k:02d}.mp4",
                    video_sha256="0" * 64,
                    poster=f"level-{k:02d}.jpg",
                    width=640,
                    height=480,
                    duration_s=10.0,
                )
            )
        session.flush()
        rules = {"require_all_ended": True} if events else {}
        exp = svc.create_experiment(
            session,
            admin,
            svc.ExperimentInput(title="bench", slug=SLUG, consent_text="ok", exclusion_rules=rules),
        )
        cond_a = svc.add_condition(
            session, admin, exp, svc.ConditionInput(stimulus_set_id=set_id, label="a")
        )
        session.commit()
        exp_id, cond_id, version = exp.id, cond_a.id, exp.current_version
        stim_ids = list(
            session.scalars(
                select(Stimulus.id).where(Stimulus.set_id == set_id).order_by(Stimulus.level)
            )
        )
    now = utcnow()
    levels = np.clip(np.round(rng.normal(3.3, 2.1, size=n)), 0, N_LEVELS - 1).astype(int)
    # As the participant flow stores them: the choice and the completion at the same instant.
    chosen = [now + timedelta(seconds=float(x)) for x in rng.uniform(20, 200, size=n)]
    batch = 20_000
    with engine.begin() as conn:
        for start in range(0, n, batch):
            stop = min(n, start + batch)
            ids = range(start + 1, stop + 1)
            conn.execute(
                insert(Participant),
                [
                    {
                        "id": i,
                        "token": secrets.token_urlsafe(24),
                        "experiment_id": exp_id,
                        "experiment_version": version,
                        "condition_id": cond_id,
                        "status": "completed",
                        "is_preview": False,
                        "prolific_pid": f"B{i:012d}",
                        "user_agent": "bench",
                        "client_info": {},
                        "arrived_at": now,
                        "consented_at": now,
                        "assigned_at": now,
                        "completed_at": chosen[i - 1],
                    }
                    for i in ids
                ],
            )
            conn.execute(
                insert(Trial),
                [
                    {
                        "id": i,
                        "participant_id": i,
                        "index": 0,
                        "design": "pick_one",
                        "created_at": now,
                    }
                    for i in ids
                ],
            )
            conn.execute(
                insert(Choice),
                [
                    {
                        "trial_id": i,
                        "participant_id": i,
                        "stimulus_id": stim_ids[levels[i - 1]],
                        "level": int(levels[i - 1]),
                        "position": int(levels[i - 1]),
                        "shown_label": str(levels[i - 1]),
                        "comment": "",
                        "client_choice_id": f"c{i}",
                        "chosen_at": chosen[i - 1],
                    }
                    for i in ids
                ],
            )
            if events:
                conn.execute(
                    insert(TrialStimulus),
                    [
                        {"trial_id": i, "position": k, "stimulus_id": stim_ids[k], "label": str(k)}
                        for i in ids
                        for k in range(N_LEVELS)
                    ],
                )
                conn.execute(
                    insert(ViewEvent),
                    [
                        {
                            "participant_id": i,
                            "trial_id": i,
                            "stimulus_id": stim_ids[0],
                            "client_event_id": f"e{i}",
                            "type": "ended",
                            "media_time_s": 10.0,
                            "server_ts": now,
                            "details": {},
                        }
                        for i in ids
                    ],
                )
    if settings.is_sqlite:
        with engine.connect() as conn:
            conn.execute(text("ANALYZE"))
    else:
        with engine.connect().execution_options(isolation_level="AUTOCOMMIT") as conn:
            conn.execute(text("ANALYZE"))
    engine.dispose()
    return token


def _time_analysis(settings: Settings, token: str, repeats: int = 5) -> tuple[float, dict]:
    from fastapi.testclient import TestClient

    from app.main import create_app

    app = create_app(settings)
    with TestClient(app) as client:
        headers = {"Authorization": f"Bearer {token}"}
        url = f"/api/v1/experiments/{SLUG}/analysis"
        first = client.get(url, headers=headers)
        first.raise_for_status()
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            r = client.get(url, headers=headers)
            times.append(time.perf_counter() - t0)
            r.raise_for_status()
    app.state.engine.dispose()
    return statistics.median(times), first.json()


class Backend:
    def __init__(self, name: str, base_url: str | None) -> None:
        self.name = name
        self.base_url = base_url
        self.tmp = Path(tempfile.mkdtemp(prefix="stridelab-bench-"))

    def settings(self, n: int, tag: str) -> tuple[Settings, callable]:
        if self.base_url is None:
            url = f"sqlite:///{self.tmp / f'{tag}-{n}.db'}"

            def drop() -> None:
                for suffix in ("", "-wal", "-shm"):
                    Path(str(self.tmp / f"{tag}-{n}.db") + suffix).unlink(missing_ok=True)
        else:
            base = make_url(self.base_url)
            name = f"stridelab_bench_{secrets.token_hex(4)}"
            admin = create_engine(base, isolation_level="AUTOCOMMIT")
            with admin.connect() as conn:
                conn.execute(text(f'CREATE DATABASE "{name}"'))
            url = base.set(database=name).render_as_string(hide_password=False)

            def drop() -> None:
                with admin.connect() as conn:
                    conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
                admin.dispose()

        settings = load_settings(
            env="test",
            database_url=url,
            var_dir=self.tmp,
            media_dir=self.tmp / "media",
            secret_key="b" * 40,
        )
        return settings, drop


def _pg_url() -> str | None:
    url = (
        os.environ.get("STRIDELAB_BENCH_DATABASE_URL")
        or os.environ.get("STRIDELAB_TEST_DATABASE_URL")
        or PG_URL_DEFAULT
    )
    try:
        import psycopg

        with psycopg.connect(
            url.replace("postgresql+psycopg://", "postgresql://"), connect_timeout=3
        ):
            pass
    except Exception:  # noqa: BLE001 - any failure: the backend is not available
        return None
    return url


def run(sizes: tuple[int, ...]) -> int:
    backends = [Backend("SQLite", None)]
    pg = _pg_url()
    if pg:
        backends.append(Backend("PostgreSQL", pg))
    else:
        print("PostgreSQL: not reachable, skipped")
    failed = False
    for backend in backends:
        print(f"{backend.name}:")
        times: dict[int, float] = {}
        for n in sizes:
            settings, drop = backend.settings(n, "plain")
            try:
                t0 = time.perf_counter()
                token = _seed_data(settings, n, np.random.default_rng([SEED, n]), events=False)
                seed_s = time.perf_counter() - t0
                times[n], rep = _time_analysis(settings, token)
            finally:
                drop()
            assert rep["conditions"][0]["n"] == n, "the analysis did not see every choice"
            print(f"{n} choices: {times[n]:.3f} s   (data loaded in {seed_s:.1f} s)")
        if 100_000 in times and 10_000 in times:
            ratio = times[100_000] / times[10_000]
            ok = times[100_000] < GOAL_S and ratio <= GOAL_RATIO
            failed |= not ok
            print(
                f"  goal t(100000) < {GOAL_S} s and t(100000)/t(10000) <= {GOAL_RATIO:g}: "
                f"{times[100_000]:.3f} s, ratio {ratio:.1f} -> {'met' if ok else 'NOT met'}"
            )
        n = 10_000
        settings, drop = backend.settings(n, "rules")
        try:
            token = _seed_data(settings, n, np.random.default_rng([SEED, n]), events=True)
            t_rules, rep = _time_analysis(settings, token)
        finally:
            drop()
        print(
            f"{n} choices with an exclusion rule (all videos ended; 1 event and 10 offered "
            f"videos each): {t_rules:.3f} s, {rep['exclusions']['n_excluded']} excluded"
        )
    return 1 if failed else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    args = parser.parse_args()
    if any(n < 1 or n > 1_000_000 for n in args.sizes):
        parser.error("--sizes must lie in 1..1000000")
    return run(tuple(args.sizes))


if __name__ == "__main__":
    sys.exit(main())
