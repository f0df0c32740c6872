"""The database for the researcher commands (admin, analyze, export, import, worker): the
settings, with a settings error as a CliError; a refusal of a database that is not migrated; and
one unit of work, app.db's session scope, on an engine disposed afterwards."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from sqlalchemy.engine import Engine
from sqlalchemy.orm import Session

from app.commands import CliError
from app.config import Settings, SettingsError, load_settings
from app.db import is_migrated, make_engine, make_sessionmaker, unit_of_work

NOT_MIGRATED = "the database is not migrated: run `stridelab db upgrade` first"


def cli_settings() -> Settings:
    try:
        return load_settings()
    except SettingsError as exc:
        raise CliError(str(exc)) from None


@contextmanager
def migrated_engine(settings: Settings | None = None) -> Iterator[Engine]:
    """An engine on the settings' migrated database (CliError when it is not), disposed after."""
    engine = make_engine(settings or cli_settings())
    try:
        if not is_migrated(engine):
            raise CliError(NOT_MIGRATED)
        yield engine
    finally:
        engine.dispose()


def require_migrated(settings: Settings) -> None:
    """CliError unless the database is migrated (for commands that open their own engine)."""
    with migrated_engine(settings):
        pass


@contextmanager
def cli_session(settings: Settings | None = None) -> Iterator[Session]:
    """One unit of work on a migrated database: commit on success, roll back on error."""
    with migrated_engine(settings) as engine, unit_of_work(make_sessionmaker(engine)) as session:
        yield session
