"""The database session for the researcher commands (admin, analyze, export)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from sqlalchemy.orm import Session

from app.cli import CliError
from app.config import Settings


def cli_settings() -> Settings:
    from app.config import SettingsError, load_settings

    try:
        return load_settings()
    except SettingsError as exc:
        raise CliError(str(exc)) from None


@contextmanager
def cli_session(settings: Settings | None = None) -> Iterator[Session]:
    """One unit of work on a migrated database: commit on success, roll back on error."""
    from app.db import is_migrated, make_engine, make_sessionmaker

    settings = settings or cli_settings()
    engine = make_engine(settings)
    try:
        if not is_migrated(engine):
            raise CliError("the database is not migrated: run `stridelab db upgrade` first")
        session = make_sessionmaker(engine)()
        try:
            yield session
            session.commit()
        except BaseException:
            session.rollback()
            raise
        finally:
            session.close()
    finally:
        engine.dispose()
