"""The participant flow over HTTP: consent, enrolment, the choice page, events, the choice, the
done page, resuming and every refusal."""

from __future__ import annotations

from datetime import timedelta

import pytest
from sqlalchemy import func, select

from app.config import Settings
from app.db import utcnow
from app.models import (
    Choice,
    Experiment,
    ExperimentVersion,
    Participant,
    Stimulus,
    Trial,
    TrialStimulus,
    ViewEvent,
)
from app.participation import assignment
from app.participation.errors import StudyFullError
from app.participation.router import BROWSER_COOKIE
from tests.app.test_participation_support import consent_form, make_experiment, token_of

PID = "5f3a9b2c1d4e6f7a8b9c0d1e"


def _enroll(client, slug: str, **params: str) -> str:  # noqa: ANN001
    response = client.post(f"/e/{slug}", data=consent_form(**params), follow_redirects=False)
    assert response.status_code == 303, response.text
    return token_of(response.headers["location"])


def _event(eid: str, type_: str = "play", position: int | None = 0, **kw: object) -> dict:
    return {"id": eid, "type": type_, "position": position, "client_ts_ms": 1.7e12, **kw}


def test_consent_page_shows_text_version_and_keeps_panel_ids(
    client, make_stimulus_set, session_factory
) -> None:  # noqa: ANN001, E501
    made = make_experiment(session_factory, [make_stimulus_set()])
    response = client.get(
        f"/e/{made.slug}",
        params={"PROLIFIC_PID": PID, "STUDY_ID": "study1", "SESSION_ID": "sess1"},
    )
    assert response.status_code == 200
    html = response.text
    assert "<p>You will watch short videos.</p><p>You may stop at any time.</p>" in html
    assert "Consent text version 1" in html
    for value in (PID, "study1", "sess1"):
        assert f'value="{value}"' in html
    assert "<script>" not in html and "style=" not in html  # the CSP forbids inline code
    assert BROWSER_COOKIE in response.cookies
    assert "httponly" in response.headers["set-cookie"].lower()


def test_enrolment_stores_consent_panel_ids_and_an_increasing_trial(
    client,
    make_stimulus_set,
    session_factory,  # noqa: ANN001
) -> None:
    set_id = make_stimulus_set(n_levels=4)
    made = make_experiment(session_factory, [set_id])
    client.get(f"/e/{made.slug}")  # the browser cookie
    token = _enroll(client, made.slug, PROLIFIC_PID=PID, STUDY_ID="study1", SESSION_ID="sess1")
    assert len(token) >= 32  # token_urlsafe(32): 256 bits
    with session_factory() as session:
        p = session.scalar(select(Participant).where(Participant.token == token))
        assert p is not None
        assert (p.prolific_pid, p.study_id, p.session_id) == (PID, "study1", "sess1")
        assert p.consent_version == 1 and p.experiment_version == 1
        assert p.status == "assigned" and p.condition_id == made.condition_ids[0]
        assert p.browser_key == client.cookies.get(BROWSER_COOKIE)
        assert p.user_agent
        rows = session.execute(
            select(TrialStimulus.position, TrialStimulus.label, Stimulus.level)
            .join(Trial, Trial.id == TrialStimulus.trial_id)
            .join(Stimulus, Stimulus.id == TrialStimulus.stimulus_id)
            .where(Trial.participant_id == p.id)
            .order_by(TrialStimulus.position)
        ).all()
    assert [tuple(r) for r in rows] == [(k, str(k), k) for k in range(4)]

    page = client.get(f"/p/{token}")
    assert page.status_code == 200
    assert page.text.count('class="video-card"') == 4
    assert 'controlslist="nodownload noplaybackrate nofullscreen"' in page.text
    assert "muted playsinline" in page.text
    assert 'width="480" height="360"' in page.text  # the experiment's display size
    assert "Pick the most natural run." in page.text
    assert "level-0" not in page.text  # file names would reveal the noise level
    assert "<script>" not in page.text and "style=" not in page.text
    # Back after an answer must fetch the page again, not show the answered trial.
    assert page.headers["cache-control"] == "no-store"
    assert client.get(f"/e/{made.slug}").headers["cache-control"] == "no-store"


def test_labels_from_one_and_shuffled_orders(client, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    set_id = make_stimulus_set(n_levels=5)
    made = make_experiment(session_factory, [set_id], display_order="shuffled", label_base=1)
    orders = []
    for k in range(4):
        client.cookies.clear()
        token = _enroll(client, made.slug, PROLIFIC_PID=f"pid{k}")
        state = client.get(f"/api/v1/participants/{token}").json()
        assert [s["label"] for s in state["stimuli"]] == ["1", "2", "3", "4", "5"]
        with session_factory() as session:
            levels = session.scalars(
                select(Stimulus.level)
                .join(TrialStimulus, TrialStimulus.stimulus_id == Stimulus.id)
                .join(Trial, Trial.id == TrialStimulus.trial_id)
                .join(Participant, Participant.id == Trial.participant_id)
                .where(Participant.token == token)
                .order_by(TrialStimulus.position)
            ).all()
        assert sorted(levels) == [0, 1, 2, 3, 4]
        assert levels == assignment.shown_order(5, "shuffled", token)  # reproducible from the token
        # A reload shows the same order.
        assert client.get(f"/api/v1/participants/{token}").json() == state
        orders.append(tuple(levels))
    assert len(set(orders)) > 1


def test_consent_refusals(client, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    made = make_experiment(session_factory, [make_stimulus_set()])
    no_agree = client.post(f"/e/{made.slug}", data={"consent_version": "1"})
    assert no_agree.status_code == 422
    assert "tick the box" in no_agree.text
    bad_pid = client.get(f"/e/{made.slug}", params={"PROLIFIC_PID": "<script>"})
    assert bad_pid.status_code == 422 and "PROLIFIC_PID" in bad_pid.text
    long_pid = client.post(f"/e/{made.slug}", data=consent_form(pid="x" * 65))
    assert long_pid.status_code == 422 and "pid" in long_pid.text
    missing_version = client.post(f"/e/{made.slug}", data={"agree": "yes"})
    assert missing_version.status_code == 422
    bad_version = client.post(f"/e/{made.slug}", data={"consent_version": "x", "agree": "yes"})
    assert bad_version.status_code == 422
    assert client.get("/e/no-such-study").status_code == 404
    with session_factory() as session:
        assert session.scalar(select(func.count(Participant.id))) == 0


def test_draft_closed_and_changed_consent(client, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    set_id = make_stimulus_set()
    draft = make_experiment(session_factory, [set_id], slug="draft", status="draft")
    closed = make_experiment(session_factory, [set_id], slug="closed", status="closed")
    live = make_experiment(session_factory, [set_id], slug="live")
    assert client.get(f"/e/{draft.slug}").status_code == 404
    assert client.post(f"/e/{draft.slug}", data=consent_form()).status_code == 404
    response = client.get(f"/e/{closed.slug}")
    assert response.status_code == 410 and "closed" in response.text
    # The researcher opens version 2 with a new consent text while a participant reads version 1.
    with session_factory() as session:
        experiment = session.get_one(Experiment, live.experiment_id)
        experiment.current_version = 2
        session.add(
            ExperimentVersion(
                experiment_id=experiment.id,
                version=2,
                consent_text="New consent v2.",
                instructions_text="New instructions v2.",
                snapshot={},
            )
        )
        session.commit()
    stale = client.post(f"/e/{live.slug}", data=consent_form(version=1), follow_redirects=False)
    assert stale.status_code == 409 and "changed" in stale.text
    page = client.get(f"/e/{live.slug}")
    assert "New consent v2." in page.text and "Consent text version 2" in page.text
    token = _enroll(client, live.slug, version="2")
    with session_factory() as session:
        p = session.scalar(select(Participant).where(Participant.token == token))
        assert p is not None and p.consent_version == 2
    assert "New instructions v2." in client.get(f"/p/{token}").text


def test_events_are_stored_once_and_validated(client, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    made = make_experiment(session_factory, [make_stimulus_set(n_levels=3)])
    token = _enroll(client, made.slug, PROLIFIC_PID=PID)
    url = f"/api/v1/participants/{token}/events"
    batch = {
        "events": [
            _event(
                "evt-00000001",
                "play",
                1,
                media_time_s=0.0,
                details={"displayed_w": 64, "dropped_frames": 0, "total_frames": 0},
            ),
            _event(
                "evt-00000002",
                "pause",
                1,
                media_time_s=0.4,
                details={"dropped_frames": 1, "total_frames": 12},
            ),
            _event("evt-00000003", "visibilitychange", None, details={"state": "hidden"}),
        ],
        "client": {"user_agent": "test-agent", "dpr": 2.0, "window_w": 390},
    }
    first = client.post(url, json=batch)
    assert first.status_code == 200, first.text
    assert first.json() == {"received": 3, "stored": 3, "duplicates": 0}
    again = client.post(url, json=batch)  # a retry: nothing stored twice
    assert again.json() == {"received": 3, "stored": 0, "duplicates": 3}
    mixed = {
        "events": [
            batch["events"][0],
            _event("evt-00000004", "ended", 1, media_time_s=0.5),
            _event("evt-00000004", "ended", 1, media_time_s=0.5),
        ]
    }
    assert client.post(url, json=mixed).json() == {"received": 3, "stored": 1, "duplicates": 2}
    with session_factory() as session:
        p = session.scalar(select(Participant).where(Participant.token == token))
        assert p is not None
        events = session.scalars(
            select(ViewEvent).where(ViewEvent.participant_id == p.id).order_by(ViewEvent.id)
        ).all()
        assert [e.type for e in events] == ["play", "pause", "visibilitychange", "ended"]
        level_of_position_1 = session.scalar(
            select(Stimulus.level)
            .join(TrialStimulus, TrialStimulus.stimulus_id == Stimulus.id)
            .join(Trial, Trial.id == TrialStimulus.trial_id)
            .where(Trial.participant_id == p.id, TrialStimulus.position == 1)
        )
        shown = session.get_one(Stimulus, events[0].stimulus_id)
        assert shown.level == level_of_position_1
        assert events[1].media_time_s == pytest.approx(0.4)
        assert events[1].details["total_frames"] == 12
        assert events[2].stimulus_id is None and events[2].details["state"] == "hidden"
        assert all(e.server_ts is not None and e.client_ts_ms == 1.7e12 for e in events)
        assert p.client_info["user_agent"] == "test-agent"

    bad = [
        {"events": []},
        {"events": [_event("short", "play")]},
        {"events": [_event("evt-00000009", "explode")]},
        {"events": [_event("evt-00000009", "play", 3)]},  # only positions 0..2 exist
        {"events": [_event("evt-00000009", "play", -1)]},
        {"events": [_event("evt-00000009", "play", media_time_s=-1)]},
        {"events": [_event("evt-00000009", "play", details={"nested": {"a": 1}})]},
        {"events": [_event("evt-00000009", "play", details={"big": "x" * 3000})]},
        {"events": [_event("evt-00000009", "play", extra=1)]},
        {"events": [_event(f"evt-{k:08d}", "play") for k in range(201)]},
    ]
    for body in bad:
        response = client.post(url, json=body)
        assert response.status_code == 422, (body, response.text)
        assert response.json()["detail"]
    assert (
        client.post(
            url, content=b"not json", headers={"content-type": "application/json"}
        ).status_code
        == 422
    )  # noqa: E501
    unknown = client.post("/api/v1/participants/" + "x" * 43 + "/events", json=batch)
    assert unknown.status_code == 404 and unknown.json()["detail"] == "unknown participant token"


def test_choice_once_then_409_and_done_page(client, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    made = make_experiment(session_factory, [make_stimulus_set(n_levels=3)], label_base=1)
    token = _enroll(client, made.slug, PROLIFIC_PID=PID)
    done = client.get(f"/p/{token}/done", follow_redirects=False)
    assert done.status_code == 303 and done.headers["location"] == f"/p/{token}"  # not yet
    url = f"/api/v1/participants/{token}/choice"
    body = {"id": "choice-0001", "position": 2, "comment": "  looks alive ", "client_ts_ms": 5.0}
    first = client.post(url, json=body)
    assert first.status_code == 201, first.text
    assert first.json() == {
        "stored": True,
        "position": 2,
        "label": "3",
        "done_url": f"/p/{token}/done",
        "trial_index": 0,
        "next_url": f"/p/{token}/done",
    }
    retry = client.post(url, json=body)
    assert retry.status_code == 200 and retry.json()["position"] == 2
    second = client.post(url, json={"id": "choice-0002", "position": 0})
    assert second.status_code == 409 and "first choice stands" in second.json()["detail"]
    same_id_other_position = client.post(url, json={"id": "choice-0001", "position": 1})
    assert same_id_other_position.status_code == 409
    with session_factory() as session:
        choices = session.scalars(select(Choice)).all()
        assert len(choices) == 1
        c = choices[0]
        assert (c.position, c.shown_label, c.level, c.comment) == (2, "3", 2, "looks alive")
        assert c.client_choice_id == "choice-0001" and c.client_ts_ms == 5.0
        p = session.get_one(Participant, c.participant_id)
        assert p.status == "completed" and p.completed_at is not None
    page = client.get(f"/p/{token}", follow_redirects=False)
    assert page.status_code == 303 and page.headers["location"] == f"/p/{token}/done"
    done = client.get(f"/p/{token}/done")
    assert done.status_code == 200 and "C0DE42" in done.text
    assert "data-redirect-url" not in done.text


def test_choice_validation(client, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    made = make_experiment(session_factory, [make_stimulus_set(n_levels=3)])
    token = _enroll(client, made.slug)
    url = f"/api/v1/participants/{token}/choice"
    for body in (
        {"id": "choice-0001", "position": 3},
        {"id": "choice-0001", "position": -1},
        {"id": "bad id!", "position": 0},
        {"position": 0},
        {"id": "choice-0001", "position": 0, "comment": "x" * 5001},
    ):
        response = client.post(url, json=body)
        assert response.status_code == 422, body
    assert (
        client.post(
            "/api/v1/participants/short/choice", json={"id": "choice-0001", "position": 0}
        ).status_code
        == 404
    )  # noqa: E501
    with session_factory() as session:
        assert session.scalar(select(func.count(Choice.id))) == 0


def test_redirect_only_after_the_choice(client, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    made = make_experiment(
        session_factory,
        [make_stimulus_set()],
        redirect_url="https://app.prolific.com/submissions/complete?cc=C0DE42",
    )
    token = _enroll(client, made.slug, PROLIFIC_PID=PID)
    assert "prolific.com" not in client.get(f"/p/{token}").text
    client.post(f"/api/v1/participants/{token}/choice", json={"id": "choice-0001", "position": 0})
    done = client.get(f"/p/{token}/done").text
    assert 'data-redirect-url="https://app.prolific.com/submissions/complete?cc=C0DE42"' in done


def test_unsafe_redirect_url_is_never_used(client, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    made = make_experiment(
        session_factory, [make_stimulus_set()], redirect_url="javascript:alert(1)"
    )
    token = _enroll(client, made.slug)
    client.post(f"/api/v1/participants/{token}/choice", json={"id": "choice-0001", "position": 0})
    assert "javascript:" not in client.get(f"/p/{token}/done").text


def test_resume_and_no_repeat_participation(client, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    made = make_experiment(session_factory, [make_stimulus_set()])
    token = _enroll(client, made.slug, PROLIFIC_PID=PID, SESSION_ID="attempt-1")
    # The same browser coming back resumes, with or without the panel id.
    for params in ({"PROLIFIC_PID": PID}, {}):
        again = client.get(f"/e/{made.slug}", params=params, follow_redirects=False)
        assert again.status_code == 303 and again.headers["location"] == f"/p/{token}"
    assert (
        token_of(
            client.post(f"/e/{made.slug}", data=consent_form(), follow_redirects=False).headers[
                "location"
            ]
        )
        == token
    )
    # Another browser that knows only the PID (in any case) cannot take the session over ...
    for pid in (PID, PID.upper(), PID.lower()):
        client.cookies.clear()
        taker = client.get(f"/e/{made.slug}", params={"PROLIFIC_PID": pid},
                           follow_redirects=False)  # fmt: skip
        assert taker.status_code == 409 and "in progress in another browser" in taker.text
        assert token not in taker.text
        client.cookies.clear()
        posted = client.post(f"/e/{made.slug}", data=consent_form(PROLIFIC_PID=pid),
                             follow_redirects=False)  # fmt: skip
        assert posted.status_code == 409 and token not in posted.text
    client.cookies.clear()
    wrong_session = client.get(f"/e/{made.slug}", params={"PROLIFIC_PID": PID,
                                                           "SESSION_ID": "attempt-2"})  # fmt: skip
    assert wrong_session.status_code == 409
    # ... but the same person resuming from Prolific (the same SESSION_ID) does.
    client.cookies.clear()
    other_browser = client.get(
        f"/e/{made.slug}", params={"PROLIFIC_PID": PID.upper(), "SESSION_ID": "attempt-1"},
        follow_redirects=False,
    )
    assert other_browser.headers["location"] == f"/p/{token}"
    # Another person on the first browser is refused while that session is open.
    with session_factory() as session:
        p = session.scalar(select(Participant).where(Participant.token == token))
        assert p is not None and p.browser_key
        first_browser = {"cookie": f"{BROWSER_COOKIE}={p.browser_key}"}
    client.cookies.clear()
    other_person = client.get(
        f"/e/{made.slug}", params={"PROLIFIC_PID": "another0pid"}, headers=first_browser
    )
    assert other_person.status_code == 409 and "browser" in other_person.text
    # After completing, neither the person nor the browser can take part again.
    client.post(f"/api/v1/participants/{token}/choice", json={"id": "choice-0001", "position": 0})
    client.cookies.clear()
    again = client.get(f"/e/{made.slug}", params={"PROLIFIC_PID": PID})
    assert again.status_code == 409 and "already taken part" in again.text
    assert client.post(f"/e/{made.slug}", data=consent_form(PROLIFIC_PID=PID)).status_code == 409
    client.cookies.clear()
    assert client.get(f"/e/{made.slug}", headers=first_browser).status_code == 409
    with session_factory() as session:
        assert session.scalar(select(func.count(Participant.id))) == 1


def test_exclude_experiments(client, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    set_id = make_stimulus_set()
    first = make_experiment(session_factory, [set_id], slug="first")
    second = make_experiment(
        session_factory, [set_id], slug="second", exclude_experiments=["first"]
    )
    _enroll(client, first.slug, PROLIFIC_PID=PID)
    client.cookies.clear()
    refused = client.get(f"/e/{second.slug}", params={"PROLIFIC_PID": PID})
    assert refused.status_code == 403 and "not eligible" in refused.text
    assert client.post(f"/e/{second.slug}", data=consent_form(PROLIFIC_PID=PID)).status_code == 403
    client.cookies.clear()
    _enroll(client, second.slug, PROLIFIC_PID="newcomer01")
    # The exclusion is one-way: `first` lists nothing.
    assert client.get(f"/e/{first.slug}", params={"PROLIFIC_PID": "newcomer01"}).status_code == 200


def test_balanced_assignment_and_study_full(client, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    sets = [make_stimulus_set(seed=s) for s in (1, 2)]
    made = make_experiment(session_factory, sets, targets=[1, 2])
    got = []
    for k in range(3):
        client.cookies.clear()
        token = _enroll(client, made.slug, PROLIFIC_PID=f"person{k}")
        with session_factory() as session:
            got.append(
                session.scalar(select(Participant.condition_id).where(Participant.token == token))
            )
    a, b = made.condition_ids
    # 0/1 vs 0/2: tie -> lowest id; then 1/1 (full) vs 0/2; then 1/2.
    assert got == [a, b, b]
    client.cookies.clear()
    full = client.get(f"/e/{made.slug}", params={"PROLIFIC_PID": "late"})
    assert full.status_code == 409 and "full" in full.text
    assert client.post(f"/e/{made.slug}", data=consent_form(PROLIFIC_PID="late")).status_code == 409


def test_active_assignments_expire(make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    made = make_experiment(
        session_factory, [make_stimulus_set()], targets=[1], assignment_timeout_min=30
    )
    t0 = utcnow()
    with session_factory() as session:
        experiment = session.get_one(Experiment, made.experiment_id)
        early = assignment.Identity(prolific_pid="early")
        assignment.enroll(session, experiment, early, consent_version=1, now=t0)
        session.commit()
    with session_factory() as session:
        experiment = session.get_one(Experiment, made.experiment_id)
        assert assignment.is_full(session, experiment, t0 + timedelta(minutes=29))
        assert not assignment.is_full(session, experiment, t0 + timedelta(minutes=31))
        with pytest.raises(StudyFullError):
            assignment.enroll(
                session,
                experiment,
                assignment.Identity(prolific_pid="p2"),
                consent_version=1,
                now=t0 + timedelta(minutes=29),
            )
        session.rollback()
        late = assignment.enroll(
            session,
            experiment,
            assignment.Identity(prolific_pid="p3"),
            consent_version=1,
            now=t0 + timedelta(minutes=31),
        )
        assert late.participant.condition_id == made.condition_ids[0]


def test_files_by_position(client, make_stimulus_set, session_factory, settings: Settings) -> None:  # noqa: ANN001
    set_id = make_stimulus_set(n_levels=3)
    made = make_experiment(session_factory, [set_id], display_order="shuffled")
    token = _enroll(client, made.slug)
    state = client.get(f"/api/v1/participants/{token}").json()
    with session_factory() as session:
        by_level = {
            s.level: s for s in session.scalars(select(Stimulus).where(Stimulus.set_id == set_id))
        }
    order = assignment.shown_order(3, "shuffled", token)
    for stimulus in state["stimuli"]:
        video = client.get(stimulus["video_url"])
        assert video.status_code == 200 and video.headers["content-type"] == "video/mp4"
        expected = settings.media_dir / set_id / by_level[order[stimulus["position"]]].video
        assert video.content == expected.read_bytes()
        assert "private" in video.headers["cache-control"]
        assert int(video.headers["content-length"]) == len(video.content)
        poster = client.get(stimulus["poster_url"])
        assert poster.status_code == 200 and poster.headers["content-type"].startswith("image/")
    part = client.get(state["stimuli"][0]["video_url"], headers={"Range": "bytes=0-9"})
    assert part.status_code == 206 and len(part.content) == 10
    name = state["stimuli"][0]["video_url"].rsplit("/", 1)[1]
    assert client.get(f"/api/v1/participants/{token}/files/0-{'x' * 22}").status_code == 404
    assert client.get(f"/api/v1/participants/{token}/files/x").status_code == 404
    assert client.get(f"/api/v1/participants/{token}/files/{'x' * 41}").status_code == 422
    assert client.get("/api/v1/participants/" + "y" * 40 + f"/files/{name}").status_code == 404


def test_unsupported_design_is_refused(client, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    made = make_experiment(session_factory, [make_stimulus_set()], design="ab")
    response = client.post(f"/e/{made.slug}", data=consent_form())
    assert response.status_code == 409 and "cannot run yet" in response.text


def test_preview_needs_an_admin_session_and_is_flagged(
    client,
    make_stimulus_set,
    session_factory,
    settings: Settings,  # noqa: ANN001
) -> None:
    from app.auth import SESSION_COOKIE, create_admin, make_session_cookie

    made = make_experiment(session_factory, [make_stimulus_set()], status="draft", targets=[1])
    # Without a researcher's session, preview=1 means nothing: a draft is not there.
    assert client.get(f"/e/{made.slug}", params={"preview": "1"}).status_code == 404
    form = consent_form(preview="1", PROLIFIC_PID=PID)
    assert client.post(f"/e/{made.slug}", data=form).status_code == 404
    with session_factory() as session:
        admin = create_admin(session, "researcher", "a-long-test-password-1")
        session.commit()
        cookie = make_session_cookie(settings, admin)
    client.cookies.set(SESSION_COOKIE, cookie, domain="testserver.local")
    page = client.get(f"/e/{made.slug}", params={"preview": "1", "PROLIFIC_PID": PID})
    assert page.status_code == 200 and "Preview" in page.text
    tokens = {_enroll(client, made.slug, preview="1", PROLIFIC_PID=PID) for _ in range(2)}
    assert len(tokens) == 2  # previews never resume, never block, never fill the study
    with session_factory() as session:
        previews = session.scalars(select(Participant)).all()
        assert len(previews) == 2
        assert all(
            p.is_preview and p.prolific_pid is None and p.browser_key is None for p in previews
        )
        experiment = session.get_one(Experiment, made.experiment_id)
        assert not assignment.is_full(session, experiment)
    assert "Preview" in client.get(f"/p/{tokens.pop()}").text


def test_acknowledged_means_committed(
    live_server,
    make_stimulus_set,
    session_factory,
    monkeypatch,  # noqa: ANN001
) -> None:
    """The answer leaves the server only after the commit: with a slow commit, a row is visible
    to another connection the moment its 303, 200 or 201 arrives."""
    import time

    import httpx
    from sqlalchemy.orm import Session

    made = make_experiment(session_factory, [make_stimulus_set()])
    original_commit = Session.commit

    def slow_commit(self: Session) -> None:
        time.sleep(0.4)
        original_commit(self)

    monkeypatch.setattr(Session, "commit", slow_commit)
    with httpx.Client(base_url=live_server.url) as http:
        response = http.post(f"/e/{made.slug}", data=consent_form(), follow_redirects=False)
        assert response.status_code == 303
        token = token_of(response.headers["location"])
        with session_factory() as session:
            assert session.scalar(select(Participant.id).where(Participant.token == token))
        events = {"events": [_event("ack-event-0001", "play", 0)]}
        assert http.post(f"/api/v1/participants/{token}/events", json=events).status_code == 200
        with session_factory() as session:
            assert session.scalar(select(func.count(ViewEvent.id))) == 1
        choice = {"id": "ack-choice-01", "position": 0}
        assert http.post(f"/api/v1/participants/{token}/choice", json=choice).status_code == 201
        with session_factory() as session:
            assert session.scalar(select(func.count(Choice.id))) == 1


def test_hostile_input_is_4xx_on_every_backend(client, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    made = make_experiment(session_factory, [make_stimulus_set()])
    for path in (
        "/e/%00",
        "/e/a%00b",
        "/e/" + "x" * 300,
        "/p/%00",
        "/p/" + "a" * 500,
        "/p/%00/done",
        "/api/v1/participants/%00",
    ):
        response = client.get(path)
        assert response.status_code == 404, path
    assert client.post("/e/%00", data=consent_form()).status_code == 404
    assert client.get(f"/e/{made.slug}", params={"PROLIFIC_PID": "a\x00b"}).status_code == 422
    assert client.post(f"/e/{made.slug}", data=consent_form(STUDY_ID="\x00")).status_code == 422
    huge = consent_form()
    huge["consent_version"] = str(2**70)
    assert client.post(f"/e/{made.slug}", data=huge).status_code == 409
    token = _enroll(client, made.slug)
    events = f"/api/v1/participants/{token}/events"
    for body in (
        {"events": [_event("nul-event-01", "play", details={"state": "a\x00"})]},
        {"events": [_event("nul-event-01", "play", details={"a\x00": 1})]},
        {"events": [_event("nul-event-01", "play", 2**70)]},
        {"events": [_event("nul-event-01\x00", "play")]},
        {"events": [_event("nul-event-01", "play")], "client": {"user_agent": "\x00"}},
    ):
        assert client.post(events, json=body).status_code == 422, body
    big = {
        "events": [
            _event("big-event-01", "play", media_time_s=1e300, details={"n": 2**70, "x": -1e300})
        ]
    }
    assert client.post(events, json=big).status_code == 200
    choice = f"/api/v1/participants/{token}/choice"
    for body in (
        {"id": "nul-choice-1", "position": 0, "comment": "no\x00pe"},
        {"id": "nul-choice-1", "position": 2**70},
    ):
        assert client.post(choice, json=body).status_code == 422, body
    infinite = b'{"id": "inf-choice-1", "position": 0, "client_ts_ms": 1e400}'
    response = client.post(choice, content=infinite, headers={"content-type": "application/json"})
    assert response.status_code == 422 and "finite" in response.text
    assert client.get(f"/api/v1/participants/{token}/files/{2**70}-{'a' * 22}").status_code == 422
    nan = b'{"events": [{"id": "nan-event-01", "type": "play", "media_time_s": NaN}]}'
    response = client.post(events, content=nan, headers={"content-type": "application/json"})
    assert response.status_code == 422


def test_a_study_without_conditions_is_not_ready(client, session_factory) -> None:  # noqa: ANN001
    made = make_experiment(session_factory, [])
    for response in (
        client.get(f"/e/{made.slug}"),
        client.post(f"/e/{made.slug}", data=consent_form()),
    ):
        assert response.status_code == 409 and "no videos to show yet" in response.text


def test_arrivals_are_recorded_once_per_browser_and_feed_the_funnel(
    client, make_stimulus_set, session_factory
) -> None:  # noqa: ANN001
    from fastapi.testclient import TestClient

    from app.analysis import queries
    from app.models import Arrival

    made = make_experiment(session_factory, [make_stimulus_set()])
    for _ in range(3):  # reloads of the consent page are one arrival
        assert client.get(f"/e/{made.slug}", params={"PROLIFIC_PID": PID}).status_code == 200
    with session_factory() as session:
        arrival = session.scalars(select(Arrival)).one()
        assert arrival.browser_key == client.cookies.get(BROWSER_COOKIE)
        assert arrival.prolific_pid == PID
        first_seen = arrival.arrived_at
    token = _enroll(client, made.slug, PROLIFIC_PID=PID)
    # A second browser that reads the consent page and leaves arrives but does not consent.
    other = TestClient(client.app, base_url=str(client.base_url))
    assert other.get(f"/e/{made.slug}").status_code == 200
    with session_factory() as session:
        participant = session.scalar(select(Participant).where(Participant.token == token))
        assert participant.arrived_at == first_seen  # the first view, not the consent
        assert participant.consented_at >= first_seen
        assert session.scalar(select(func.count()).select_from(Arrival)) == 2
        funnel = queries.funnel(session, made.experiment_id)
        assert (funnel.arrived, funnel.consented, funnel.chose) == (2, 1, 0)


def test_a_consent_posted_without_the_page_is_still_an_arrival(
    client, make_stimulus_set, session_factory
) -> None:  # noqa: ANN001
    from app.models import Arrival

    made = make_experiment(session_factory, [make_stimulus_set()])
    token = _enroll(client, made.slug)  # no GET first: the cookie is new with this POST
    with session_factory() as session:
        participant = session.scalar(select(Participant).where(Participant.token == token))
        arrival = session.scalars(select(Arrival)).one()
        assert arrival.browser_key == participant.browser_key
        assert participant.arrived_at == arrival.arrived_at


def test_refused_and_preview_visits_are_not_arrivals(
    client, make_stimulus_set, session_factory, settings: Settings
) -> None:  # noqa: ANN001
    from app.auth import SESSION_COOKIE, create_admin, make_session_cookie
    from app.models import Arrival

    full = make_experiment(session_factory, [make_stimulus_set()], slug="full", targets=[1])
    with session_factory() as session:
        session.get_one(Experiment, full.experiment_id).status = "closed"
        session.commit()
    assert client.get("/e/full").status_code >= 400
    draft = make_experiment(session_factory, [make_stimulus_set()], slug="draft", status="draft")
    with session_factory() as session:
        admin = create_admin(session, "researcher", "a-long-test-password-1")
        session.commit()
        cookie = make_session_cookie(settings, admin)
    client.cookies.set(SESSION_COOKIE, cookie, domain="testserver.local")
    assert client.get(f"/e/{draft.slug}", params={"preview": "1"}).status_code == 200
    with session_factory() as session:
        assert session.scalar(select(func.count()).select_from(Arrival)) == 0
