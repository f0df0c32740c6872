"""A study in Chromium: 2 blocks x 4 trials (a repeat, a Williams order), instructed and generated
catch trials and a break, answered trial by trial with a reload at every trial index; screenshots
of the trial, catch and break pages."""

from __future__ import annotations

import pytest
import tomli_w
from sqlalchemy import select

from app.models import Choice, Participant, Trial, ViewEvent
from tests.browser.test_participant_flow import wait_ready

pytestmark = pytest.mark.browser


def _open(session_factory, set_ids: list[str]) -> None:  # noqa: ANN001
    from app.auth import create_admin
    from app.experiments.studies import open_study
    from app.experiments.study_file import parse_study

    text = tomli_w.dumps({
        "slug": "browser-study",
        "title": "Which runner looks most natural?",
        "texts": {"consent": "You will watch short videos.", "instructions": "Pick one.",
                  "break": "Have a rest before the second half."},
        "recruitment": {"completion_code": "STUDYB"},
        "sets": [{"name": n, "set": s} for n, s in zip("abc", set_ids, strict=True)],
        "blocks": [
            {"name": "first", "trials": ["a", "b", "c", "a"], "order": "williams",
             "break_after": True},
            {"name": "second", "trials": ["b", "c", "a", "b"], "order": "williams"},
        ],
        "catch": [{"kind": "instructed", "every": 4},
                  {"kind": "generated", "source": "a", "every": 8}],
    })
    with session_factory() as session:
        admin = create_admin(session, "lead", "a-long-enough-password")
        open_study(session, admin, parse_study(text), dict(zip("abc", set_ids, strict=True)))
        session.commit()


def test_a_study_runs_in_the_browser_with_reloads_at_every_trial(
    live_server, open_page, screenshot, make_stimulus_set, session_factory, settings,  # noqa: ANN001
    tmp_path,
) -> None:
    from app.stimuli.service import import_set
    from simulation.core.paths import mocap_dir
    from simulation.core.request import SetRequest
    from simulation.pipeline.build import build_set

    # Set a is a real clip set with its catch clip (for the generated catch trial).
    clip = build_set(SetRequest(mocap=mocap_dir() / "09_01.bvh", seed=1, levels=3, duration_s=1.0,
                                width=160, height=120, limit=0.5, catch=True).validated(),
                     tmp_path / "sets", workers=1)
    with session_factory() as session:
        first = import_set(session, clip, settings.media_dir).set_id
        session.commit()
    set_ids = [first] + [make_stimulus_set(n_levels=3, width=160, height=120) for _ in range(2)]
    _open(session_factory, set_ids)
    record = open_page()
    page = record.page
    base = live_server.url
    page.goto(f"{base}/e/browser-study?PROLIFIC_PID=study-browser-1")
    page.check("#agree")
    page.click("#consent-continue")
    page.wait_for_url(f"{base}/p/*")
    token = page.url.rsplit("/", 1)[-1]
    shots = set()
    n_trials = 11  # 8 main, 2 instructed catch trials, 1 generated
    for index in range(n_trials):
        page.reload()  # a reload at every trial index resumes at exactly that trial
        if page.locator("#break-title").count():
            assert index == 5
            screenshot(page, "break")
            shots.add("break")
            page.click("#continue")
            page.wait_for_url(f"{base}/p/{token}")
        generated = index == 10
        wait_ready(page, 4 if generated else 3)  # a generated catch trial adds the catch clip
        assert page.inner_text("#progress") == f"Trial {index + 1} of {n_trials}"
        position = 0
        if page.locator("#catch-prompt").count():
            label = page.inner_text("#catch-prompt").rsplit(" ", 1)[-1].rstrip(".")
            position = int(page.get_attribute(
                f'.video-card[data-label="{label}"]', "data-position"))
            if "catch" not in shots:
                screenshot(page, "catch")
                shots.add("catch")
        elif generated:
            screenshot(page, "generated-catch")
            shots.add("generated")
        elif "trial" not in shots:
            screenshot(page, "trial")
            shots.add("trial")
        page.locator(f'.video-card[data-position="{position}"] button.play').click()
        page.check(f'input[name="choice"][value="{position}"]')
        # The page moves on only once the server has stored the answer.
        last = index == n_trials - 1
        target = f"{base}/p/{token}/done" if last else f"{base}/p/{token}"
        with page.expect_navigation(url=target):
            page.click("#confirm")
    assert page.inner_text("#completion-code") == "STUDYB"
    assert shots == {"trial", "catch", "break", "generated"}

    with session_factory() as session:
        participant = session.scalar(select(Participant).where(Participant.token == token))
        assert participant.status == "completed"
        trials = list(session.scalars(select(Trial).where(Trial.participant_id == participant.id)
                                      .order_by(Trial.index)))
        choices = {c.trial_id: c for c in session.scalars(
            select(Choice).where(Choice.participant_id == participant.id))}
        assert len(choices) == n_trials
        instructed = [t for t in trials if t.catch_kind == "instructed"]
        assert all(choices[t.id].position == t.catch_position for t in instructed)
        (generated_trial,) = [t for t in trials if t.catch_kind == "generated"]
        assert generated_trial.index == 10
        plays = session.scalars(select(ViewEvent).where(
            ViewEvent.participant_id == participant.id, ViewEvent.type == "play")).all()
        # Each trial's play landed on its own trial (events carry their trial index).
        assert {e.trial_id for e in plays} == {t.id for t in trials}
    assert record.foreign_requests(base) == []
    assert record.console_errors == []
