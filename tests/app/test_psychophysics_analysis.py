"""The adjustment and detection analysis of a study, from simulated observers through the HTTP
flow: the API report, the dashboard page, the row exports and the bundle agree with the stored
answers."""

from __future__ import annotations

import csv
import io
import zipfile

import numpy as np
import pytest
import tomli_w
from sqlalchemy import select

from app.auth import create_admin
from app.experiments.studies import open_study
from app.experiments.study_file import parse_study
from app.models import DetectionRun, Participant, Response, Stimulus, Trial
from app.participation.assignment import seeded_tokens
from app.pilot.http_flow import run_participant
from app.pilot.psychophysics import LadderSpec, draw_ladder_observer
from app.pilot.service import levels_lookup

N_PARTICIPANTS = 6


@pytest.fixture
def api_headers(session_factory, study) -> dict[str, str]:  # noqa: ANN001
    from app import auth
    from app.models import AdminUser

    with session_factory() as session:
        _row, token = auth.create_api_token(session, session.scalar(select(AdminUser)), "t")
        session.commit()
    return {"Authorization": f"Bearer {token}"}


@pytest.fixture
def study(client, session_factory, make_stimulus_set):  # noqa: ANN001, ANN201
    set_id = make_stimulus_set(n_levels=8, maximum_rad=0.8)
    text = tomli_w.dumps({
        "slug": "ladders", "title": "How much noise?",
        "texts": {"consent": "Simulated.", "instructions": "Look closely."},
        "recruitment": {"target_participants": 50, "time_limit_min": 60},
        "sets": [{"name": "ladder", "set": set_id}],
        "blocks": [
            {"name": "adjusting", "task": "adjust", "trials": ["ladder", "ladder"]},
            {"name": "detecting", "task": "detect", "trials": ["ladder"], "trials_per_run": 12,
             "lapse": 0.02},
        ],
    })
    with session_factory() as session:
        admin = create_admin(session, "lead", "a-long-enough-password")
        open_study(session, admin, parse_study(text), {"ladder": set_id})
        session.commit()
        amplitudes = [s.amplitude_rad_p2p for s in session.scalars(
            select(Stimulus).where(Stimulus.set_id == set_id).order_by(Stimulus.level))]
    spec = LadderSpec(mean_level=4.0, between_sd=1.0, within_sd=0.5, start_pull=0.4,
                      threshold_rad=0.35, slope=3.0, lapse=0.02, between_log_sd=0.2)
    rng = np.random.default_rng(7)
    levels_of = levels_lookup(session_factory)
    # A trial's start level is drawn from the participant's token: seeded tokens make the
    # start-pull estimate below the same on every run (12 trials estimate it loosely).
    with seeded_tokens(3):
        for k in range(N_PARTICIPANTS):
            client.cookies.clear()
            run_participant(client, "ladders", f"ladder-{k}", draw_ladder_observer(spec, rng),
                            rng, levels_of, lambda _name: amplitudes)
    return set_id


def test_the_report_page_and_exports_match_the_stored_answers(
        client, session_factory, study, api_headers):  # noqa: ANN001
    """One study run once: the API report, then the dashboard page, the exports, the bundle."""
    report = client.get("/api/v1/experiments/ladders/psychophysics", headers=api_headers)
    assert report.status_code == 200, report.text
    rep = report.json()
    with session_factory() as session:
        finals = [r.levels[0] for r in session.scalars(
            select(Response).where(Response.kind == "adjust"))]
        runs = list(session.scalars(select(DetectionRun).order_by(DetectionRun.participant_id)))
        starts = list(session.scalars(select(Trial.start_position).where(
            Trial.design == "adjust")))
    assert len(finals) == 2 * N_PARTICIPANTS and len(set(starts)) > 1
    (adjust,) = rep["adjust"]
    assert adjust["n_trials"] == len(finals)
    assert adjust["mean_level"] == pytest.approx(np.mean(finals))
    assert sum(adjust["histogram"]) == len(finals)
    lo, hi = adjust["mean_level_ci"]
    assert lo < adjust["mean_level"] < hi
    # The observers stop 0.4 of the way back toward the start: the model sees the pull.
    names = [c["name"] for c in adjust["start_model"]["coefficients"]]
    assert "start_level" in names
    pull = next(c for c in adjust["start_model"]["coefficients"] if c["name"] == "start_level")
    assert 0.1 < pull["estimate"] < 0.7, pull
    assert pull["ci"][0] < 0.4 < pull["ci"][1], pull
    (detect,) = rep["detect"]
    assert detect["n_participants"] == N_PARTICIPANTS
    assert detect["n_trials"] == 12 * N_PARTICIPANTS
    assert [p["run"]["threshold_rad_p2p"] for p in detect["participants"]] == pytest.approx(
        [r.threshold_rad for r in runs])
    client.headers.update(api_headers)
    pooled = detect["pooled"]
    assert pooled["threshold_ci_rad_p2p"][0] <= pooled["threshold_rad_p2p"] \
        <= pooled["threshold_ci_rad_p2p"][1]
    # % of the reference range: the set's own ratio of pct to rad.
    assert pooled["threshold_pct_p2p"] > pooled["threshold_rad_p2p"]


    _page_and_exports(client, session_factory)


def _page_and_exports(client, session_factory) -> None:  # noqa: ANN001
    from tests.app.test_admin_support import login

    api_headers = dict(client.headers)

    assert login(client, "lead", "a-long-enough-password").status_code == 303
    page = client.get("/admin/experiments/ladders/psychophysics")
    assert page.status_code == 200
    assert 'class="histogram"' in page.text and 'class="psychometric"' in page.text
    assert "start_level" in page.text
    rows = client.get("/api/v1/experiments/ladders/adjustments?format=csv", headers=api_headers)
    assert rows.status_code == 200
    table = list(csv.DictReader(io.StringIO(rows.text)))
    assert len(table) == 2 * N_PARTICIPANTS and {"start_level", "final_level"} <= set(table[0])
    detections = client.get("/api/v1/experiments/ladders/detections", headers=api_headers)
    assert detections.status_code == 200 and len(detections.json()) == 12 * N_PARTICIPANTS
    bundle = client.get("/api/v1/experiments/ladders/bundle", headers=api_headers)
    with zipfile.ZipFile(io.BytesIO(bundle.content)) as zf:
        assert {"adjustments.csv", "detections.csv"} <= set(zf.namelist())
        package = zf.read("datapackage.json").decode()
        assert "adjustments.csv" in package and "detections.csv" in package
    with session_factory() as session:
        assert session.scalar(select(Participant).where(
            Participant.status != "completed")) is None


def test_study_simulate_runs_ladder_observers(settings, monkeypatch, capsys, tmp_path) -> None:  # noqa: ANN001
    import json

    from app.cli import main
    from app.pilot.psychophysics import LadderSpec, parse_ladder
    from tests.support.sets import build_set

    assert parse_ladder("mean=5,threshold=0.2") == LadderSpec(mean_level=5.0, threshold_rad=0.2)
    for bad, message in (("lapse=0.6", "lapse"), ("depth=1", "unknown key"),
                         ("start_pull=1", "start_pull")):
        with pytest.raises(ValueError, match=message):
            parse_ladder(bad)
    folder = build_set(settings.media_dir, n_levels=8, n_frames=4, tag="ladder-cmd")
    path = tmp_path / "study.toml"
    path.write_text(tomli_w.dumps({
        "slug": "ladder-pilot", "texts": {"consent": "Simulated."},
        "sets": [{"name": "ladder", "set": folder.name}],
        "blocks": [{"name": "a", "task": "adjust", "trials": ["ladder"]},
                   {"name": "d", "task": "detect", "trials": ["ladder"], "trials_per_run": 8}]}))
    monkeypatch.setenv("STRIDELAB_MEDIA_DIR", str(settings.media_dir))
    monkeypatch.setenv("STRIDELAB_VAR_DIR", str(settings.var_dir))
    assert main(["study", "simulate", str(path), "--participants", "4"]) == 2
    assert "ladder:" in capsys.readouterr().err
    assert main(["study", "simulate", str(path), "--participants", "6", "--runs", "3",
                 "--observer", "ladder:mean=4,between_sd=1,within_sd=0.5,threshold=0.3",
                 "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["export_check"]["matches"]
    (adjust,) = rep["adjust"]
    assert adjust["direct_runs"] == 2 and adjust["ci"][0] <= adjust["mean_level"]
    (detect,) = rep["detect"]
    assert detect["runs"] == 6 and detect["with_interval"] == 6
    assert main(["study", "simulate", str(path), "--participants", "6", "--observer",
                 "ladder:mean=4"]) == 0
    assert "adjust ladder: mean final level" in capsys.readouterr().out
