"""`stridelab admin create USERNAME` and `stridelab admin set-password USERNAME`: a researcher
account, or a new password for one (a lost or compromised password; every session of the account
ends). The password is asked twice, or read from STRIDELAB_ADMIN_PASSWORD for scripts; never taken
from the command line, where `ps` shows it."""

from __future__ import annotations

import argparse
import os
import sys

from app.commands import CliError

PASSWORD_ENV = "STRIDELAB_ADMIN_PASSWORD"


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("admin", help="manage researcher accounts")
    sub = parser.add_subparsers(dest="admin_command", metavar="ACTION")
    sub.required = True
    create = sub.add_parser("create", help="create a researcher account")
    create.add_argument("username")
    create.set_defaults(handler=handle_create)
    reset = sub.add_parser("set-password", help="set a researcher account's password (every "
                           "session of the account ends)")
    reset.add_argument("username")
    reset.set_defaults(handler=handle_set_password)


def _password() -> str:
    from_env = os.environ.get(PASSWORD_ENV)
    if from_env is not None:
        return from_env
    if not sys.stdin.isatty():
        raise CliError(f"no terminal to ask for the password: set {PASSWORD_ENV}")
    import getpass

    first = getpass.getpass("password: ")
    if getpass.getpass("again: ") != first:
        raise CliError("the two passwords differ")
    return first


def handle_create(args: argparse.Namespace) -> int:
    # Imported when the command runs, so that `stridelab --help` stays fast (app/cli.py).
    from app.auth import AuthError, create_admin
    from app.commands.session import cli_session

    password = _password()
    try:
        with cli_session() as session:
            admin = create_admin(session, args.username, password)
            username = admin.username
    except AuthError as exc:
        raise CliError(str(exc)) from None
    print(f"created researcher account {username!r}; log in at /admin/login")
    return 0


def handle_set_password(args: argparse.Namespace) -> int:
    from sqlalchemy import select

    from app.auth import AuthError, set_password
    from app.commands.session import cli_session
    from app.models import AdminUser

    password = _password()
    try:
        with cli_session() as session:
            admin = session.scalar(select(AdminUser).where(AdminUser.username == args.username))
            if admin is None:
                raise CliError(f"no researcher account {args.username!r}")
            set_password(session, admin, password, why="password set from the command line")
    except AuthError as exc:
        raise CliError(str(exc)) from None
    print(f"password of {args.username!r} set; its sessions have ended")
    return 0
