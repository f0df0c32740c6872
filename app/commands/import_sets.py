"""`stridelab import PATH`: verify and import a stimulus-set folder, or every set under a folder."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.commands import CliError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "import", help="verify a stimulus set folder (or a folder of sets) and import it"
    )
    parser.add_argument("path", type=Path, help="a set folder (holding manifest.json) or a parent")
    parser.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    # Imported when the command runs, so that `stridelab --help` stays fast (app/cli.py).
    from app.commands.session import cli_session, cli_settings
    from app.stimuli.service import SetImportError, import_set, import_tree

    settings = cli_settings()
    path: Path = args.path
    if not path.is_dir():
        raise CliError(f"{path}: not a folder")
    try:
        with cli_session(settings) as session:
            if (path / "manifest.json").is_file():
                results = [import_set(session, path, settings.media_dir)]
            else:
                results = import_tree(session, path, settings.media_dir)
    except SetImportError as exc:
        raise CliError(f"refused: {exc}") from None
    if not results:
        raise CliError(f"{path}: no stimulus set (no manifest.json) found")
    for result in results:
        state = "imported" if result.created else "already imported, unchanged"
        print(f"{result.set_id}: {state} ({result.folder})")
    return 0
