"""`stridelab db upgrade|downgrade|current`: the schema exists only through these migrations."""

from __future__ import annotations

import argparse

from app.commands import CliError

# The handlers import Alembic, SQLAlchemy and the app's database modules when they run, so that
# `stridelab --help` stays fast (app/cli.py).


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("db", help="database migrations")
    sub = parser.add_subparsers(dest="db_command", metavar="ACTION")
    sub.required = True
    up = sub.add_parser("upgrade", help="migrate to the newest schema (or REVISION)")
    up.add_argument("revision", nargs="?", default="head")
    up.set_defaults(handler=_upgrade)
    down = sub.add_parser("downgrade", help="migrate down to REVISION (e.g. base)")
    down.add_argument("revision")
    down.set_defaults(handler=_downgrade)
    cur = sub.add_parser("current", help="print the database's revision and the code's head")
    cur.set_defaults(handler=_current)


def _engine():  # noqa: ANN202
    from app.commands.session import cli_settings
    from app.db import make_engine

    return make_engine(cli_settings())


def _run(action, revision: str) -> int:  # noqa: ANN001
    from alembic.util.exc import CommandError
    from sqlalchemy.exc import OperationalError

    engine = _engine()
    try:
        action(engine, revision)
    except CommandError as exc:
        raise CliError(f"migration failed: {exc}") from None
    except OperationalError as exc:
        raise CliError(f"cannot reach the database {engine.url!r}: {exc.orig}") from None
    finally:
        engine.dispose()
    return _current(None)


def _upgrade(args: argparse.Namespace) -> int:
    from app.migrate import upgrade

    return _run(upgrade, args.revision)


def _downgrade(args: argparse.Namespace) -> int:
    from app.migrate import downgrade

    return _run(downgrade, args.revision)


def _current(_args: argparse.Namespace | None) -> int:
    from sqlalchemy.exc import OperationalError

    from app.migrate import current_revision, head_revision

    engine = _engine()
    try:
        current = current_revision(engine)
    except OperationalError as exc:
        raise CliError(f"cannot reach the database {engine.url!r}: {exc.orig}") from None
    finally:
        engine.dispose()
    head = head_revision()
    state = "up to date" if current == head else "needs `stridelab db upgrade`"
    print(f"database revision: {current or 'none'}; code head: {head} ({state})")
    return 0
