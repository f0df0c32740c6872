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




def open_study_database(backend: str, base_url: str, tmp: Path,
                        tag: str) -> tuple[Settings, Callable[[], None] | None]:  # fmt: skip
    """A fresh database (a SQLite file, or a new PostgreSQL database) migrated, with a small real
    set imported and a study open over it: its settings, and how to drop it (PostgreSQL)."""
    from app.config import load_settings
    from tests.support.server import setup_open_study

    drop = None
    if backend == "postgresql":
        url, drop = fresh_pg(base_url)
    else:
        url = f"sqlite:///{tmp / f'{tag}.db'}"
    settings = load_settings(env="test", database_url=url, media_dir=tmp / f"{backend}-{tag}-media",
                             var_dir=tmp / "var", secret_key="bench-" + "k" * 40)  # fmt: skip
    setup_open_study(settings, tmp / f"{backend}-{tag}-sets", slug=SLUG)
    return settings, drop
