"""`stridelab worker`: the precompute worker that runs the dashboard's jobs one at a time."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from app.commands import CliError


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "worker",
        help="run queued precompute jobs one at a time (the dashboard's worker)",
        description="Run the precompute_jobs queue: claim the oldest queued job, build its set "
        "into the media folder, import it, repeat. Only one worker runs per var/ folder.",
    )
    parser.add_argument("--once", action="store_true",
                        help="stop when the queue is empty instead of waiting for jobs")
    parser.add_argument("--poll", type=float, default=2.0, metavar="S",
                        help="seconds between looks at an empty queue")
    parser.add_argument("--detach", action="store_true",
                        help="start the worker in the background (its own session) and return")
    parser.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    # Imported when the command runs, so that `stridelab --help` stays fast (app/cli.py).
    from app.commands.session import cli_settings, require_migrated
    from app.jobs import start_detached_worker
    from app.worker import run_worker

    if args.poll <= 0:
        raise CliError(f"--poll: must be > 0 s, got {args.poll}")
    settings = cli_settings()
    require_migrated(settings)

    if args.detach:
        pid = start_detached_worker(settings)
        if pid is None:
            print("a precompute worker is already running", file=sys.stderr)
        else:
            print(f"precompute worker started (pid {pid})")
        return 0
    try:
        ran = run_worker(settings, once=args.once, poll_s=args.poll)
    except KeyboardInterrupt:
        print("precompute worker stopped", file=sys.stderr)
        return 0
    if ran < 0:
        raise CliError("another precompute worker is already running for this var/ folder")
    return 0
