"""Engine, declarative Base with a constraint naming convention, and the session scope.

`session_scope` is the one unit of work (commit, or roll back, then close): the request's session
dependency runs it (it commits or rolls back exactly once), and so do the CLI, the worker and the
demo, through `unit_of_work` where a `with` block reads better. Services take a session and
flush. SQLite runs with WAL, foreign keys and a busy timeout; PostgreSQL through psycopg 3.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path

from sqlalchemy import MetaData, create_engine, event, inspect
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.engine import Engine
from sqlalchemy.exc import InterfaceError, OperationalError
from sqlalchemy.orm import DeclarativeBase, Session, sessionmaker
from sqlalchemy.pool import StaticPool

from app.config import Settings
from app.migrate import current_revision, head_revision

NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING_CONVENTION)


def utcnow() -> datetime:
    return datetime.now(UTC)


def as_utc(value: datetime | None) -> datetime | None:
    """A naive time (SQLite hands them back) read as UTC; an aware one unchanged."""
    if value is None:
        return None
    return value if value.tzinfo is not None else value.replace(tzinfo=UTC)


class DatabaseUnavailableError(RuntimeError):
    """The configured database cannot be opened or written; the message names the setting."""


def _sqlite_pragmas(busy_timeout_ms: int):  # noqa: ANN202 - SQLAlchemy event hook
    def on_connect(dbapi_connection, _record) -> None:  # noqa: ANN001
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute(f"PRAGMA busy_timeout={int(busy_timeout_ms)}")
        cursor.execute("PRAGMA synchronous=NORMAL")
        cursor.close()

    return on_connect


def make_engine(settings: Settings, *, pool_size: int | None = None,
                statement_timeout_ms: int | None = None,
                pool_timeout_s: float | None = None) -> Engine:  # fmt: skip
    """The app's engine; `pool_size`, `statement_timeout_ms` and `pool_timeout_s` override the
    settings (the health check's own small engine)."""
    wait_s = settings.db_pool_timeout_s if pool_timeout_s is None else pool_timeout_s
    url = settings.database_url
    size = settings.db_pool_size if pool_size is None else pool_size
    overflow = settings.db_max_overflow if pool_size is None else 0
    timeout_ms = (settings.db_statement_timeout_ms if statement_timeout_ms is None
                  else statement_timeout_ms)  # fmt: skip
    if url.startswith("sqlite"):
        if url in ("sqlite://", "sqlite:///:memory:"):
            engine = create_engine(
                url, connect_args={"check_same_thread": False}, poolclass=StaticPool
            )
        else:
            path = url.split("sqlite:///", 1)[-1]
            if path and not path.startswith((":", "file:")):
                try:
                    Path(path).parent.mkdir(parents=True, exist_ok=True)
                except OSError as exc:
                    raise DatabaseUnavailableError(
                        f"STRIDELAB_DATABASE_URL: cannot create the folder of {path}: "
                        f"{exc.strerror or exc}") from None
            engine = create_engine(
                url,
                connect_args={
                    "check_same_thread": False,
                    "timeout": settings.sqlite_busy_timeout_ms / 1000,
                },
                pool_size=size,
                max_overflow=overflow,
                pool_timeout=wait_s,
            )
        event.listen(engine, "connect", _sqlite_pragmas(settings.sqlite_busy_timeout_ms))
        return engine
    connect_args: dict[str, object] = {"connect_timeout": 5}
    if timeout_ms > 0:
        # Server-side: a statement running past it (a lock wait included) is cancelled.
        connect_args["options"] = f"-c statement_timeout={int(timeout_ms)}"
    return create_engine(
        url,
        pool_size=size,
        max_overflow=overflow,
        pool_timeout=wait_s,
        pool_pre_ping=True,
        connect_args=connect_args,
    )


def make_sessionmaker(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(bind=engine, expire_on_commit=False, autoflush=False)


def session_scope(factory: sessionmaker[Session]) -> Iterator[Session]:
    """One unit of work: commit on success, roll back on any exception, close always."""
    session = factory()
    try:
        yield session
        session.commit()
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()


@contextmanager
def unit_of_work(factory: sessionmaker[Session]) -> Iterator[Session]:
    """`session_scope` as a `with` block."""
    yield from session_scope(factory)


def dialect_insert(session: Session):  # noqa: ANN201 - the dialect's insert() construct
    """The backend's INSERT construct, which has ON CONFLICT DO NOTHING."""
    dialect = session.get_bind().dialect.name
    if dialect == "postgresql":
        return postgresql.insert
    if dialect == "sqlite":
        return sqlite.insert
    raise RuntimeError(f"unsupported database dialect {dialect}")  # pragma: no cover


def check_writable(engine: Engine) -> None:
    """DatabaseUnavailableError unless the database opens and takes a write (a SQLite write lock,
    taken and released; a PostgreSQL server that is not read-only)."""
    where = engine.url.render_as_string(hide_password=True)
    try:
        with engine.connect() as conn:
            if engine.dialect.name == "sqlite":
                conn.exec_driver_sql("BEGIN IMMEDIATE")
                conn.exec_driver_sql("ROLLBACK")
                return
            read_only = conn.exec_driver_sql("SHOW transaction_read_only").scalar()
    except (OperationalError, InterfaceError) as exc:
        reason = str(getattr(exc, "orig", exc)).strip().splitlines()[0]
        raise DatabaseUnavailableError(
            f"STRIDELAB_DATABASE_URL: cannot use the database {where}: {reason}") from None
    if str(read_only).lower() == "on":
        raise DatabaseUnavailableError(
            f"STRIDELAB_DATABASE_URL: the database {where} is read-only")


def is_migrated(engine: Engine) -> bool:
    """True when the database is at the Alembic head of this code."""
    if "alembic_version" not in inspect(engine).get_table_names():
        return False
    return current_revision(engine) == head_revision()
