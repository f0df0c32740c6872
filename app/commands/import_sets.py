"""`stridelab import PATH`: verify and import a stimulus-set folder, or every set under a folder."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.cli import CliError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "import", help="verify a stimulus set folder (or a folder of sets) and import it"
    )
    parser.add_argument("path", type=Path, help="a set folder (holding manifest.json) or a parent")
    parser.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    from app.config import SettingsError, load_settings
    from app.db import is_migrated, make_engine, make_sessionmaker, session_scope
    from app.stimuli.service import SetImportError, import_set, import_tree

    try:
        settings = load_settings()
    except SettingsError as exc:
        raise CliError(str(exc)) from None
    path: Path = args.path
    if not path.is_dir():
        raise CliError(f"{path}: not a folder")
    engine = make_engine(settings)
    try:
        if not is_migrated(engine):
            raise CliError("the database is not migrated: run `stridelab db upgrade` first")
        factory = make_sessionmaker(engine)
        try:
            for session in session_scope(factory):
                if (path / "manifest.json").is_file():
                    results = [import_set(session, path, settings.media_dir)]
                else:
                    results = import_tree(session, path, settings.media_dir)
        except SetImportError as exc:
            raise CliError(f"refused: {exc}") from None
    finally:
        engine.dispose()
    if not results:
        raise CliError(f"{path}: no stimulus set (no manifest.json) found")
    for result in results:
        state = "imported" if result.created else "already imported, unchanged"
        print(f"{result.set_id}: {state} ({result.folder})")
    return 0
