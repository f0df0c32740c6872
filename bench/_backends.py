"""What the server benchmarks share: the databases to run on (SQLite, and PostgreSQL when
reachable, each in a fresh database) and the count of stored choices."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from pathlib import Path

from sqlalchemy import func, select

from app.config import Settings
from app.db import make_engine, make_sessionmaker
from app.models import Choice

SLUG = "load"


def stored_choices(settings: Settings) -> int:
    engine = make_engine(settings)
    with make_sessionmaker(engine)() as session:
        n = session.scalar(select(func.count()).select_from(Choice))
    engine.dispose()
    return int(n or 0)


def backend_urls(which: str, tmp: Path) -> list[tuple[str, str]]:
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


def fresh_pg(base: str) -> tuple[str, Callable[[], None]]:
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




def _setup_multi_trial_study(settings: Settings, sets_root: Path) -> None:
    """Migrate, import four real 10-level sets and open a study of 2 blocks x 4 trials (Williams
    orders, a break between the blocks): 8 trials per participant."""
    import tomli_w

    from app.auth import create_admin
    from app.db import session_scope
    from app.experiments.studies import open_study
    from app.experiments.study_file import parse_study
    from app.migrate import upgrade
    from app.stimuli.service import import_set
    from tests.support.sets import build_set

    engine = make_engine(settings)
    upgrade(engine)
    names = ("one", "two", "three", "four")
    for session in session_scope(make_sessionmaker(engine)):
        ids = {n: import_set(session, build_set(sets_root / n, n_levels=10, n_frames=15,
                                                width=160, height=120, tag=n),
                             settings.media_dir).set_id for n in names}
        admin = create_admin(session, "admin-study", "a-long-test-password-1")
        text = tomli_w.dumps({
            "slug": SLUG, "title": "study", "texts": {"consent": "Consent.", "break": "Rest."},
            "recruitment": {"target_participants": 100_000},
            "sets": [{"name": n, "set": ids[n]} for n in names],
            "blocks": [{"name": "a", "trials": list(names), "order": "williams",
                        "break_after": True},
                       {"name": "b", "trials": list(reversed(names)), "order": "williams"}],
        })
        open_study(session, admin, parse_study(text), ids)
    engine.dispose()


def open_study_database(backend: str, base_url: str, tmp: Path, tag: str,
                        multi_trial: bool = False) -> tuple[Settings, Callable[[], None] | None]:
    """A fresh database (a SQLite file, or a new PostgreSQL database) migrated, with a small real
    set imported and an experiment open over it (`multi_trial`: four sets and a study of 8
    trials): its settings, and how to drop it (PostgreSQL)."""
    from app.config import load_settings
    from tests.support.server import setup_open_study

    drop = None
    if backend == "postgresql":
        url, drop = fresh_pg(base_url)
    else:
        url = f"sqlite:///{tmp / f'{tag}.db'}"
    settings = load_settings(env="test", database_url=url, media_dir=tmp / f"{backend}-{tag}-media",
                             var_dir=tmp / "var", secret_key="bench-" + "k" * 40)  # fmt: skip
    if multi_trial:
        _setup_multi_trial_study(settings, tmp / f"{backend}-{tag}-sets")
    else:
        setup_open_study(settings, tmp / f"{backend}-{tag}-sets", slug=SLUG)
    return settings, drop
