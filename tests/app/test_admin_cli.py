"""`stridelab admin create`, `stridelab analyze`, `stridelab export`: in-process, on the test
database; user errors exit 2 with a message."""

from __future__ import annotations

import io
import json
import zipfile

import numpy as np
import pytest
from sqlalchemy import select

from app import auth
from app.analysis import stats
from app.cli import main
from app.models import AdminUser
from tests.app.test_admin_support import (
    add_choices,
    fast_argon2,  # noqa: F401 - autouse fixture
    make_experiment,
)


def test_admin_create(cli_env, session_factory, monkeypatch, capsys) -> None:  # noqa: ANN001
    monkeypatch.setenv("STRIDELAB_ADMIN_PASSWORD", "a long enough password")
    assert main(["admin", "create", "carol"]) == 0
    with session_factory() as session:
        assert session.scalar(select(AdminUser.username)) == "carol"
    assert main(["admin", "create", "carol"]) == 2
    assert "already exists" in capsys.readouterr().err
    monkeypatch.setenv("STRIDELAB_ADMIN_PASSWORD", "short")
    assert main(["admin", "create", "dave"]) == 2
    assert "at least 10 characters" in capsys.readouterr().err
    # A lost or compromised password: set a new one; every session of the account ends.
    assert main(["admin", "set-password", "carol"]) == 2
    assert "at least 10 characters" in capsys.readouterr().err
    monkeypatch.setenv("STRIDELAB_ADMIN_PASSWORD", "a brand new password")
    assert main(["admin", "set-password", "carol"]) == 0
    assert "sessions have ended" in capsys.readouterr().out
    with session_factory() as session:
        carol = session.scalar(select(AdminUser))
        assert auth.verify_password(carol.password_hash, "a brand new password")
        assert carol.session_generation == 1
    assert main(["admin", "set-password", "nobody"]) == 2
    assert "no researcher account 'nobody'" in capsys.readouterr().err


A = [0, 1, 2, 2, 3, 3, 3, 4, 5, 6, 8]
B = [1, 6, 6, 7, 1, 6]


def test_analyze_and_compare(cli_env, make_stimulus_set, session_factory, capsys) -> None:  # noqa: ANN001
    sid = make_stimulus_set(n_levels=10)
    make_experiment(session_factory, "a", [sid])
    make_experiment(session_factory, "b", [sid])
    add_choices(session_factory, "a", A)
    add_choices(session_factory, "b", B)
    assert main(["analyze", "--experiment", "a", "--compare", "b", "--half-width", "1"]) == 0
    out = capsys.readouterr().out
    s = stats.describe(stats.counts_from_choices(A, 10))
    assert f"[{s.ci_low:.3f}, {s.ci_high:.3f}]" in out
    assert "x-hat" in out and "Student's t" in out and "Mann-Whitney" in out
    p = stats.t_test(
        stats.counts_from_choices(A, 10), stats.counts_from_choices(B, 10), equal_var=True
    ).p
    assert f"p = {p:.4f}" in out
    assert main(["analyze", "--experiment", "a", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)["report"]
    assert rep["conditions"][0]["mean"] == pytest.approx(np.mean(A))
    assert main(["analyze", "--experiment", "a", "--pool", "a", "b"]) == 0
    out = capsys.readouterr().out
    pooled = stats.describe(stats.counts_from_choices(A + B, 10))
    assert f"[{pooled.ci_low:.3f}, {pooled.ci_high:.3f}]" in out
    assert main(["analyze", "--experiment", "a", "--pool", "a", "zz"]) == 2
    make_experiment(session_factory, "empty", [sid])
    assert main(["analyze", "--experiment", "empty"]) == 0
    assert "x-hat" in capsys.readouterr().out
    assert main(["analyze", "--experiment", "nope"]) == 2
    assert "no experiment 'nope'" in capsys.readouterr().err
    assert main(["analyze", "--experiment", "a", "--compare", "zzz"]) == 2
    assert main(["analyze", "--experiment", "a", "--half-width", "-1"]) == 2


def test_export(cli_env, make_stimulus_set, session_factory, tmp_path, capsys) -> None:  # noqa: ANN001
    make_experiment(session_factory, "a", [make_stimulus_set()])
    add_choices(session_factory, "a", [0, 1, 2], events=[("play", 0, {})])
    assert main(["export", "--experiment", "a", "--format", "csv"]) == 0
    assert capsys.readouterr().out.count("\n") == 4
    assert main(["export", "--experiment", "a", "--format", "json", "--events"]) == 0
    assert len(json.loads(capsys.readouterr().out)) == 3
    out = tmp_path / "a.zip"
    assert main(["export", "--experiment", "a", "--format", "bundle", "--out", str(out)]) == 0
    assert "choices.csv" in zipfile.ZipFile(io.BytesIO(out.read_bytes())).namelist()
    assert main(["export", "--experiment", "a", "--format", "bundle"]) == 2
    assert main(["export", "--experiment", "zzz", "--format", "csv"]) == 2
    with pytest.raises(SystemExit) as exc:
        main(["export", "--experiment", "a", "--format", "xls"])
    assert exc.value.code == 2
