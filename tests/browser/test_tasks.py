"""Comparison and rating tasks in Chromium, at 1280x800 and on a 390x844 phone: an `ab` block of
every pair, an `abc` block of ranks and a `rate` screen of three videos, answered with the
mouse, the keyboard and touch; the videos of a trial start on one clock (within one frame of each
other) and their measured drift is stored; screenshots of each task."""

from __future__ import annotations

import pytest
import tomli_w
from sqlalchemy import select

from app.models import Participant, Response, Trial, ViewEvent
from tests.browser.a11y import assert_accessible
from tests.browser.test_participant_flow import wait_ready

pytestmark = pytest.mark.browser
FRAME_S = 1.0 / 30.0  # the stimuli's frame period


def _open(session_factory, set_ids: list[str]) -> None:  # noqa: ANN001
    from app.auth import create_admin
    from app.experiments.studies import open_study
    from app.experiments.study_file import parse_study

    text = tomli_w.dumps({
        "slug": "browser-tasks",
        "title": "Which runner looks more natural?",
        "texts": {"consent": "You will watch short videos.", "instructions": "Compare them."},
        "sets": [{"name": "a", "set": set_ids[0]}, {"name": "b", "set": set_ids[1]}],
        "blocks": [
            {"name": "pairs", "task": "ab", "trials": ["a"]},
            {"name": "ranks", "task": "abc", "trials": ["b"], "rank": True},
            {"name": "ratings", "task": "rate", "trials": ["a"], "per_screen": 3,
             "scale_points": 5, "labels": ["very unnatural", "unnatural", "neither",
                                           "natural", "very natural"]},
        ],
    })
    with session_factory() as session:
        admin = create_admin(session, "lead", "a-long-enough-password")
        open_study(session, admin, parse_study(text), {"a": set_ids[0], "b": set_ids[1]})
        session.commit()


START_GAP = """() => {
    const videos = Array.from(document.querySelectorAll('.video-card video'));
    const t = videos.map(v => v.currentTime);
    return {gap: Math.max(...t) - Math.min(...t), min: Math.min(...t),
            controls: videos.some(v => v.controls)};
}"""


def _play_together(page) -> dict:  # noqa: ANN001
    page.click("#play-together")
    page.wait_for_function(
        "() => Array.from(document.querySelectorAll('.video-card video'))"
        ".every(v => !v.paused && v.currentTime > 0)")
    return page.evaluate(START_GAP)


@pytest.mark.parametrize("device", ["desktop", "phone"])
def test_tasks_run_in_the_browser_on_one_clock(
    device, live_server, open_page, screenshot, make_stimulus_set, session_factory,  # noqa: ANN001
) -> None:
    set_ids = [make_stimulus_set(n_levels=3, width=160, height=120) for _ in range(2)]
    _open(session_factory, set_ids)
    phone = device == "phone"
    record = open_page(phone=phone, viewport=None if phone else {"width": 1280, "height": 800})
    page = record.page
    base = live_server.url
    page.goto(f"{base}/e/browser-tasks?PROLIFIC_PID=tasks-{device}")
    page.check("#agree")
    page.click("#consent-continue")
    page.wait_for_url(f"{base}/p/*")
    token = page.url.rsplit("/", 1)[-1]
    shots: set[str] = set()
    for index in range(5):  # 3 pairs, 1 triple, 1 rating screen
        task = page.get_attribute("#participation", "data-task")
        n = 2 if task == "ab" else 3
        wait_ready(page, n)
        assert page.locator("button.play:visible").count() == 0  # one button for all
        started = _play_together(page)
        assert started["gap"] <= FRAME_S, started
        assert not started["controls"]  # no video can be played on its own
        if task not in shots:
            screenshot(page, f"{device}-{task}")
            assert_accessible(page, f"{task} page ({device})")
            shots.add(task)
        page.click("#play-together")  # pause: the page reports the drift so far
        if task == "ab":
            if phone:
                page.tap(".video-card:nth-child(2) input[name=choice]")
            else:
                label = page.get_attribute(".video-card:nth-child(1)", "data-label")
                page.keyboard.press(label)  # the video's label key picks it
                assert page.is_checked(".video-card:nth-child(1) input[name=choice]")
        elif task == "abc":
            assert page.get_attribute("#participation", "data-answer") == "rank"
            for k in range(3):
                page.select_option(f".video-card:nth-child({k + 1}) select.rank", str(3 - k))
            assert "Ranked: videos" in page.text_content("#selected-note")
        else:
            assert page.locator(".rating-label").count() == 15
            for k in range(3):
                page.check(f".video-card:nth-child({k + 1}) input.rating-input[value='{k + 2}']")
        with page.expect_navigation(wait_until="load"):  # the next trial has the same URL
            page.click("#confirm")
        assert page.url == (f"{base}/p/{token}/done" if index == 4 else f"{base}/p/{token}")
    assert shots == {"ab", "abc", "rate"}
    assert not record.console_errors, record.console_errors
    assert not record.foreign_requests(base)
    with session_factory() as session:
        participant = session.scalar(select(Participant).where(Participant.token == token))
        assert participant.status == "completed"
        trials = list(session.scalars(select(Trial).where(Trial.participant_id == participant.id)
                                      .order_by(Trial.index)))
        assert [t.design for t in trials] == ["ab"] * 3 + ["abc", "rate"]
        rows = list(session.scalars(select(Response).where(
            Response.participant_id == participant.id)))
        assert sorted(r.kind for r in rows) == ["pick"] * 3 + ["rank"] + ["rating"] * 3
        assert sorted(r.value for r in rows if r.kind == "rating") == [2.0, 3.0, 4.0]
        syncs = list(session.scalars(select(ViewEvent).where(
            ViewEvent.participant_id == participant.id, ViewEvent.type == "sync")))
        # One sync report per trial at least (the pause), each with the start drift the page
        # measured. The start itself is checked within one frame above (`_play_together`); a
        # loop's restart is sampled on the next animation frame, which the software decoder of
        # a loaded 2-core machine has delivered up to a frame or two late for one of the videos.
        # A pause that lands between a loop's restart and its first frame reports no start drift
        # (None: not measured); every trial's first loop has one.
        assert {e.trial_id for e in syncs} == {t.id for t in trials}
        measured = {e.trial_id for e in syncs if e.details["start_drift_s"] is not None}
        assert measured == {t.id for t in trials}, [e.details for e in syncs]
        unmeasured = [e.details for e in syncs if e.details["start_drift_s"] is None]
        assert all(d["cause"] == "pause" and d["loop"] >= 1 for d in unmeasured), unmeasured
        late = [(e.details["cause"], e.details["loop"], e.details["start_drift_s"]) for e in syncs
                if e.details["start_drift_s"] is not None
                and e.details["start_drift_s"] > 3 * FRAME_S]  # fmt: skip
        assert not late, late  # (cause, loop, start drift in s) of each late report
