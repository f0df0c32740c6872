"""`stridelab demo`: prepare the demo (database, default set, experiment, admin) and serve it."""

from __future__ import annotations

import argparse

from app.commands import CliError, dispatch
from app.commands import precompute as precompute_command


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "demo", help="build the default stimulus set if needed, create a demo experiment, serve it"
    )
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=8000)
    parser.add_argument("--no-serve", action="store_true", help="prepare only, do not serve")
    parser.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    from app.config import SettingsError, load_settings
    from app.demo import DemoError, prepare_demo

    if not 0 < args.port < 65536:
        raise CliError(f"--port {args.port}: must be 1..65535")
    try:
        settings = load_settings(base_url=f"http://{args.host}:{args.port}")
    except SettingsError as exc:
        raise CliError(str(exc)) from None
    if settings.env == "production":
        raise CliError("the demo is for development; unset STRIDELAB_ENV=production")
    try:
        state = prepare_demo(settings, build_set=_precompute)
    except DemoError as exc:
        raise CliError(str(exc)) from None
    print()
    print(f"stimulus sets: {', '.join(state.set_ids)}")
    print(f"participant link: {state.experiment_url}")
    print(f"admin dashboard:  {state.admin_url}  (user: admin)")
    if state.admin_password:
        print(f"admin password:   {state.admin_password}   <- shown only this once")
    else:
        print("admin password:   set when the account was created (run `stridelab admin create "
              "USERNAME`")
        print("                  for a new account, `stridelab admin set-password admin` for a "
              "new password)")
    print()
    if args.no_serve:
        return 0
    import os

    import uvicorn

    from app.jobs import STOPS_WITH_ENV
    from app.main import create_app

    # A precompute worker the demo's dashboard starts stops when this server does.
    os.environ[STOPS_WITH_ENV] = str(os.getpid())
    uvicorn.run(create_app(settings), host=args.host, port=args.port, log_level="info")
    return 0


def _precompute(argv: list[str]) -> int:
    """`stridelab precompute ARGV...` run here, with the CLI's error handling."""
    parser = argparse.ArgumentParser(prog="stridelab")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    precompute_command.register(subparsers)
    return dispatch(parser, argv)
