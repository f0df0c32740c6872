"""Importing stimulus sets: hashes checked, broken sets refused naming the file, idempotent."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from sqlalchemy import func, select

from app.config import Settings
from app.models import Stimulus, StimulusSet
from app.stimuli.service import SetImportError, import_set
from tests.support.sets import build_set


def _count(factory, model) -> int:  # noqa: ANN001
    with factory() as session:
        return session.scalar(select(func.count()).select_from(model))


def test_import_creates_rows_and_is_idempotent(
    settings: Settings,
    session_factory,
    tmp_path: Path,  # noqa: ANN001
) -> None:
    folder = build_set(tmp_path / "src", n_levels=4)
    with session_factory() as session:
        first = import_set(session, folder, settings.media_dir)
        session.commit()
    assert first.created
    assert (settings.media_dir / first.set_id / "manifest.json").is_file()
    with session_factory() as session:
        again = import_set(session, folder, settings.media_dir)
        session.commit()
    assert not again.created
    assert _count(session_factory, StimulusSet) == 1
    assert _count(session_factory, Stimulus) == 4
    with session_factory() as session:
        row = session.get(StimulusSet, first.set_id)
        assert row.n_levels == 4 and row.maximum_rad_p2p == pytest.approx(0.65)


def test_altered_file_is_refused_naming_it(
    settings: Settings,
    session_factory,
    tmp_path: Path,  # noqa: ANN001
) -> None:
    folder = build_set(tmp_path / "src")
    video = folder / "level-01.mp4"
    video.write_bytes(video.read_bytes()[:-10])
    with session_factory() as session, pytest.raises(SetImportError, match="level-01.mp4"):
        import_set(session, folder, settings.media_dir)
    assert _count(session_factory, StimulusSet) == 0
    assert not (settings.media_dir / folder.name).exists()


def test_missing_file_and_bad_manifest(
    settings: Settings,
    session_factory,
    tmp_path: Path,  # noqa: ANN001
) -> None:
    folder = build_set(tmp_path / "src")
    (folder / "level-02.jpg").unlink()
    with session_factory() as session, pytest.raises(SetImportError, match="level-02.jpg"):
        import_set(session, folder, settings.media_dir)
    other = build_set(tmp_path / "src2", tag="other")
    data = json.loads((other / "manifest.json").read_text())
    data["levels"][1]["fraction_of_maximum"] = 0.9
    (other / "manifest.json").write_text(json.dumps(data))
    with session_factory() as session, pytest.raises(SetImportError, match="fraction_of_maximum"):
        import_set(session, other, settings.media_dir)
    (other / "manifest.json").write_text("{not json")
    with session_factory() as session, pytest.raises(SetImportError, match="not valid JSON"):
        import_set(session, other, settings.media_dir)


def test_path_escaping_manifest_is_refused(
    settings: Settings,
    session_factory,
    tmp_path: Path,  # noqa: ANN001
) -> None:
    folder = build_set(tmp_path / "src")
    data = json.loads((folder / "manifest.json").read_text())
    data["levels"][0]["video"] = "../outside.mp4"
    (folder / "manifest.json").write_text(json.dumps(data))
    with session_factory() as session, pytest.raises(SetImportError, match="inside the set"):
        import_set(session, folder, settings.media_dir)


def test_renamed_folder_is_refused(
    settings: Settings,
    session_factory,
    tmp_path: Path,  # noqa: ANN001
) -> None:
    folder = build_set(tmp_path / "src")
    renamed = folder.with_name("0123456789abcdef")
    shutil.move(folder, renamed)
    with session_factory() as session, pytest.raises(SetImportError, match="does not match"):
        import_set(session, renamed, settings.media_dir)
