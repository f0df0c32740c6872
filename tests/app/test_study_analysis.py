"""A study's analysis from participants who took it through the HTTP flow (simulated observers
with a known set effect): the API, `stridelab analyze --study FILE --json` and the dashboard page
show the same numbers; the within-subject tests equal a recomputation from the exported rows;
excluded participants are left out; bad requests are clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import tomli_w
from sqlalchemy import select

from app import auth
from app.analysis import within
from app.analysis.trials import trial_rows
from app.cli import main
from app.experiments import get_experiment
from app.experiments.studies import open_study
from app.experiments.study_file import parse_study
from app.models import AdminUser
from app.participation.assignment import seeded_tokens
from app.pilot.direct import participant_rng
from app.pilot.http_flow import run_participant
from app.pilot.observers import draw_observer, parse_observer
from app.pilot.service import levels_lookup
from tests.app.test_admin_support import (
    fast_argon2,  # noqa: F401 - autouse fixture
    login,
    make_admin,
    make_experiment,
)

N_PARTICIPANTS = 16


def _study_doc(set_ids: list[str]) -> dict:
    return {
        "slug": "three-sets",
        "title": "Three sets",
        "texts": {"consent": "You will watch short videos."},
        "sets": [{"name": n, "set": s} for n, s in zip(("a", "b", "c"), set_ids, strict=True)],
        "blocks": [{"name": "main", "trials": ["a", "b", "c", "a"], "order": "williams"}],
        "catch": [{"kind": "instructed", "every": 4}],
        "exclusions": {"max_failed_catch": 0},
        "analysis": {"outcome": "chosen_level", "fixed": ["set", "trial_index"]},
    }


@pytest.fixture
def taken_study(client, session_factory, make_stimulus_set, tmp_path):  # noqa: ANN001, ANN201
    """The study opened, and taken by 16 observers (the last fails its catch trial)."""
    set_ids = [make_stimulus_set(n_levels=10, n_frames=4) for _ in range(3)]
    text = tomli_w.dumps(_study_doc(set_ids))
    path = tmp_path / "three-sets.toml"
    path.write_text(text)
    make_admin(session_factory)
    with session_factory() as session:
        admin = session.scalar(select(AdminUser))
        open_study(session, admin, parse_study(text), dict(zip("abc", set_ids, strict=True)))
        session.commit()
    good = parse_observer("mean=4,between_sd=1.5,within_sd=1.5,effect=set:b=2,effect=set:c=-1")
    bad = parse_observer("mean=4,between_sd=1.5,within_sd=1.5,catch_fail=1")
    levels_of = levels_lookup(session_factory)
    # Seeded tokens: each participant's shown order (drawn from the token) is the same every run,
    # so the effect estimates asserted below do not depend on luck.
    with seeded_tokens(5):
        for i in range(N_PARTICIPANTS):
            client.cookies.clear()
            rng = participant_rng(5, 0, i)
            observer = draw_observer(good if i < N_PARTICIPANTS - 1 else bad, rng)
            answers = run_participant(client, "three-sets", f"obs{i}", observer, rng, levels_of)
            assert len(answers) == 5  # 4 main trials and 1 catch trial
    client.cookies.clear()
    return path


def _api_token(session_factory) -> str:  # noqa: ANN001
    with session_factory() as session:
        admin = session.scalar(select(AdminUser))
        _row, token = auth.create_api_token(session, admin, "tests")
        session.commit()
    return token


def test_api_cli_and_page_agree(taken_study, client, session_factory, cli_env, capsys) -> None:  # noqa: ANN001
    token = _api_token(session_factory)
    response = client.get("/api/v1/experiments/three-sets/study-analysis",
                          headers={"Authorization": f"Bearer {token}"})
    assert response.status_code == 200, response.text
    api = response.json()
    capsys.readouterr()
    assert main(["analyze", "--study", str(taken_study), "--json"]) == 0
    cli = json.loads(capsys.readouterr().out)
    assert cli == api
    assert main(["analyze", "--study", str(taken_study)]) == 0
    text = capsys.readouterr().out
    fit = api["mixed_model"]
    assert "error" not in fit, fit
    assert f"{fit['coefficients'][1]['estimate']:.3f}" in text

    assert login(client).status_code == 303
    page = client.get("/admin/experiments/three-sets/study-analysis")
    assert page.status_code == 200
    for c in fit["coefficients"]:
        assert f"{c['estimate']:.3f}" in page.text
    for s in api["sets"]:
        assert f"{s['mean']:.3f}" in page.text
    assert "Study analysis" in client.get("/admin/experiments/three-sets").text


def test_the_analysis_is_the_exported_rows_recomputed(taken_study, session_factory) -> None:  # noqa: ANN001
    from app.analysis.study_report import study_report

    with session_factory() as session:
        experiment = get_experiment(session, "three-sets")
        rep = study_report(session, experiment)
        rows = list(trial_rows(session, experiment))
    assert rep["participants"] == {"with_trials": 16, "excluded": 1, "used": 15}
    assert rep["rows"] == {"trials": 16 * 5, "main": 16 * 4, "used": 15 * 4}
    # Recompute the a-b pair from the rows as trials.csv has them.
    first: dict[tuple[str, str], int] = {}
    for r in sorted(rows, key=lambda r: (r["participant"], r["trial_index"])):
        if r["kind"] == "main" and not r["excluded"]:
            first.setdefault((r["participant"], r["set"]), r["chosen_level"])
    people = sorted({p for p, _s in first})
    expected = within.paired_comparison([first[(p, "a")] for p in people],
                                        [first[(p, "b")] for p in people])
    pair = next(e for e in rep["paired"] if (e["a"], e["b"]) == ("a", "b"))
    assert pair["n"] == 15
    assert pair["t"] == pytest.approx(expected.t) and pair["p_t"] == pytest.approx(expected.p_t)
    assert pair["p_wilcoxon"] == pytest.approx(expected.p_wilcoxon)
    assert pair["p_t_holm"] >= pair["p_t"]
    # Set a is shown twice: its consistency; block main has 3 sets: Friedman.
    assert [c["set"] for c in rep["consistency"]] == ["a"] and rep["consistency"][0]["n"] == 15
    assert rep["friedman"][0]["sets"] == ["a", "b", "c"] and rep["friedman"][0]["n"] == 15
    # The observers' effects show: b above a, c below.
    coef = {c["name"]: c for c in rep["mixed_model"]["coefficients"]}
    assert coef["set[b]"]["estimate"] > 0.5 and coef["set[c]"]["estimate"] < 0
    assert rep["mixed_model"]["n_participants"] == 15 and rep["mixed_model"]["n_rows"] == 60
    assert rep["ordinal_model"]["coefficients"][0]["name"] == "set[b]"
    means = {s["set"]: s["mean"] for s in rep["sets"]}
    assert means["b"] > means["a"] > means["c"]
    assert np.isfinite(rep["mixed_model"]["random_intercept_variance"])


def test_bad_requests_are_clear_errors(client, session_factory, make_stimulus_set, cli_env,  # noqa: ANN001
                                       tmp_path, capsys) -> None:
    make_admin(session_factory)
    make_experiment(session_factory, "single", [make_stimulus_set()])
    token = _api_token(session_factory)
    headers = {"Authorization": f"Bearer {token}"}
    response = client.get("/api/v1/experiments/single/study-analysis", headers=headers)
    assert response.status_code == 422 and "not a study" in response.json()["detail"]
    assert client.get("/api/v1/experiments/nope/study-analysis", headers=headers).status_code \
        == 404
    path = tmp_path / "other.toml"
    path.write_text(tomli_w.dumps(_study_doc(["0" * 16, "1" * 16, "2" * 16])))
    assert main(["analyze", "--study", str(path)]) == 2
    assert "no study 'three-sets' is open here" in capsys.readouterr().err
    assert main(["analyze", "--study", str(tmp_path / "missing.toml")]) == 2
    assert main(["analyze", "--study", str(path), "--compare", "x"]) == 2
    assert "for --experiment" in capsys.readouterr().err
