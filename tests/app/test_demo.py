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


def test_prepare_demo_builds_when_empty_and_reports_failure(tmp_path: Path, capsys) -> None:  # noqa: ANN001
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
    # Before the long build the demo says what it builds and about how long it takes.
    err = capsys.readouterr().err
    assert err.startswith("building the default stimulus set (10 levels of 10 s")
    assert "min on this machine" in err


def test_the_build_headline_scales_with_the_machine() -> None:
    from app.demo import build_headline

    args = ["precompute", "--runner", "male", "--levels", "10", "--duration", "10"]
    one, four = build_headline(args, 1), build_headline(args, 4)
    assert "the male runner" in one and "(1 cores)" in one
    minutes = [int(h.split("about ")[1].split(" min")[0]) for h in (one, four)]
    assert minutes == [7, 2]  # 10 levels x 42 CPU-s, on 1 and on 4 workers


def test_default_set_arguments(tmp_path: Path) -> None:
    args = default_precompute_args(tmp_path)
    assert args[0] == "precompute"
    assert ("--runner" in args) != ("--mocap" in args)
    assert args[args.index("--levels") + 1] == "10"
    assert args[args.index("--noise") + 1] == "in_phase_sine"
