"""Clear answers under database faults (issue 21, items 6 to 8), with the database really
unwritable, full, refusing connections, locked or terminating them: a 503 with Retry-After (JSON
for the API, a page for browsers), nothing stored lost; /health answers within a second while a
lock holds every pooled connection; an unhandled error leaves the keep-alive connection usable."""

from __future__ import annotations

import threading
import time

import httpx
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, event, func, select, text

from app.db import make_sessionmaker
from app.models import Choice, Participant
from tests.app.test_participation_support import consent_form, make_experiment, token_of


def _enrol(client: TestClient, slug: str, pid: str = "faultpid01") -> str:
    client.cookies.clear()  # a new browser for each participant
    response = client.post(f"/e/{slug}", data=consent_form(PROLIFIC_PID=pid),
                           follow_redirects=False)  # fmt: skip
    assert response.status_code == 303, response.text
    return token_of(response.headers["location"])


def _assert_unavailable_json(response: httpx.Response) -> None:
    assert response.status_code == 503, response.text
    assert int(response.headers["retry-after"]) > 0
    assert response.headers["content-type"].startswith("application/json")
    assert "not available" in response.json()["detail"]


def _assert_unavailable_page(response: httpx.Response) -> None:
    assert response.status_code == 503, response.text
    assert int(response.headers["retry-after"]) > 0
    assert response.headers["content-type"].startswith("text/html")
    assert "Temporarily unavailable" in response.text and "Traceback" not in response.text
    assert response.headers["content-security-policy"]  # the security headers are on it too


def _swap_engine(app, engine) -> None:  # noqa: ANN001
    app.state.session_factory = make_sessionmaker(engine)


@pytest.fixture
def sqlite_only(settings):  # noqa: ANN001, ANN201
    if not settings.database_url.startswith("sqlite"):
        pytest.skip("a SQLite file fault")
    return settings.database_url.split("sqlite:///", 1)[1]


@pytest.fixture
def postgres_only(settings):  # noqa: ANN001, ANN201
    if not settings.database_url.startswith("postgresql"):
        pytest.skip("a PostgreSQL server fault")
    return settings.database_url


def test_an_unwritable_database_answers_503_and_keeps_what_was_stored(
    app, client, make_stimulus_set, session_factory, sqlite_only,  # noqa: ANN001
) -> None:
    made = make_experiment(session_factory, [make_stimulus_set()])
    token = _enrol(client, made.slug)
    read_only = create_engine(f"sqlite:///file:{sqlite_only}?mode=ro&uri=true")
    stored = app.state.session_factory
    _swap_engine(app, read_only)
    try:
        choice = client.post(f"/api/v1/participants/{token}/choice",
                             json={"id": "fault-choice-1", "position": 0})  # fmt: skip
        _assert_unavailable_json(choice)
        events = client.post(f"/api/v1/participants/{token}/events", json={"events": [
            {"id": "fault-ev-0001", "type": "play", "position": 0, "client_ts_ms": 1.7e12}]})
        _assert_unavailable_json(events)
        page = client.post(f"/e/{made.slug}", data=consent_form(PROLIFIC_PID="another01"),
                           headers={"accept": "text/html"}, follow_redirects=False)  # fmt: skip
        _assert_unavailable_page(page)
    finally:
        app.state.session_factory = stored
        read_only.dispose()
    # Nothing was lost, and once the database is writable the same choice goes through.
    again = client.post(f"/api/v1/participants/{token}/choice",
                        json={"id": "fault-choice-1", "position": 0})  # fmt: skip
    assert again.status_code == 201
    with session_factory() as session:
        assert session.scalar(select(func.count(Participant.id))) == 1
        assert session.scalar(select(func.count(Choice.id))) == 1


def test_a_full_database_answers_503(app, client, make_stimulus_set, session_factory,
                                     sqlite_only) -> None:  # noqa: ANN001
    made = make_experiment(session_factory, [make_stimulus_set()])
    token = _enrol(client, made.slug)
    full = create_engine(f"sqlite:///{sqlite_only}")

    @event.listens_for(full, "connect")
    def _cap(dbapi_connection, _record) -> None:  # noqa: ANN001
        cursor = dbapi_connection.cursor()
        pages = cursor.execute("PRAGMA page_count").fetchone()[0]
        cursor.execute(f"PRAGMA max_page_count = {pages}")  # "database or disk is full"
        cursor.close()

    stored = app.state.session_factory
    _swap_engine(app, full)
    try:
        big = [{"id": f"full-ev-{k:05d}", "type": "play", "position": 0, "client_ts_ms": 1.7e12,
                "details": {"pad": "x" * 400}} for k in range(150)]  # fmt: skip
        _assert_unavailable_json(client.post(f"/api/v1/participants/{token}/events",
                                             json={"events": big}))  # fmt: skip
    finally:
        app.state.session_factory = stored
        full.dispose()


def test_a_refusing_server_answers_503_and_refuses_to_start(
    app, client, settings, postgres_only  # noqa: ANN001
) -> None:
    from app.db import DatabaseUnavailableError
    from app.main import create_app

    nowhere = settings.model_copy(update={
        "database_url": "postgresql+psycopg://postgres@127.0.0.1:1/none"})  # fmt: skip
    with pytest.raises(DatabaseUnavailableError, match="STRIDELAB_DATABASE_URL"):
        create_app(nowhere)
    refusing = create_engine("postgresql+psycopg://postgres@127.0.0.1:1/none",
                             connect_args={"connect_timeout": 2})  # fmt: skip
    stored = app.state.session_factory
    _swap_engine(app, refusing)
    try:
        _assert_unavailable_json(client.get("/api/v1/participants/" + "x" * 32))
        _assert_unavailable_page(client.get("/e/anything", headers={"accept": "text/html"}))
    finally:
        app.state.session_factory = stored
        refusing.dispose()


def test_statement_timeout_terminated_connections_and_health_under_a_lock(
    settings, make_stimulus_set, session_factory, postgres_only  # noqa: ANN001
) -> None:
    from app.main import create_app

    tight = settings.model_copy(update={"db_pool_size": 2, "db_max_overflow": 0,
                                        "db_statement_timeout_ms": 3000,
                                        "db_pool_timeout_s": 1.0})  # fmt: skip
    app = create_app(tight)
    made = make_experiment(session_factory, [make_stimulus_set()])
    with TestClient(app) as client:
        tokens = [_enrol(client, made.slug, f"lockpid{k:02d}") for k in range(3)]
        locker = create_engine(postgres_only)
        with locker.connect() as conn:
            trans = conn.begin()
            conn.execute(text("LOCK TABLE choices IN ACCESS EXCLUSIVE MODE"))
            results: dict[int, tuple[int, float]] = {}

            def choose(k: int) -> None:
                start = time.monotonic()
                body = {"id": f"lock-choice-{k}", "position": 0}
                r = TestClient(app).post(f"/api/v1/participants/{tokens[k]}/choice", json=body)
                results[k] = (r.status_code, time.monotonic() - start)

            threads = [threading.Thread(target=choose, args=(k,)) for k in range(2)]
            for t in threads:
                t.start()
            time.sleep(0.8)  # both pooled connections now wait on the lock
            start = time.monotonic()
            health = client.get("/health")
            health_s = time.monotonic() - start
            # A third request finds no free slot within the pool timeout: 503, not a hang.
            start = time.monotonic()
            third = client.post(f"/api/v1/participants/{tokens[2]}/choice",
                                json={"id": "lock-choice-2", "position": 0})  # fmt: skip
            third_s = time.monotonic() - start
            for t in threads:
                t.join(timeout=20)
            trans.rollback()
        locker.dispose()
        assert health.status_code == 200 and health_s < 1.0, health_s
        _assert_unavailable_json(third)
        assert third_s < 5.0
        # The two waiting on the lock were cancelled by the statement timeout: 503 too.
        assert [results[k][0] for k in range(2)] == [503, 503], results
        assert all(s < 10.0 for _, s in results.values())
        # Terminated connections: every backend of the app killed; the next request works
        # (pre-ping replaces them) and a transaction cut mid-way answers 503.
        admin = create_engine(postgres_only, isolation_level="AUTOCOMMIT")
        with admin.connect() as conn:
            conn.execute(text("SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
                              "WHERE datname = current_database() AND pid <> pg_backend_pid()"))
        admin.dispose()
        ok = client.post(f"/api/v1/participants/{tokens[0]}/choice",
                         json={"id": "lock-choice-0", "position": 0})  # fmt: skip
        assert ok.status_code == 201
    app.state.engine.dispose()


def test_terminating_a_connection_mid_request_answers_503(
    settings, make_stimulus_set, session_factory, postgres_only  # noqa: ANN001
) -> None:
    from app.main import create_app

    app = create_app(settings.model_copy(update={"db_pool_size": 1, "db_max_overflow": 0}))
    made = make_experiment(session_factory, [make_stimulus_set()])
    with TestClient(app) as client:
        token = _enrol(client, made.slug, "termpid01")
        locker = create_engine(postgres_only)
        with locker.connect() as conn:
            trans = conn.begin()
            conn.execute(text("LOCK TABLE choices IN ACCESS EXCLUSIVE MODE"))
            out: dict[str, int] = {}

            def choose() -> None:
                out["status"] = TestClient(app).post(
                    f"/api/v1/participants/{token}/choice",
                    json={"id": "term-choice-1", "position": 0}).status_code

            worker = threading.Thread(target=choose)
            worker.start()
            time.sleep(0.8)
            conn.execute(text(
                "SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE datname = "
                "current_database() AND wait_event_type = 'Lock' AND pid <> pg_backend_pid()"))
            worker.join(timeout=20)
            trans.rollback()
        locker.dispose()
        assert out["status"] == 503
        assert client.post(f"/api/v1/participants/{token}/choice",
                           json={"id": "term-choice-1", "position": 0}).status_code == 201
    app.state.engine.dispose()


def test_an_unhandled_error_keeps_the_keep_alive_connection(app, live_server) -> None:  # noqa: ANN001
    def boom() -> None:
        raise RuntimeError("a bug")

    app.add_api_route("/test/boom", boom)
    with httpx.Client(base_url=live_server.url,
                      limits=httpx.Limits(max_connections=1, max_keepalive_connections=1)) as http:
        first = http.get("/test/boom", headers={"accept": "application/json"})
        assert first.status_code == 500 and "went wrong" in first.json()["detail"]
        assert first.headers.get("connection", "").lower() != "close"
        page = http.get("/test/boom")
        assert page.status_code == 500 and page.headers["content-type"].startswith("text/html")
        # The same connection serves the next request.
        assert http.get("/health/live").status_code == 200
        assert http.get("/health").status_code == 200
