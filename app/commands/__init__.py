"""Command groups of the `stridelab` CLI: one module each, each with `register(subparsers)`.

`NOT_COMMANDS` names the modules here that are shared by the commands rather than commands
themselves (app.cli skips them, and does not import them for `stridelab --help`)."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence

from research.errors import ResearchError

NOT_COMMANDS = frozenset({"session"})


class CliError(Exception):
    """A user-facing error: printed without a traceback, exit status 2."""


def lazy_handler(module_name: str) -> Callable[[argparse.Namespace], int]:
    """A handler that imports `module_name` and runs its `main(args)` only when the command runs:
    the research tools pull in MuJoCo and matplotlib, which `stridelab serve` never needs."""

    def handle(args: argparse.Namespace) -> int:
        module = importlib.import_module(module_name)
        try:
            return int(module.main(args) or 0)
        except (CliError, ResearchError):
            raise
        except ValueError as exc:
            raise CliError(str(exc)) from None

    return handle



def dispatch(parser: argparse.ArgumentParser, argv: Sequence[str] | None = None) -> int:
    """Parse `argv` and run the chosen command's handler: a CliError, a ResearchError or a
    database that cannot be used is printed without a traceback (exit status 2), an interrupt
    gives 130."""
    from app.db import DatabaseUnavailableError

    args = parser.parse_args(argv)
    try:
        status = args.handler(args)
    except (CliError, ResearchError, DatabaseUnavailableError) as exc:
        print(f"stridelab {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return int(status or 0)
