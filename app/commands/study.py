"""`stridelab study check FILE | keys`: validate a study file and print its plan, or print the
study file's keys table (the one docs/studies.md carries)."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.commands import CliError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("study", help="study files: check one, or list their keys")
    actions = parser.add_subparsers(dest="study_command", metavar="ACTION", required=True)
    check = actions.add_parser(
        "check", help="validate a study file and print the plan: trials per participant, the "
        "order tables, the expected time and what the videos weigh")
    check.add_argument("file", type=Path, help="the study file (TOML)")
    check.add_argument("--media", type=Path, default=None,
                       help="where built sets are (default: the media folder of the settings)")
    check.set_defaults(handler=handle_check)
    keys = actions.add_parser("keys", help="print the study file's keys as a Markdown table")
    keys.set_defaults(handler=handle_keys)


def handle_check(args: argparse.Namespace) -> int:
    # Imported when the command runs, so that `stridelab --help` stays fast (app/cli.py).
    from app.commands.session import cli_settings
    from app.experiments.study_file import StudyFileError, parse_study
    from app.experiments.study_plan import format_plan, plan_study

    path: Path = args.file
    if not path.is_file():
        raise CliError(f"{path}: no such study file")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CliError(f"{path}: cannot read it ({exc})") from None
    try:
        study = parse_study(text, source=str(path))
    except StudyFileError as exc:
        raise CliError(f"{path}: {len(exc.problems)} problem(s):\n  "
                       + "\n  ".join(exc.problems)) from None
    media = args.media if args.media is not None else cli_settings().media_dir
    print(format_plan(plan_study(study, Path(media))))
    return 0


def handle_keys(_args: argparse.Namespace) -> int:
    from app.experiments.study_file import study_keys_markdown

    print(study_keys_markdown(), end="")
    return 0
