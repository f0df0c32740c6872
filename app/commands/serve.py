"""`stridelab serve`: run the web app with uvicorn."""

from __future__ import annotations

import argparse

from app.commands import CliError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("serve", help="serve the web app")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=8000)
    parser.add_argument("--workers", type=int, default=1)
    parser.set_defaults(handler=handle)


def build_app():  # noqa: ANN201 - uvicorn factory
    from app.config import get_settings
    from app.main import create_app

    return create_app(get_settings())


def handle(args: argparse.Namespace) -> int:
    import uvicorn

    from app.config import SettingsError, load_settings
    from app.db import DatabaseUnavailableError
    from app.main import NotMigratedError, create_app

    if not 0 < args.port < 65536:
        raise CliError(f"--port {args.port}: must be 1..65535")
    if args.workers < 1:
        raise CliError("--workers must be at least 1")
    try:
        settings = load_settings()
        create_app(settings).state.engine.dispose()  # fail here, before binding, if unmigrated
    except (SettingsError, NotMigratedError, DatabaseUnavailableError) as exc:
        raise CliError(str(exc)) from None
    uvicorn.run(
        "app.commands.serve:build_app",
        factory=True,
        host=args.host,
        port=args.port,
        workers=args.workers,
        log_level="info",
    )
    return 0
