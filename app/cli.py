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
from collections.abc import Sequence

from app import commands
from app.commands import dispatch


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
    return dispatch(build_parser(), argv)


if __name__ == "__main__":
    # Run the imported module's main, so that this file, run as `__main__`, does not build a
    # second copy of the CLI.
    from app.cli import main as _main

    sys.exit(_main())
