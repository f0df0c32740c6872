"""`stridelab demo` prepares a served experiment over the sets it finds (or builds one)."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.config import load_settings
from app.demo import DemoError, default_precompute_args, prepare_demo
from app.main import create_app
from tests.support.sets import build_set


def test_prepare_demo_reuses_sets_and_is_idempotent(tmp_path: Path) -> None:
    settings = load_settings(
        env="development",
        database_url=f"sqlite:///{tmp_path / 'demo.db'}",
        media_dir=tmp_path / "stimuli",
        var_dir=tmp_path / "var",
    )
    set_folder = build_set(tmp_path / "stimuli", n_levels=4)

    def must_not_build(_args: list[str]) -> int:
        raise AssertionError("a set exists: the demo must not build another")

    first = prepare_demo(settings, build_set=must_not_build)
    assert first.set_ids == [set_folder.name]
    assert first.admin_password and len(first.admin_password) >= 12
    assert first.experiment_url.endswith("/e/demo")
    second = prepare_demo(settings, build_set=must_not_build)
    assert second.admin_password is None
    app = create_app(settings)
    with TestClient(app) as client:
        page = client.get("/e/demo")
        assert page.status_code == 200
        assert "stridelab demo" in page.text
    app.state.engine.dispose()


def test_prepare_demo_builds_when_empty_and_reports_failure(tmp_path: Path) -> None:
    settings = load_settings(
        env="development",
        database_url=f"sqlite:///{tmp_path / 'demo.db'}",
        media_dir=tmp_path / "stimuli",
        var_dir=tmp_path / "var",
    )
    calls: list[list[str]] = []

    def failing_build(args: list[str]) -> int:
        calls.append(args)
        return 2

    with pytest.raises(DemoError, match="failed"):
        prepare_demo(settings, build_set=failing_build)
    assert calls and calls[0][0] == "precompute"
    assert "--out" in calls[0]


def test_default_set_arguments(tmp_path: Path) -> None:
    args = default_precompute_args(tmp_path)
    assert args[0] == "precompute"
    assert ("--runner" in args) != ("--mocap" in args)
    assert args[args.index("--levels") + 1] == "10"
    assert args[args.index("--noise") + 1] == "in_phase_sine"
