"""Comparison and rating tasks through the HTTP API: an `ab` block of every pair, an `abc` block
of ranks, a `rate` block of two videos per screen; each trial's state says what it asks, its
answer is stored as response rows (retry 200, another answer 409, a misfit 422), a pick_one
endpoint refuses a task trial and the other way round, and the last answer completes."""

from __future__ import annotations

from collections import Counter
from itertools import combinations

import pytest
import tomli_w
from sqlalchemy import select

from app.auth import create_admin
from app.experiments.studies import open_study
from app.experiments.study_file import StudyFileError, parse_study
from app.models import Participant, Response, Trial
from tests.app.test_participation_support import consent_form, token_of


def _study(set_ids: list[str], **changes) -> dict:
    doc = {
        "slug": "tasks",
        "title": "Which runner looks more natural?",
        "texts": {"consent": "You will watch short videos.", "instructions": "Compare them."},
        "recruitment": {"target_participants": 40, "time_limit_min": 60},
        "sets": [{"name": "a", "set": set_ids[0]}, {"name": "b", "set": set_ids[1]}],
        "blocks": [
            {"name": "pairs", "task": "ab", "trials": ["a"], "schedule": "all_pairs"},
            {"name": "ranks", "task": "abc", "trials": ["b"], "rank": True,
             "schedule": "balanced_incomplete", "pairs_per_participant": 2},
            {"name": "ratings", "task": "rate", "trials": ["a"], "per_screen": 2,
             "scale_points": 5, "labels": ["unnatural", "natural"]},
        ],
    }
    doc.update(changes)
    return doc


def open_task_study(session_factory, set_ids: list[str], **changes) -> str:
    study = parse_study(tomli_w.dumps(_study(set_ids, **changes)))
    with session_factory() as session:
        admin = create_admin(session, "lead", "a-long-enough-password")
        experiment = open_study(session, admin, study, {"a": set_ids[0], "b": set_ids[1]})
        session.commit()
        return experiment.slug


def enroll(client, slug: str, pid: str) -> str:
    client.cookies.clear()
    assert client.get(f"/e/{slug}", params={"PROLIFIC_PID": pid}).status_code == 200
    response = client.post(f"/e/{slug}", data=consent_form(PROLIFIC_PID=pid),
                           follow_redirects=False)
    assert response.status_code == 303, response.text
    return token_of(response.headers["location"])


def test_each_task_runs_through_the_api(client, session_factory, make_stimulus_set, settings):
    from app.experiments.study_plan import format_plan, plan_study

    set_ids = [make_stimulus_set(n_levels=4) for _ in range(2)]
    slug = open_task_study(session_factory, set_ids)
    token = enroll(client, slug, "p1")
    api = f"/api/v1/participants/{token}"
    state = client.get(api).json()
    # 6 pairs of 4 levels, 2 triples, 2 rating screens of 2; `study check`'s plan says so.
    assert state["trial_count"] == 10
    plan = plan_study(parse_study(tomli_w.dumps(_study(set_ids))), settings.media_dir)
    assert plan.trials_per_participant == (10, 0)
    assert "a 6 pairs" in format_plan(plan) and "b 2 triples" in format_plan(plan)
    seen = Counter()
    for index in range(10):
        state = client.get(api).json()
        assert state["trial_index"] == index
        task = state["task"]
        positions = [s["position"] for s in state["stimuli"]]
        seen[task["name"]] += 1
        page = client.get(f"/p/{token}")
        assert page.status_code == 200 and 'id="play-together"' in page.text
        # The wrong endpoint for the trial's kind says which one to use.
        wrong = client.post(f"{api}/choice", json={"id": f"choice-{index:04d}", "position": 0})
        assert wrong.status_code == 422 and "/responses" in wrong.json()["detail"]
        if task["name"] == "ab":
            assert len(positions) == 2 and task["answer"] == "pick"
            assert "more natural" in page.text
            body = {"id": f"answer-{index:04d}", "kind": "pick", "positions": [positions[1]],
                    "trial_index": index}
            bad = {**body, "kind": "rank", "positions": positions}
        elif task["name"] == "abc":
            assert len(positions) == 3 and task["answer"] == "rank"
            assert 'class="rank"' in page.text
            body = {"id": f"answer-{index:04d}", "kind": "rank", "positions": positions[::-1],
                    "trial_index": index}
            bad = {**body, "positions": positions[:2]}  # a ranking leaves none out
        else:
            assert len(positions) == 2 and task["answer"] == "rating"
            assert task["scale_points"] == 5 and task["labels"] == ["unnatural", "natural"]
            assert page.text.count('class="rating-input"') == 10
            body = {"id": f"answer-{index:04d}", "kind": "rating", "positions": positions,
                    "trial_index": index,
                    "values": [5, 2]}
            bad = {**body, "values": [6, 2]}  # off the 5-point scale
        refused = client.post(f"{api}/responses", json=bad)
        assert refused.status_code == 422, refused.text
        stored = client.post(f"{api}/responses", json=body)
        assert stored.status_code == 201, stored.text
        assert stored.json()["trial_index"] == index
        assert client.post(f"{api}/responses", json=body).status_code == 200  # a retry
        other = {**body, "id": f"other-{index:04d}"}
        assert client.post(f"{api}/responses", json=other).status_code == 409
    assert seen == {"ab": 6, "abc": 2, "rate": 2}
    assert client.get(f"/p/{token}", follow_redirects=False).status_code == 303
    with session_factory() as session:
        participant = session.scalar(select(Participant).where(Participant.token == token))
        assert participant.status == "completed"
        rows = list(session.scalars(select(Response).where(
            Response.participant_id == participant.id)))
        assert Counter(r.kind for r in rows) == {"pick": 6, "rank": 2, "rating": 4}
        trials = list(session.scalars(select(Trial).where(
            Trial.participant_id == participant.id).order_by(Trial.index)))
        assert all(t.answered_at is not None for t in trials)
        pairs = [t for t in trials if t.design == "ab"]
        shown = [tuple(sorted(r.levels)) for r in rows if r.kind == "pick"]
        assert len(pairs) == 6 and len(shown) == 6
        # Every pair of the 4 levels once: the picks' levels are the pairs' winners.
        ratings = sorted(r.levels[0] for r in rows if r.kind == "rating")
        assert ratings == [0, 1, 2, 3]
        assert all(r.levels == [r.levels[0]] for r in rows if r.kind == "rating")


def test_every_pair_once_and_sides_alternate(client, session_factory, make_stimulus_set):
    set_ids = [make_stimulus_set(n_levels=4) for _ in range(2)]
    slug = open_task_study(session_factory, set_ids, blocks=[
        {"name": "pairs", "task": "ab", "trials": ["a"], "schedule": "all_pairs"}])
    tokens = [enroll(client, slug, f"p{i}") for i in range(2)]
    shown: list[list[tuple[int, int]]] = []
    with session_factory() as session:
        for token in tokens:
            participant = session.scalar(select(Participant).where(Participant.token == token))
            trials = list(session.scalars(select(Trial).where(
                Trial.participant_id == participant.id).order_by(Trial.index)))
            mine = []
            for trial in trials:
                from app.participation.trials import trial_view
                view = trial_view(session, participant, trial.index)
                mine.append(tuple(o.level for o in view.offered))
            shown.append(mine)
    for mine in shown:
        assert sorted(tuple(sorted(p)) for p in mine) == list(combinations(range(4), 2))
    # Two consecutive participants see each pair in both orders.
    first = {tuple(sorted(p)): p for p in shown[0]}
    assert all(first[tuple(sorted(p))] == p[::-1] for p in shown[1])


@pytest.mark.parametrize(("block", "message"), [
    ({"task": "ab", "rank": True}, "blocks[0].rank"),
    ({"task": "pick_one", "schedule": "all_pairs"}, "blocks[0].schedule"),
    ({"task": "ab", "schedule": "balanced_incomplete"}, "blocks[0].pairs_per_participant"),
    ({"task": "ab", "pairs_per_participant": 3}, "blocks[0].pairs_per_participant"),
    ({"task": "rate", "scale_points": 5, "labels": ["a", "b", "c"]}, "blocks[0].labels"),
    ({"task": "rate", "scale_points": 12}, "blocks[0].scale_points"),
    ({"task": "abc", "between": True}, "blocks[0].between"),
    ({"task": "sort"}, "blocks[0].task"),
])
def test_task_keys_are_checked(block, message):
    doc = _study(["0" * 16, "1" * 16], blocks=[{"name": "x", "trials": ["a"], **block}])
    with pytest.raises(StudyFileError) as caught:
        parse_study(tomli_w.dumps(doc))
    assert any(p.startswith(message) for p in caught.value.problems), caught.value.problems


def test_answers_reach_the_scales_the_page_and_the_exports(
        client, session_factory, make_stimulus_set) -> None:  # noqa: ANN001
    import csv
    import io
    import zipfile

    from app import auth
    from app.models import AdminUser
    from app.participation.assignment import seeded_tokens
    from app.pilot.direct import participant_rng
    from app.pilot.http_flow import run_participant
    from app.pilot.latent import LatentSpec, draw_latent
    from app.pilot.service import levels_lookup
    from tests.app.test_admin_support import login

    set_ids = [make_stimulus_set(n_levels=4) for _ in range(2)]
    slug = open_task_study(session_factory, set_ids, blocks=[
        {"name": "pairs", "task": "ab", "trials": ["a"]},
        {"name": "ranks", "task": "abc", "trials": ["b"], "rank": True},
        {"name": "picks", "task": "abc", "trials": ["b"]},
        {"name": "ratings", "task": "rate", "trials": ["a"], "per_screen": 2},
        {"name": "one", "trials": ["a"]},
    ])
    spec = LatentSpec(mean=1.0, between_sd=0.5, width=1.5)
    levels_of = levels_lookup(session_factory)
    with seeded_tokens(5):  # the shown orders, drawn from the tokens, repeat every run
        for i in range(6):
            client.cookies.clear()
            rng = participant_rng(5, 0, i)
            run_participant(client, slug, f"obs{i}", draw_latent(spec, rng), rng, levels_of)
    with session_factory() as session:
        _row, token = auth.create_api_token(session, session.scalar(select(AdminUser)), "t")
        session.commit()
    headers = {"Authorization": f"Bearer {token}"}
    scales = client.get(f"/api/v1/experiments/{slug}/scales", params={"resamples": 200},
                        headers=headers)
    assert scales.status_code == 200, scales.text
    by_set = {s["set"]: s for s in scales.json()["sets"]}
    designs_a = {sc["design"] for sc in by_set["a"]["scales"]}
    designs_b = {sc["design"] for sc in by_set["b"]["scales"]}
    assert designs_a == {"ab", "pick_one"} and designs_b == {"abc_rank", "abc_pick"}
    for sc in by_set["a"]["scales"] + by_set["b"]["scales"]:
        assert "error" not in sc, sc
        assert sc["n_participants"] == 6 and len(sc["scores"]) == 4
        assert sc["best_level_ci"][0] <= sc["best_level"] <= sc["best_level_ci"][1]
    ratings = by_set["a"]["ratings"]
    assert ratings["n_ratings"] == 6 * 4 and "error" not in ratings["model"], ratings["model"]
    assert [p["n"] for p in ratings["per_level"]] == [6, 6, 6, 6]
    assert by_set["a"]["agreement"][0]["a"] in ("ab", "pick_one")
    # The responses export: one row per pick, ranking and rating, with what was offered.
    export = client.get(f"/api/v1/experiments/{slug}/responses", params={"format": "csv"},
                        headers=headers)
    assert export.status_code == 200
    rows = list(csv.DictReader(io.StringIO(export.text)))
    assert Counter(r["kind"] for r in rows) == {"pick": 6 * (6 + 4), "rank": 6 * 4, "rating": 24}
    assert all(r["levels"].split()[0] in r["offered_levels"].split() for r in rows)
    bundle = client.get(f"/api/v1/experiments/{slug}/bundle", headers=headers)
    with zipfile.ZipFile(io.BytesIO(bundle.content)) as zf:
        assert zf.read("responses.csv").decode() == export.text
        trials = list(csv.DictReader(io.StringIO(zf.read("trials.csv").decode())))
    assert all(t["answer"] for t in trials)
    assert {t["task"] for t in trials} == {"ab", "abc", "rate", "pick_one"}
    # The dashboard's page shows every scale.
    assert login(client, "lead", "a-long-enough-password").status_code == 303
    page = client.get(f"/admin/experiments/{slug}/scales")
    assert page.status_code == 200, page.text
    for sc in by_set["a"]["scales"]:
        assert f"{sc['best_level']:.2f}" in page.text
    assert page.text.count('class="scale"') == 4 and 'class="histogram"' in page.text


def test_a_trial_whose_videos_drifted_apart_is_flagged_and_left_out(
        client, session_factory, make_stimulus_set) -> None:  # noqa: ANN001
    from app.analysis.responses import response_rows
    from app.analysis.task_scales import collect
    from app.analysis.trials import trial_rows
    from app.experiments import get_experiment

    set_ids = [make_stimulus_set(n_levels=3) for _ in range(2)]
    slug = open_task_study(session_factory, set_ids,
                           blocks=[{"name": "pairs", "task": "ab", "trials": ["a"]}],
                           exclusions={"max_sync_drift_s": 0.1})
    token = enroll(client, slug, "drift")
    api = f"/api/v1/participants/{token}"
    picked: list[list[int]] = []
    for index in range(3):
        state = client.get(api).json()
        drift = 0.25 if index == 1 else 0.01
        events = {"trial_index": index, "events": [
            {"id": f"sync-{index:04d}a", "type": "sync",
             "details": {"drift_s": drift, "start_drift_s": 0.0, "loop": 0}},
            {"id": f"sync-{index:04d}b", "type": "sync",
             "details": {"drift_s": drift / 2, "start_drift_s": 0.0, "loop": 1}}]}
        assert client.post(f"{api}/events", json=events).status_code == 200
        body = {"id": f"answer-{index:04d}", "kind": "pick", "trial_index": index,
                "positions": [state["stimuli"][0]["position"]]}
        assert client.post(f"{api}/responses", json=body).status_code == 201
        picked.append(body["positions"])
    # A retry that names no trial is known by its id, though its trial is long past.
    first = client.get(api).json()
    retry = {"id": "answer-0000", "kind": "pick", "positions": picked[0]}
    again = client.post(f"{api}/responses", json=retry)
    assert first["status"] == "completed" and again.status_code == 200, again.text
    assert again.json()["trial_index"] == 0
    other = {**retry, "positions": [1 - picked[0][0]]}
    assert client.post(f"{api}/responses", json=other).status_code == 409
    with session_factory() as session:
        experiment = get_experiment(session, slug)
        responses = list(response_rows(session, experiment))
        trials = list(trial_rows(session, experiment))
    assert [r["sync_drift_s"] for r in responses] == [0.01, 0.25, 0.01]
    assert [r["drift_flagged"] for r in responses] == [False, True, False]
    assert [t["drift_flagged"] for t in trials] == [False, True, False]
    answers, _ratings = collect(responses, trials)
    assert len(answers["a"]["ab"]["P0001"]) == 2  # the drifted trial is left out
