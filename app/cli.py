"""The `stridelab` command.

Each command group lives in its own module under `app.commands` and exposes
`register(subparsers)`; the module's handlers return an exit status. Modules are discovered
at start so feature folders add commands without editing this file. Heavy imports (MuJoCo,
the web stack) happen inside handlers, so `stridelab --help` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Callable, Sequence

from app import commands
from research.errors import ResearchError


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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="stridelab",
        description="Perceptual experiments on noise in animated human running.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    subparsers.required = True
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name in commands.NOT_COMMANDS:
            continue
        module = importlib.import_module(f"app.commands.{info.name}")
        module.register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        status = args.handler(args)
    except (CliError, ResearchError) as exc:
        print(f"stridelab {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return int(status or 0)


if __name__ == "__main__":
    # Run the imported module's main, so that handlers' `app.cli.CliError` is the class caught
    # (as `__main__`, this file would define a second CliError).
    from app.cli import main as _main

    sys.exit(_main())
