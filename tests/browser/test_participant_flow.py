"""A participant in Chromium: consent, watch, choose, done; then the stored rows. Also a reload
mid-way (resumes exactly), lost responses (retried, stored once), the keyboard, and a phone.

Waits are on page state and events (`wait_for_url`, `wait_for_function`), never fixed sleeps."""

from __future__ import annotations

from collections import Counter

import pytest
from sqlalchemy import select

from app.models import Choice, Participant, Stimulus, Trial, TrialStimulus, ViewEvent

pytestmark = pytest.mark.browser

PID = "60c0ffee60c0ffee60c0ffee"


def _experiment(session_factory, set_id: str, slug: str, **fields) -> None:  # noqa: ANN001
    from tests.app.test_participation_support import make_experiment

    make_experiment(session_factory, [set_id], slug=slug, **fields)


def _consent(page, base: str, slug: str, pid: str) -> str:  # noqa: ANN001
    page.goto(f"{base}/e/{slug}?PROLIFIC_PID={pid}&STUDY_ID=st1&SESSION_ID=se1")
    page.check("#agree")
    page.click("#consent-continue")
    page.wait_for_url(f"{base}/p/*")
    return page.url.rsplit("/", 1)[-1]


def wait_ready(page, n: int) -> None:  # noqa: ANN001
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    try:
        page.wait_for_function(
            "n => document.querySelectorAll('.video-card.ready').length === n", arg=n
        )
    except PlaywrightTimeout:
        cards = page.evaluate(
            """() => Array.from(document.querySelectorAll('.video-card')).map(c => {
                const v = c.querySelector('video');
                return {cls: c.className, text: c.querySelector('.load-text').textContent,
                        src: v.getAttribute('src'), ready: v.readyState, net: v.networkState,
                        error: v.error ? v.error.code + ' ' + v.error.message : null};
            })"""
        )
        body = page.inner_text("body")[:300]
        raise AssertionError(f"videos not ready at {page.url}: {cards} {body!r}") from None


def _play_to_end(page, position: int, *, tap: bool = False) -> None:  # noqa: ANN001
    button = page.locator(f'.video-card[data-position="{position}"] button.play')
    if tap:
        button.tap()
    else:
        button.click()
    page.wait_for_function("p => document.getElementById('video-' + p).ended", arg=position)


def _rows(session_factory, token: str):  # noqa: ANN001, ANN202
    with session_factory() as session:
        participant = session.scalar(select(Participant).where(Participant.token == token))
        assert participant is not None
        events = session.scalars(
            select(ViewEvent).where(ViewEvent.participant_id == participant.id)
        ).all()
        choices = session.scalars(
            select(Choice).where(Choice.participant_id == participant.id)
        ).all()
        order = session.execute(
            select(TrialStimulus.position, TrialStimulus.label, Stimulus.level)
            .join(Trial, Trial.id == TrialStimulus.trial_id)
            .join(Stimulus, Stimulus.id == TrialStimulus.stimulus_id)
            .where(Trial.participant_id == participant.id)
            .order_by(TrialStimulus.position)
        ).all()
        return participant, list(events), list(choices), [tuple(r) for r in order]


def _by_type_position(events) -> Counter:  # noqa: ANN001
    return Counter((e.type, e.details.get("position")) for e in events)


def test_participant_completes_the_flow(
    live_server,
    open_page,
    screenshot,
    make_stimulus_set,
    session_factory,  # noqa: ANN001
) -> None:
    set_id = make_stimulus_set(n_levels=4, width=320, height=240)
    _experiment(session_factory, set_id, "flow")
    record = open_page()
    page = record.page
    base = live_server.url
    page.goto(f"{base}/e/flow?PROLIFIC_PID={PID}&STUDY_ID=st1&SESSION_ID=se1")
    screenshot(page, "consent")
    page.check("#agree")
    page.click("#consent-continue")
    page.wait_for_url(f"{base}/p/*")
    token = page.url.rsplit("/", 1)[-1]
    wait_ready(page, 4)
    screenshot(page, "choice-ready")

    # Every video is a blob: URL (fetched whole), muted, at the experiment's display size (480 CSS
    # px wide by default, whatever the file's own 320), controls enabled.
    videos = page.evaluate(
        """() => Array.from(document.querySelectorAll('video')).map(v => ({
            src: v.src, muted: v.muted, controls: v.controls, w: v.clientWidth,
            nw: v.videoWidth, list: v.getAttribute('controlslist'),
            playsinline: v.hasAttribute('playsinline')}))"""
    )
    assert all(v["src"].startswith("blob:") for v in videos)
    assert all(v["muted"] and v["controls"] and v["playsinline"] for v in videos)
    assert all(v["w"] == 480 and v["nw"] == 320 for v in videos)
    assert all("nodownload" in v["list"] and "noplaybackrate" in v["list"] for v in videos)

    _play_to_end(page, 0)
    _play_to_end(page, 2)
    # A rate change is undone at once.
    page.evaluate("() => { document.getElementById('video-2').playbackRate = 2; }")
    page.wait_for_function("() => document.getElementById('video-2').playbackRate === 1")

    page.check('input[name="choice"][value="2"]')
    page.fill("#comment", "the second one moves like a person")
    screenshot(page, "choice-selected")
    page.click("#confirm")
    page.wait_for_url(f"{base}/p/{token}/done")
    assert page.inner_text("#completion-code") == "C0DE42"
    screenshot(page, "done")

    participant, events, choices, order = _rows(session_factory, token)
    assert participant.status == "completed"
    assert (participant.prolific_pid, participant.study_id, participant.session_id) == (
        PID,
        "st1",
        "se1",
    )
    assert order == [(k, str(k), k) for k in range(4)]
    assert len(choices) == 1
    choice = choices[0]
    assert (choice.position, choice.level, choice.shown_label) == (2, 2, "2")
    assert choice.comment == "the second one moves like a person"
    counts = _by_type_position(events)
    for position in (0, 2):
        assert counts[("play", position)] == 1
        assert counts[("ended", position)] == 1
    assert counts[("play", 1)] == 0 and counts[("play", 3)] == 0
    assert counts[("ratechange", 2)] == 2  # to 2, then back to 1
    assert counts[("page_load", None)] == 1
    assert sum(n for (t, _p), n in counts.items() if t == "video_loaded") == 4
    assert counts[("select", 2)] == 1
    ended = next(e for e in events if e.type == "ended" and e.details.get("position") == 0)
    assert ended.media_time_s == pytest.approx(0.5, abs=0.05)  # 15 frames at 30 fps
    assert ended.details["total_frames"] > 0 and "dropped_frames" in ended.details
    assert ended.details["displayed_w"] == 480 and ended.details["window_w"] == 1280
    assert ended.details["intended_w"] == 480 and ended.details["native_w"] == 320
    assert ended.details["dpr"] == 1
    assert participant.client_info["user_agent"].startswith("Mozilla/")
    assert all(e.client_ts_ms and e.server_ts for e in events)
    assert record.foreign_requests(base) == []
    assert record.console_errors == []


def test_reload_mid_way_resumes_and_stores_once(
    live_server,
    open_page,
    screenshot,
    make_stimulus_set,
    session_factory,  # noqa: ANN001
) -> None:
    set_id = make_stimulus_set(n_levels=5)
    _experiment(session_factory, set_id, "reload", display_order="shuffled", label_base=1)
    record = open_page()
    page = record.page
    base = live_server.url
    token = _consent(page, base, "reload", PID)
    wait_ready(page, 5)
    shown = page.eval_on_selector_all(".video-card", "cs => cs.map(c => c.dataset.label)")
    _play_to_end(page, 1)
    # The tab is hidden while video 0 plays (headless Chromium never hides a page by itself).
    page.click('.video-card[data-position="0"] button.play')
    page.evaluate(
        """() => new Promise(done => {
            const v = document.getElementById('video-0');
            const hide = () => {
                Object.defineProperty(document, 'visibilityState',
                                      {value: 'hidden', configurable: true});
                document.dispatchEvent(new Event('visibilitychange'));
                delete document.visibilityState;
                done();
            };
            if (!v.paused) hide(); else v.addEventListener('playing', hide, {once: true});
        })"""
    )
    page.wait_for_function("() => document.getElementById('video-0').ended")
    page.check('input[name="choice"][value="3"]')
    page.fill("#comment", "half typed")

    page.reload()
    wait_ready(page, 5)
    assert page.url == f"{base}/p/{token}"
    assert page.eval_on_selector_all(".video-card", "cs => cs.map(c => c.dataset.label)") == shown
    assert page.is_checked('input[name="choice"][value="3"]')
    assert page.input_value("#comment") == "half typed"
    # Coming back through the study link resumes the same session.
    page.goto(f"{base}/e/reload?PROLIFIC_PID={PID}")
    page.wait_for_url(f"{base}/p/{token}")
    wait_ready(page, 5)
    screenshot(page, "resumed")
    page.click("#confirm")
    page.wait_for_url(f"{base}/p/{token}/done")

    _participant, events, choices, order = _rows(session_factory, token)
    assert [label for _pos, label, _lvl in order] == shown == ["1", "2", "3", "4", "5"]
    assert sorted(level for *_x, level in order) == [0, 1, 2, 3, 4]
    assert len(choices) == 1 and choices[0].position == 3
    assert choices[0].level == order[3][2] and choices[0].comment == "half typed"
    counts = _by_type_position(events)
    assert counts[("play", 1)] == 1 and counts[("ended", 1)] == 1
    assert counts[("page_load", None)] == 3
    hidden = [e for e in events if e.type == "visibilitychange" and e.details["state"] == "hidden"]
    while_playing = [e for e in hidden if e.details["playing"]]
    assert len(while_playing) == 1 and while_playing[0].details["playing_position"] == 0
    assert while_playing[0].media_time_s is not None
    assert record.console_errors == []


def test_lost_responses_are_retried_and_stored_once(
    live_server,
    open_page,
    make_stimulus_set,
    session_factory,  # noqa: ANN001
) -> None:
    """The server stores a batch or the choice but the answer is lost: the page sends the same
    ids again, and the rows exist once."""
    set_id = make_stimulus_set(n_levels=3)
    _experiment(session_factory, set_id, "lossy")
    record = open_page()
    page = record.page
    base = live_server.url
    lost = Counter()

    from playwright.sync_api import Error as PlaywrightError

    def lose_first_answer(route) -> None:  # noqa: ANN001
        kind = "choice" if route.request.url.endswith("/choice") else "events"
        try:
            response = route.fetch()  # reaches the server, which stores it
            if lost[kind] == 0:
                lost[kind] += 1
                route.fulfill(status=503, body="lost")
            else:
                route.fulfill(response=response)
        except PlaywrightError:
            # A beacon sent as the page leaves: its page is gone before the answer is.
            pass

    page.route("**/api/v1/participants/*/events", lose_first_answer)
    page.route("**/api/v1/participants/*/choice", lose_first_answer)
    token = _consent(page, base, "lossy", "lossy0participant")
    wait_ready(page, 3)
    _play_to_end(page, 0)
    page.check('input[name="choice"][value="1"]')
    page.click("#confirm")
    page.wait_for_url(f"{base}/p/{token}/done", timeout=30_000)
    assert lost == Counter({"events": 1, "choice": 1})

    _participant, events, choices, _order = _rows(session_factory, token)
    assert len(choices) == 1 and choices[0].position == 1
    counts = _by_type_position(events)
    assert counts[("page_load", None)] == 1
    assert counts[("play", 0)] == 1 and counts[("ended", 0)] == 1
    assert len({e.client_event_id for e in events}) == len(events)
    unexpected = [m for m in record.console_errors if "503" not in m]
    assert unexpected == []


def _tab_to(page, selector: str, limit: int = 60) -> None:  # noqa: ANN001
    for _ in range(limit):
        page.keyboard.press("Tab")
        if page.evaluate("s => document.activeElement.matches(s)", selector):
            return
    raise AssertionError(f"Tab never reached {selector}")


def test_keyboard_only(live_server, open_page, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    set_id = make_stimulus_set(n_levels=3)
    _experiment(session_factory, set_id, "keys")
    page = open_page().page
    base = live_server.url
    page.goto(f"{base}/e/keys?PROLIFIC_PID=keyboard0user")
    _tab_to(page, "#agree")
    page.keyboard.press("Space")
    _tab_to(page, "#consent-continue")
    page.keyboard.press("Enter")
    page.wait_for_url(f"{base}/p/*")
    token = page.url.rsplit("/", 1)[-1]
    wait_ready(page, 3)
    _tab_to(page, '.video-card[data-position="0"] button.play')
    page.keyboard.press("Enter")
    page.wait_for_function("() => document.getElementById('video-0').ended")
    # Again ("Play again" keeps the focus): the automatic seek to 0 is marked as a replay.
    page.evaluate(
        """() => document.getElementById('video-0').addEventListener(
            'ended', () => { window.endedAgain = true; }, {once: true})"""
    )
    page.keyboard.press("Enter")
    page.wait_for_function("() => window.endedAgain === true")
    _tab_to(page, 'input[name="choice"]')
    page.keyboard.press("Space")
    _tab_to(page, "#confirm")
    page.keyboard.press("Enter")
    page.wait_for_url(f"{base}/p/{token}/done")
    _participant, events, choices, _order = _rows(session_factory, token)
    assert len(choices) == 1
    counts = _by_type_position(events)
    assert counts[("play", 0)] == 2 and counts[("ended", 0)] == 2
    seeks = [e for e in events if e.type == "seek"]
    assert [e.details.get("cause") for e in seeks] == ["replay"]
    assert seeks[0].media_time_s == 0 and seeks[0].details["from_s"] > 0.4


def test_phone_viewport(
    live_server,
    open_page,
    screenshot,
    make_stimulus_set,
    session_factory,  # noqa: ANN001
) -> None:
    set_id = make_stimulus_set(n_levels=3, width=640, height=480)
    _experiment(
        session_factory,
        set_id,
        "phone",
        redirect_url="",
    )
    record = open_page(phone=True)
    page = record.page
    base = live_server.url
    page.goto(f"{base}/e/phone?PROLIFIC_PID=phone0user")
    page.locator("#agree").tap()
    page.locator("#consent-continue").tap()
    page.wait_for_url(f"{base}/p/*")
    token = page.url.rsplit("/", 1)[-1]
    wait_ready(page, 3)
    screenshot(page, "phone-choice")
    layout = page.evaluate(
        """() => ({scroll: document.documentElement.scrollWidth, inner: window.innerWidth,
                   widths: Array.from(document.querySelectorAll('video')).map(v => v.clientWidth),
                   native: document.getElementById('video-0').videoWidth})"""
    )
    assert layout["scroll"] <= layout["inner"]  # no sideways scrolling
    assert layout["native"] == 640
    assert all(0 < w <= layout["inner"] for w in layout["widths"])  # shrunk to fit, not cut
    _play_to_end(page, 1, tap=True)
    page.locator('input[name="choice"][value="1"]').tap()
    page.locator("#confirm").tap()
    page.wait_for_url(f"{base}/p/{token}/done")
    screenshot(page, "phone-done")
    _participant, events, choices, _order = _rows(session_factory, token)
    assert len(choices) == 1 and choices[0].position == 1
    ended = next(e for e in events if e.type == "ended")
    assert ended.details["window_w"] == 390 and ended.details["dpr"] == 3
    assert ended.details["displayed_w"] < 640
    assert record.console_errors == []


def test_redirects_to_the_panel_only_after_the_choice(
    live_server,
    open_page,
    make_stimulus_set,
    session_factory,  # noqa: ANN001
) -> None:
    set_id = make_stimulus_set(n_levels=3)
    base = live_server.url
    # The "panel" is a page of our own server, so nothing leaves the machine.
    _experiment(session_factory, set_id, "panel", redirect_url=f"{base}/e/panel/declined")
    page = open_page().page
    token = _consent(page, base, "panel", "panel0user")
    wait_ready(page, 3)
    page.check('input[name="choice"][value="0"]')
    page.click("#confirm")
    page.wait_for_url(f"{base}/p/{token}/done")
    assert page.inner_text("#completion-code") == "C0DE42"
    page.wait_for_url(f"{base}/e/panel/declined")
    _participant, _events, choices, _order = _rows(session_factory, token)
    assert len(choices) == 1


def test_progress_is_shown_and_play_waits_for_the_whole_file(
    live_server,
    open_page,
    make_stimulus_set,
    session_factory,  # noqa: ANN001
) -> None:
    # About 30 kB per file: at 40 kB/s each takes most of a second, in visible steps.
    set_id = make_stimulus_set(n_levels=2, n_frames=60, width=640, height=480)
    _experiment(session_factory, set_id, "slow")
    record = open_page()
    page = record.page
    base = live_server.url
    page.goto(f"{base}/e/slow?PROLIFIC_PID=slow0network")
    page.check("#agree")
    # A slow network (bytes per second), so every file takes a while to arrive.
    cdp = page.context.new_cdp_session(page)
    cdp.send("Network.enable")
    cdp.send(
        "Network.emulateNetworkConditions",
        {"offline": False, "latency": 0, "downloadThroughput": 40000, "uploadThroughput": -1},
    )
    page.click("#consent-continue")
    page.wait_for_url(f"{base}/p/*")
    # Part-way through a file: progress visible, the play control disabled, no source yet.
    page.wait_for_function(
        """() => Array.from(document.querySelectorAll('.video-card')).some(c => {
            const p = c.querySelector('progress');
            return p.value > 0 && p.value < 100 && c.querySelector('button.play').disabled
                && !c.querySelector('video').getAttribute('src')
                && /Loading \\d+%/.test(c.querySelector('.load-text').textContent);
        })"""
    )
    cdp.send(
        "Network.emulateNetworkConditions",
        {"offline": False, "latency": 0, "downloadThroughput": -1, "uploadThroughput": -1},
    )
    wait_ready(page, 2)
    assert page.eval_on_selector_all("button.play", "bs => bs.every(b => !b.disabled)")
    assert record.console_errors == []
