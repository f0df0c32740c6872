"""Shared fixtures. The schema is built by migrating, never by create_all.

Backends: SQLite always; PostgreSQL when STRIDELAB_TEST_DATABASE_URL is set (a fresh database is
created per run, migrated once per session, and emptied between tests). With CI=true a missing
PostgreSQL is a failure, never a silent skip.
"""

from __future__ import annotations

import os
import shutil
import socket
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

from app.config import Settings, load_settings
from app.db import Base, make_engine, make_sessionmaker
from app.migrate import upgrade
from simulation.core.paths import mocap_dir

REPO_ROOT = Path(__file__).resolve().parent.parent
SHARED_DIR = REPO_ROOT.parent / "shared"
MOCAP_DIR = mocap_dir()
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")
PG_URL_ENV = "STRIDELAB_TEST_DATABASE_URL"

os.environ.setdefault("MUJOCO_GL", "egl")

# Tests that read the shared motion-capture clips skip when a checkout has no ../shared beside it;
# CI always has it, so there a missing folder is an error, never a silent skip.
if IN_CI and not MOCAP_DIR.is_dir():
    raise pytest.UsageError(f"CI=true but the shared clips are missing: {MOCAP_DIR}")


def _backends() -> list[str]:
    if os.environ.get(PG_URL_ENV):
        return ["sqlite", "postgresql"]
    if IN_CI:
        raise pytest.UsageError(f"CI=true but {PG_URL_ENV} is not set: PostgreSQL tests must run")
    return ["sqlite"]


@pytest.fixture(scope="session")
def pg_database_url() -> Iterator[str]:
    base = os.environ[PG_URL_ENV]
    base_url = make_url(base.replace("postgresql://", "postgresql+psycopg://", 1))
    name = f"stridelab_test_{uuid.uuid4().hex[:10]}"
    admin = create_engine(base_url, isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as conn:
            conn.execute(text(f'CREATE DATABASE "{name}"'))
    except Exception as exc:  # pragma: no cover - environment problem
        pytest.fail(f"cannot create a PostgreSQL test database at {base}: {exc}")
    url = base_url.set(database=name).render_as_string(hide_password=False)
    engine = make_engine(load_settings(env="test", database_url=url, secret_key="k" * 40))
    upgrade(engine)
    engine.dispose()
    yield url
    with admin.connect() as conn:
        conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
    admin.dispose()


@pytest.fixture(scope="session")
def sqlite_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("sqlite-template") / "template.db"
    engine = make_engine(
        load_settings(env="test", database_url=f"sqlite:///{path}", secret_key="k" * 40)
    )
    upgrade(engine)
    with engine.connect() as conn:
        conn.execute(text("PRAGMA wal_checkpoint(TRUNCATE)"))
    engine.dispose()
    return path


def _empty_tables(url: str) -> None:
    engine = create_engine(url)
    names = ", ".join(f'"{t.name}"' for t in Base.metadata.sorted_tables)
    with engine.begin() as conn:
        conn.execute(text(f"TRUNCATE {names} RESTART IDENTITY CASCADE"))
    engine.dispose()


@pytest.fixture(params=_backends())
def database_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    if request.param == "sqlite":
        template: Path = request.getfixturevalue("sqlite_template")
        path = tmp_path / "stridelab.db"
        shutil.copyfile(template, path)
        return f"sqlite:///{path}"
    url: str = request.getfixturevalue("pg_database_url")
    _empty_tables(url)
    return url


@pytest.fixture
def settings(database_url: str, tmp_path: Path) -> Settings:
    media = tmp_path / "media"
    media.mkdir()
    return load_settings(
        env="test",
        database_url=database_url,
        media_dir=media,
        var_dir=tmp_path / "var",
        secret_key="test-secret-" + "k" * 40,
    )


@pytest.fixture
def session_factory(settings: Settings) -> Iterator[sessionmaker[Session]]:
    engine = make_engine(settings)
    yield make_sessionmaker(engine)
    engine.dispose()


@pytest.fixture
def app(settings: Settings):  # noqa: ANN201
    from app.main import create_app

    application = create_app(settings)
    yield application
    application.state.engine.dispose()


@pytest.fixture
def client(app):  # noqa: ANN001, ANN201
    from fastapi.testclient import TestClient

    with TestClient(app) as test_client:
        yield test_client


@pytest.fixture
def make_stimulus_set(
    settings: Settings, session_factory: sessionmaker[Session], tmp_path: Path
) -> Callable[..., str]:
    """Build a small real set (PyAV-encoded), import it, return its set id."""
    from app.stimuli.service import import_set
    from tests.support.sets import build_set

    counter = {"n": 0}

    def make(**kwargs: object) -> str:
        counter["n"] += 1
        kwargs.setdefault("tag", f"set{counter['n']}")
        folder = build_set(tmp_path / "built", **kwargs)  # type: ignore[arg-type]
        with session_factory() as session:
            result = import_set(session, folder, settings.media_dir)
            session.commit()
        return result.set_id

    return make


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class LiveServer:
    def __init__(self, app, port: int) -> None:  # noqa: ANN001
        import uvicorn

        self.port = port
        self.url = f"http://127.0.0.1:{port}"
        config = uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning")
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def start(self) -> None:
        self.thread.start()
        deadline = time.monotonic() + 15
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError("live server did not start")
            time.sleep(0.02)

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=10)


@pytest.fixture
def live_server(app) -> Iterator[LiveServer]:  # noqa: ANN001
    server = LiveServer(app, _free_port())
    server.start()
    yield server
    server.stop()


@pytest.fixture
def cli_env(settings: Settings, monkeypatch: pytest.MonkeyPatch) -> Settings:
    """The environment an in-process `stridelab` command reads: the test's database and folders."""
    monkeypatch.setenv("STRIDELAB_DATABASE_URL", settings.database_url)
    monkeypatch.setenv("STRIDELAB_ENV", "test")
    monkeypatch.setenv("STRIDELAB_SECRET_KEY", settings.secret_key)
    monkeypatch.setenv("STRIDELAB_VAR_DIR", str(settings.var_dir))
    monkeypatch.setenv("STRIDELAB_MEDIA_DIR", str(settings.media_dir))
    return settings
