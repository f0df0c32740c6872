"""`stridelab export --experiment SLUG --format csv|json|bundle [--events] [--out PATH]`: the
same tidy exports as the API (exclusions marked, previews left out)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from app.commands import CliError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("export", help="export an experiment's data")
    parser.add_argument("--experiment", required=True, metavar="SLUG")
    parser.add_argument("--format", required=True, choices=("csv", "json", "bundle"))
    parser.add_argument(
        "--events", action="store_true", help="view events instead of choices (csv/json)"
    )
    parser.add_argument(
        "--out",
        type=Path,
        metavar="PATH",
        help="write here (default: stdout; a bundle needs --out)",
    )
    parser.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    # Imported when the command runs, so that `stridelab --help` stays fast (app/cli.py).
    from app.api import exports
    from app.commands.session import cli_session
    from app.experiments import get_experiment

    if args.format == "bundle" and args.out is None:
        raise CliError("--out: a bundle is a zip file; give a path")
    if args.format == "bundle" and args.events:
        raise CliError("--events: the bundle always holds both choices and events")
    if args.out is not None and not args.out.parent.is_dir():
        raise CliError(f"--out: folder {args.out.parent} does not exist")
    with cli_session() as session:
        experiment = get_experiment(session, args.experiment)
        if experiment is None:
            raise CliError(f"--experiment: no experiment {args.experiment!r}")
        if args.format == "bundle":
            args.out.write_bytes(exports.bundle_bytes(session, experiment))
            print(f"wrote {args.out}")
            return 0
        filters = exports.Filters()
        if args.events:
            rows = exports.event_rows(session, experiment, filters)
            columns = exports.EVENT_COLUMNS
        else:
            rows = exports.choice_rows(session, experiment, filters)
            columns = exports.CHOICE_COLUMNS
        chunks = (
            exports.csv_stream(rows, columns) if args.format == "csv" else exports.json_stream(rows)
        )
        if args.out is None:
            for chunk in chunks:
                sys.stdout.write(chunk)
            if args.format == "json":
                sys.stdout.write("\n")
        else:
            with args.out.open("w", encoding="utf-8", newline="") as fh:
                for chunk in chunks:
                    fh.write(chunk)
            print(f"wrote {args.out}")
    return 0
