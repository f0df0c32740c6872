"""The method of adjustment and adaptive detection in Chromium.

- `adjust` at 1280x800 and on a phone: the video starts at the stored start level; the arrow
  keys, the buttons and the slider move it; each move is a response row, the final level the
  answer. On a clip set a switch keeps the frame index: the frame on screen before a switch is
  the old level's frame k, after it the new level's frame k (both decoded from the files).
- `detect`: two videos on one clock, "which has noise added?", each answer decides the next
  trial's level on the server; the run's threshold estimate is stored.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import tomli_w
from sqlalchemy import select

from app.models import DetectionRun, Participant, Response, Stimulus, Trial, ViewEvent
from tests.browser.a11y import assert_accessible
from tests.browser.test_participant_flow import wait_ready

pytestmark = pytest.mark.browser
FPS = 30


def _open(session_factory, set_id: str, block: dict, slug: str) -> None:  # noqa: ANN001
    from app.auth import create_admin
    from app.experiments.studies import open_study
    from app.experiments.study_file import parse_study

    text = tomli_w.dumps({
        "slug": slug,
        "title": "How much noise?",
        "texts": {"consent": "You will watch short videos.", "instructions": "Look closely."},
        "sets": [{"name": "ladder", "set": set_id}],
        "blocks": [{"name": "main", "trials": ["ladder"], **block}],
    })
    with session_factory() as session:
        admin = create_admin(session, "lead", "a-long-enough-password")
        open_study(session, admin, parse_study(text), {"ladder": set_id})
        session.commit()


def _consent(page, base: str, slug: str, pid: str) -> str:  # noqa: ANN001
    page.goto(f"{base}/e/{slug}?PROLIFIC_PID={pid}")
    page.check("#agree")
    page.click("#consent-continue")
    page.wait_for_url(f"{base}/p/*")
    return page.url.rsplit("/", 1)[-1]


# The frame on screen, as RGB rows (the visible video drawn onto a canvas at its own size).
GRAB = """() => {
    const v = Array.from(document.querySelectorAll('.adjust-video')).find(x => !x.hidden);
    const c = document.createElement('canvas');
    c.width = v.videoWidth; c.height = v.videoHeight;
    const g = c.getContext('2d');
    g.drawImage(v, 0, 0);
    const d = g.getImageData(0, 0, c.width, c.height).data;
    const out = [];
    for (let i = 0; i < d.length; i += 4) out.push(d[i], d[i + 1], d[i + 2]);
    return {w: c.width, h: c.height, rgb: out, t: v.currentTime};
}"""


def _grab(page) -> np.ndarray:  # noqa: ANN001
    got = page.evaluate(GRAB)
    return np.asarray(got["rgb"], dtype=float).reshape(got["h"], got["w"], 3)


def _decoded(path: Path) -> list[np.ndarray]:
    import av

    with av.open(str(path)) as container:
        return [f.to_ndarray(format="rgb24").astype(float) for f in container.decode(video=0)]


def _level_files(session_factory, set_id: str, media_dir: Path) -> dict[int, Path]:  # noqa: ANN001
    with session_factory() as session:
        rows = session.scalars(select(Stimulus).where(Stimulus.set_id == set_id,
                                                      Stimulus.is_catch.is_(False)))
        return {s.level: media_dir / set_id / s.video for s in rows}


def _pause_at_frame(page, k: int) -> None:  # noqa: ANN001
    page.evaluate("""k => new Promise(resolve => {
        const v = Array.from(document.querySelectorAll('.adjust-video')).find(x => !x.hidden);
        v.pause();
        v.addEventListener('seeked', () => resolve(), {once: true});
        v.currentTime = (k + 0.5) / 30;
    })""", k)


def _closest_frame(shown: np.ndarray, frames: dict[tuple[int, int], np.ndarray]) -> tuple:
    errors = {key: float(np.abs(shown - f).mean()) for key, f in frames.items()}
    best = min(errors, key=errors.get)
    return best, errors


@pytest.mark.parametrize("device", ["desktop", "phone"])
def test_adjust_moves_the_level_keeping_the_frame_index_on_a_clip_set(
    device, live_server, open_page, screenshot, make_stimulus_set, session_factory,  # noqa: ANN001
    settings,  # noqa: ANN001
) -> None:
    n_levels = 5
    set_id = make_stimulus_set(n_levels=n_levels, n_frames=30, width=160, height=120)
    slug = f"adjust-{device}"
    _open(session_factory, set_id, {"task": "adjust", "start": "low"}, slug)
    phone = device == "phone"
    record = open_page(phone=phone, viewport=None if phone else {"width": 1280, "height": 800})
    page = record.page
    base = live_server.url
    token = _consent(page, base, slug, f"adjust-{device}")
    assert page.get_attribute("#participation", "data-task") == "adjust"
    page.wait_for_function("() => !document.getElementById('adjust-slider').disabled")
    page.wait_for_function(
        "() => document.getElementById('adjust-load').textContent.includes('All settings')")
    assert page.input_value("#adjust-slider") == "0"  # start = low

    files = _level_files(session_factory, set_id, settings.media_dir)
    decoded = {lv: _decoded(path) for lv, path in files.items()}
    k = 17
    _pause_at_frame(page, k)
    before = _grab(page)
    candidates = {(lv, j): decoded[lv][j] for lv in (0, 1) for j in range(k - 2, k + 3)}
    best, errors = _closest_frame(before, candidates)
    assert best == (0, k) and errors[best] < 2.0, errors
    page.keyboard.press("ArrowRight")  # to level 1, paused
    page.wait_for_function(
        "() => document.getElementById('adjust').getAttribute('data-displayed') === '1'")
    after = _grab(page)
    best, errors = _closest_frame(after, candidates)
    assert best == (1, k) and errors[best] < 2.0, errors
    screenshot(page, f"{device}-adjust")
    assert_accessible(page, f"adjust page ({device})")

    # Play and move on: the buttons, the keys and the slider (released at a value).
    page.click("#adjust-play")
    page.wait_for_function("() => Array.from(document.querySelectorAll('.adjust-video'))"
                           ".some(v => !v.hidden && !v.paused)")
    if phone:
        page.tap("#adjust-up")
    else:
        page.click("#adjust-up")
    page.wait_for_function(
        "() => document.getElementById('adjust').getAttribute('data-displayed') === '2'")
    page.keyboard.press("ArrowRight")
    page.keyboard.press("ArrowLeft")
    page.fill("#adjust-slider", "4")  # sets the value and fires input and change
    page.wait_for_function(
        "() => document.getElementById('adjust').getAttribute('data-displayed') === '4'")
    playing = page.evaluate("() => Array.from(document.querySelectorAll('.adjust-video'))"
                            ".filter(v => !v.hidden).map(v => !v.paused)")
    assert playing == [True]  # the switch kept it playing
    page.wait_for_function("() => !document.getElementById('confirm').disabled")
    with page.expect_navigation(wait_until="load"):
        page.click("#confirm")
    assert page.url == f"{base}/p/{token}/done"
    assert not record.console_errors, record.console_errors
    assert not record.foreign_requests(base)
    with session_factory() as session:
        participant = session.scalar(select(Participant).where(Participant.token == token))
        assert participant.status == "completed"
        trial = session.scalar(select(Trial).where(Trial.participant_id == participant.id))
        assert trial.start_position == 0
        rows = list(session.scalars(select(Response).where(
            Response.participant_id == participant.id).order_by(Response.id)))
        assert [(r.kind, r.levels[0]) for r in rows] == [
            ("move", 1), ("move", 2), ("move", 3), ("move", 2), ("move", 4), ("adjust", 4)]
        switches = list(session.scalars(select(ViewEvent).where(
            ViewEvent.participant_id == participant.id, ViewEvent.type == "switch")))
        assert switches and {e.details["from"] for e in switches} >= {0, 1}


def test_detect_runs_in_the_browser_with_levels_from_the_server(
    live_server, open_page, screenshot, make_stimulus_set, session_factory,  # noqa: ANN001
) -> None:
    n_trials = 6
    set_id = make_stimulus_set(n_levels=6, width=160, height=120)
    _open(session_factory, set_id, {"task": "detect", "method": "staircase",
                                    "trials_per_run": n_trials}, "detect-browser")
    record = open_page(viewport={"width": 1280, "height": 800})
    page = record.page
    base = live_server.url
    token = _consent(page, base, "detect-browser", "detect-1")
    levels_seen = []
    for index in range(n_trials):
        assert page.get_attribute("#participation", "data-task") == "detect"
        assert "has noise added" in page.text_content("legend")
        wait_ready(page, 2)
        page.click("#play-together")
        page.wait_for_function(
            "() => Array.from(document.querySelectorAll('.video-card video'))"
            ".every(v => !v.paused)")
        if index == 0:
            screenshot(page, "desktop-detect")
            assert_accessible(page, "detect page")
        page.click("#play-together")
        with session_factory() as session:
            participant = session.scalar(select(Participant).where(Participant.token == token))
            trial = session.scalar(select(Trial).where(
                Trial.participant_id == participant.id, Trial.index == index))
            from app.models import TrialStimulus

            shown = list(session.scalars(
                select(Stimulus.level).join(TrialStimulus, TrialStimulus.stimulus_id == Stimulus.id)
                .where(TrialStimulus.trial_id == trial.id).order_by(TrialStimulus.position)))
        levels_seen.append(max(shown))
        noisy = shown.index(max(shown))
        page.check(f".video-card:nth-child({noisy + 1}) input[name=choice]")  # always right
        with page.expect_navigation(wait_until="load"):
            page.click("#confirm")
    assert page.url == f"{base}/p/{token}/done"
    # 2-down-1-up from the top: two right answers per step down.
    assert levels_seen == [5, 5, 4, 4, 3, 3]
    assert not record.console_errors, record.console_errors
    with session_factory() as session:
        participant = session.scalar(select(Participant).where(Participant.token == token))
        run = session.scalars(select(DetectionRun).where(
            DetectionRun.participant_id == participant.id)).one()
        assert run.trials == n_trials and run.next_level == 2
