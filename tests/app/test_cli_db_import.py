"""`stridelab db`, `import` and `serve` from the command line: clear messages, exit status 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.cli import main
from tests.support.sets import build_set


@pytest.fixture
def workdir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.chdir(tmp_path)
    for key in ("STRIDELAB_DATABASE_URL", "STRIDELAB_MEDIA_DIR", "STRIDELAB_ENV"):
        monkeypatch.delenv(key, raising=False)
    return tmp_path


def test_db_upgrade_then_import(workdir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["db", "current"]) == 0
    assert "needs `stridelab db upgrade`" in capsys.readouterr().out
    assert main(["import", str(workdir)]) == 2
    assert "not migrated" in capsys.readouterr().err
    assert main(["db", "upgrade"]) == 0
    assert "up to date" in capsys.readouterr().out
    folder = build_set(workdir / "sets")
    assert main(["import", str(workdir / "sets")]) == 0
    assert "imported" in capsys.readouterr().out
    assert main(["import", str(folder)]) == 0
    assert "unchanged" in capsys.readouterr().out
    assert (workdir / "var" / "stimuli" / folder.name / "manifest.json").is_file()


def test_import_refuses_broken_set(workdir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["db", "upgrade"]) == 0
    folder = build_set(workdir / "sets")
    data = json.loads((folder / "manifest.json").read_text())
    data["levels"][0]["video_sha256"] = "f" * 64
    (folder / "manifest.json").write_text(json.dumps(data))
    capsys.readouterr()
    assert main(["import", str(folder)]) == 2
    err = capsys.readouterr().err
    assert "level-00.mp4" in err and "Traceback" not in err
    assert main(["import", str(workdir / "missing")]) == 2
    assert main(["import", str(workdir)]) == 2  # no set in it
    assert "no stimulus set" in capsys.readouterr().err


def test_serve_refuses_unmigrated(workdir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["serve", "--port", "8765"]) == 2
    assert "stridelab db upgrade" in capsys.readouterr().err


def test_bad_setting_is_named(
    workdir: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("STRIDELAB_DB_POOL_SIZE", "zero")
    assert main(["db", "upgrade"]) == 2
    assert "STRIDELAB_DB_POOL_SIZE" in capsys.readouterr().err
