"""The method of adjustment and adaptive detection through the HTTP API: an `adjust` trial
starts at its stored start level, takes moves (each a response row, retried by id) and one final
level; a `detect` run's next trial is chosen on the server from the stored answers, the same on
every reload, and its threshold estimate is stored per participant."""

from __future__ import annotations

from datetime import timedelta

import numpy as np
import pytest
import tomli_w
from sqlalchemy import select

from app.auth import create_admin
from app.db import utcnow
from app.experiments.adaptive import QuestSpec, quest_state, staircase_state
from app.experiments.studies import open_study
from app.experiments.study_file import parse_study
from app.models import DetectionRun, Participant, Response, Stimulus, Trial, TrialStimulus
from tests.app.test_tasks import enroll


def _doc(set_id: str, block: dict) -> dict:
    return {
        "slug": "psychophysics",
        "title": "How much noise?",
        "texts": {"consent": "You will watch short videos.", "instructions": "Look closely."},
        "recruitment": {"target_participants": 30, "time_limit_min": 60},
        "sets": [{"name": "ladder", "set": set_id}],
        "blocks": [{"name": "main", "trials": ["ladder"], **block}],
    }


def _open(session_factory, set_id: str, block: dict) -> str:
    study = parse_study(tomli_w.dumps(_doc(set_id, block)))
    with session_factory() as session:
        admin = create_admin(session, "lead", "a-long-enough-password")
        experiment = open_study(session, admin, study, {"ladder": set_id})
        session.commit()
        return experiment.slug


def _participant(session, token: str) -> Participant:
    return session.scalar(select(Participant).where(Participant.token == token))


def test_an_adjust_trial_stores_its_start_every_move_and_the_final_level(
        client, session_factory, make_stimulus_set):
    set_id = make_stimulus_set(n_levels=6)
    slug = _open(session_factory, set_id, {"task": "adjust", "start": "random"})
    starts = set()
    for k in range(6):
        token = enroll(client, slug, f"adj{k}")
        state = client.get(f"/api/v1/participants/{token}").json()
        task = state["task"]
        assert task["name"] == "adjust" and task["answer"] == "adjust"
        assert [s["position"] for s in state["stimuli"]] == list(range(6))  # position = level
        assert len(task["switch"]) == 6 and task["confirm_after_s"] == 0.0
        starts.add(task["start_position"])
        with session_factory() as session:
            trial = session.scalar(select(Trial).where(
                Trial.participant_id == _participant(session, token).id))
            assert trial.start_position == task["start_position"]
    assert len(starts) > 1  # drawn per trial, not fixed

    api = f"/api/v1/participants/{token}"
    page = client.get(f"/p/{token}")
    assert page.status_code == 200 and 'id="adjust-slider"' in page.text
    moves = [(f"move-{i:04d}", p) for i, p in enumerate([3, 4, 5, 4])]
    for cid, p in moves:
        r = client.post(f"{api}/responses", json={"id": cid, "kind": "move", "positions": [p],
                                                   "trial_index": 0, "client_ts_ms": 1.0})
        assert r.status_code == 201, r.text
        assert r.json()["next_url"] == f"/p/{token}"  # a move leaves the trial open
    retry = client.post(f"{api}/responses", json={"id": moves[1][0], "kind": "move",
                                                   "positions": [4], "trial_index": 0})
    assert retry.status_code == 200
    clash = client.post(f"{api}/responses", json={"id": moves[1][0], "kind": "move",
                                                   "positions": [1], "trial_index": 0})
    assert clash.status_code == 409
    off = client.post(f"{api}/responses", json={"id": "move-off", "kind": "move",
                                                 "positions": [6], "trial_index": 0})
    assert off.status_code == 422 and "positions" in off.json()["detail"]
    wrong = client.post(f"{api}/responses", json={"id": "pick-0000", "kind": "pick",
                                                   "positions": [2], "trial_index": 0})
    assert wrong.status_code == 422 and "move or adjust" in wrong.json()["detail"]
    final = client.post(f"{api}/responses", json={"id": "final-0000", "kind": "adjust",
                                                   "positions": [4], "trial_index": 0})
    assert final.status_code == 201 and final.json()["next_url"].endswith("/done")
    assert client.post(f"{api}/responses", json={"id": "final-0000", "kind": "adjust",
                                                  "positions": [4]}).status_code == 200
    late = client.post(f"{api}/responses", json={"id": "move-late", "kind": "move",
                                                  "positions": [2], "trial_index": 0})
    assert late.status_code == 409
    with session_factory() as session:
        participant = _participant(session, token)
        assert participant.status == "completed"
        rows = list(session.scalars(select(Response).where(
            Response.participant_id == participant.id).order_by(Response.id)))
        assert [(r.kind, r.item, r.levels) for r in rows] == [
            ("move", 1, [3]), ("move", 2, [4]), ("move", 3, [5]), ("move", 4, [4]),
            ("adjust", 0, [4])]


def test_confirm_after_s_refuses_an_early_final_level(client, session_factory,
                                                      make_stimulus_set):
    set_id = make_stimulus_set(n_levels=4)
    slug = _open(session_factory, set_id, {"task": "adjust", "start": "high",
                                           "confirm_after_s": 30})
    token = enroll(client, slug, "early")
    api = f"/api/v1/participants/{token}"
    state = client.get(api).json()
    assert state["task"]["start_position"] == 3 and state["task"]["confirm_after_s"] == 30
    body = {"id": "final-early", "kind": "adjust", "positions": [1], "trial_index": 0}
    early = client.post(f"{api}/responses", json=body)
    assert early.status_code == 422 and "confirm_after_s" in early.json()["detail"]
    with session_factory() as session:
        participant = _participant(session, token)
        participant.assigned_at = utcnow() - timedelta(seconds=31)
        session.commit()
    assert client.post(f"{api}/responses", json=body).status_code == 201


@pytest.mark.parametrize("method", ["quest_plus", "staircase"])
def test_a_detect_run_picks_each_level_from_the_stored_answers(
        client, session_factory, make_stimulus_set, method):
    n_levels, n_trials = 8, 12
    set_id = make_stimulus_set(n_levels=n_levels)
    block = {"task": "detect", "method": method, "trials_per_run": n_trials, "lapse": 0.02}
    if method == "staircase":
        block["rule"] = "2down1up"
    slug = _open(session_factory, set_id, block)
    token = enroll(client, slug, f"det-{method}")
    api = f"/api/v1/participants/{token}"
    page = client.get(f"/p/{token}")
    assert "has noise added" in page.text
    with session_factory() as session:
        levels = list(session.scalars(select(Stimulus).where(
            Stimulus.set_id == set_id, Stimulus.is_catch.is_(False)).order_by(Stimulus.level)))
        ladder = [s.amplitude_rad_p2p for s in levels[1:]]
    rng = np.random.default_rng(4)
    history: list[tuple[int, bool]] = []
    for index in range(n_trials):
        state = client.get(api).json()
        assert state["trial_index"] == index and state["trial_count"] == n_trials
        assert state["task"] == {**state["task"], "name": "detect", "answer": "pick"}
        assert client.get(api).json()["stimuli"] == state["stimuli"]  # a reload: the same
        with session_factory() as session:
            trial = session.scalar(select(Trial).where(
                Trial.participant_id == _participant(session, token).id, Trial.index == index))
            shown = list(session.scalars(
                select(Stimulus.level).join(TrialStimulus, TrialStimulus.stimulus_id == Stimulus.id)
                .where(TrialStimulus.trial_id == trial.id).order_by(TrialStimulus.position)))
        assert sorted(shown)[0] == 0 and len(shown) == 2
        level = max(shown)
        # The level is the method's choice after the answers so far.
        if method == "quest_plus":
            want = quest_state(QuestSpec(tuple(ladder), lapse=0.02), history).next_index
        else:
            want = staircase_state("2down1up", ladder, history).next_index
        assert level == want + 1, (index, level, want)
        correct = bool(rng.random() < 0.75)
        noisy = shown.index(level)
        pick = noisy if correct else 1 - noisy
        r = client.post(f"{api}/responses", json={"id": f"det-{index:04d}", "kind": "pick",
                                                   "positions": [pick], "trial_index": index})
        assert r.status_code == 201, r.text
        history.append((level - 1, correct))
    with session_factory() as session:
        participant = _participant(session, token)
        assert participant.status == "completed"
        run = session.scalars(select(DetectionRun).where(
            DetectionRun.participant_id == participant.id)).one()
        assert run.trials == n_trials and run.method == method
        if method == "quest_plus":
            replay = quest_state(QuestSpec(tuple(ladder), lapse=0.02), history)
            assert run.threshold_rad == pytest.approx(replay.threshold_rad)
            assert (run.ci_low_rad, run.ci_high_rad) == pytest.approx(replay.threshold_ci_rad)
            assert run.ci_low_rad <= run.threshold_rad <= run.ci_high_rad
        else:
            assert run.threshold_rad == staircase_state("2down1up", ladder,
                                                        history).threshold_rad


def test_detect_and_adjust_refuse_sets_too_small_and_stray_keys(session_factory,
                                                                make_stimulus_set):
    from app.experiments.schemas import ExperimentServiceError
    from app.experiments.study_file import StudyFileError

    with pytest.raises(StudyFileError, match="rule"):
        parse_study(tomli_w.dumps(_doc("0" * 16, {"task": "detect", "rule": "3down1up"})))
    with pytest.raises(StudyFileError, match="start"):
        parse_study(tomli_w.dumps(_doc("0" * 16, {"task": "detect", "start": "low"})))
    small = make_stimulus_set(n_levels=3)
    with pytest.raises(ExperimentServiceError, match="at least 4 levels"):
        _open(session_factory, small, {"task": "detect"})
