"""The participant pages as a new participant meets them, in Chromium, at 1280x800 and 390x844
(screenshots under test-artifacts/): the videos in a grid at the experiment's display size, the
device gate before consent, the measured refresh rate, and a German participant walking a whole
multi-trial study without an English string; axe-core on every page."""

from __future__ import annotations

import re

import pytest
import tomli_w
from babel.messages.pofile import read_po
from sqlalchemy import select

import app.i18n as i18n
from app.models import Participant
from tests.browser.a11y import assert_accessible
from tests.browser.conftest import PHONE
from tests.browser.test_participant_flow import _consent, _experiment, _tab_to, wait_ready

pytestmark = pytest.mark.browser
DESKTOP_800 = {"width": 1280, "height": 800}
IPHONE_UA = ("Mozilla/5.0 (iPhone; CPU iPhone OS 17_0 like Mac OS X) AppleWebKit/605.1.15 "
             "(KHTML, like Gecko) Version/17.0 Mobile/15E148 Safari/604.1")
_BOXES = """() => Array.from(document.querySelectorAll('.frame video')).map(v => {
  const r = v.getBoundingClientRect();
  return [Math.round(r.left), Math.round(r.top), Math.round(r.width), Math.round(r.height)];
})"""


def test_the_videos_form_a_grid_at_the_display_size(
    live_server, open_page, screenshot, make_stimulus_set, session_factory,  # noqa: ANN001
) -> None:
    """Ten 640x480 videos at the default 480x360 display size: two a row at 1280x800 (5 rows,
    the page scrolls), every one exactly 480x360 CSS px; on a phone (gate off) one a row, shrunk
    to the screen without sideways scrolling."""
    set_id = make_stimulus_set(n_levels=10, width=640, height=480)
    _experiment(session_factory, set_id, "grid")
    record = open_page(viewport=DESKTOP_800)
    page = record.page
    _consent(page, live_server.url, "grid", "grid-1")
    wait_ready(page, 10)
    boxes = page.evaluate(_BOXES)
    assert {(w, h) for _x, _y, w, h in boxes} == {(480, 360)}
    assert len({x for x, *_ in boxes}) == 2 and len({y for _x, y, *_ in boxes}) == 5
    height = page.evaluate("() => document.documentElement.scrollHeight")
    assert height > 5 * 360 and height < 6938  # taller than the window, far shorter than before
    screenshot(page, "grid-1280x800")
    assert_accessible(page, "choice page at 1280x800")
    phone = open_page(phone=True).page
    _consent(phone, live_server.url, "grid", "grid-2")
    wait_ready(phone, 10)
    widths = {w for _x, _y, w, _h in phone.evaluate(_BOXES)}
    assert max(widths) < 390 and len({x for x, *_ in phone.evaluate(_BOXES)}) == 1
    assert phone.evaluate("() => document.documentElement.scrollWidth") <= 390
    screenshot(phone, "grid-390x844")
    assert_accessible(phone, "choice page at 390x844")
    assert record.console_errors == []


def test_the_device_gate_refuses_before_consent(
    live_server, open_page, screenshot, make_stimulus_set, session_factory, settings,  # noqa: ANN001
) -> None:
    """With the gate on: a phone's user agent is refused by the server (403, its page says
    why); a touch-only screen and a small window are refused on the consent page by its script,
    which hides the form and names the size needed; a consent posted without the script's
    measurements is refused (403); a 1280x800 window consents, and its trial page records the
    display's refresh rate with the other client facts."""
    set_id = make_stimulus_set(n_levels=3)
    _experiment(session_factory, set_id, "gated", device_gate=True)
    base = live_server.url
    phone = browser_page(open_page, user_agent=IPHONE_UA, **PHONE)
    answer = phone.goto(f"{base}/e/gated?PROLIFIC_PID=phone-1")
    assert answer.status == 403
    assert "does not fit a phone or a tablet" in phone.inner_text("main")
    assert phone.locator("#consent-form").count() == 0
    screenshot(phone, "gate-phone-390x844")
    assert_accessible(phone, "gate page on a phone")
    touch = open_page(phone=True).page  # a touch screen, its user agent a desktop's
    touch.goto(f"{base}/e/gated?PROLIFIC_PID=touch-1")
    touch.wait_for_selector("#gate-refusal", state="visible")
    assert touch.locator("#consent-form").is_hidden()
    assert "does not fit a phone or a tablet" in touch.inner_text("#gate-refusal")
    small = open_page(viewport={"width": 1000, "height": 700}).page
    small.goto(f"{base}/e/gated?PROLIFIC_PID=small-1")
    small.wait_for_selector("#gate-refusal", state="visible")
    text = small.inner_text("#gate-reason")
    assert "1090 × 600" in text and "1000 × 700" in text
    screenshot(small, "gate-small-window")
    assert_accessible(small, "gate refusal on the consent page")
    bare = small.request.post(f"{base}/e/gated", form={"consent_version": "1", "agree": "yes"})
    assert bare.status == 403 and "JavaScript" in bare.text()
    record = open_page(viewport=DESKTOP_800)
    page = record.page
    page.goto(f"{base}/e/gated?PROLIFIC_PID=desk-1")
    assert page.locator("#gate-refusal").is_hidden() and page.locator("#consent-form").is_visible()
    assert_accessible(page, "gated consent page")
    page.check("#agree")
    page.click("#consent-continue")
    page.wait_for_url(f"{base}/p/*")
    token = page.url.rsplit("/", 1)[-1]
    wait_ready(page, 3)
    page.wait_for_function("() => document.documentElement.hasAttribute('data-refresh-hz')")
    page.locator('.video-card[data-position="1"] button.play').click()
    page.wait_for_function("() => document.getElementById('video-1').ended")
    page.check('input[name="choice"][value="1"]')
    page.click("#confirm")
    page.wait_for_url(f"{base}/p/{token}/done")
    with session_factory() as session:
        stored = session.scalar(select(Participant).where(Participant.token == token))
        refused = session.scalars(select(Participant).where(
            Participant.prolific_pid.in_(["phone-1", "touch-1", "small-1"]))).all()
    assert 20 <= stored.client_info["refresh_hz"] <= 300, stored.client_info
    assert refused == []  # nobody refused by the gate was enrolled
    assert record.console_errors == []


def browser_page(open_page, **context):  # noqa: ANN001, ANN201
    """A page in a context with options open_page does not take (a user agent)."""
    record = open_page(**{k: v for k, v in context.items() if k == "viewport"})
    browser = record.page.context.browser
    ctx = browser.new_context(**context)
    ctx.set_default_timeout(15_000)
    return ctx.new_page()


def _english_phrases() -> list[str]:
    """Every English message's literal parts of 6 characters or more whose German differs."""
    with open(i18n.LOCALE_DIR / "de" / "LC_MESSAGES" / "messages.po", "rb") as handle:
        catalog = read_po(handle, locale="de")
    phrases = []
    for m in catalog:
        if not m.id or m.string == m.id:
            continue
        for part in re.split(r"%\(\w+\)s", m.id):
            for piece in part.split("\n\n"):
                piece = piece.strip(" .:…")
                if len(piece) >= 6 and piece not in (m.string or ""):
                    phrases.append(piece)
    return phrases


_PAGE_TEXT = """() => [document.title, document.body.innerText,
  ...Array.from(document.querySelectorAll('[aria-label]')).map(e => e.getAttribute('aria-label')),
  ...Array.from(document.querySelectorAll('[title]')).map(e => e.getAttribute('title'))
].join('\\n')"""


def _no_english(page, phrases: list[str], where: str) -> None:  # noqa: ANN001
    text = page.evaluate(_PAGE_TEXT)
    found = [p for p in phrases if p in text]
    assert not found, f"{where}: English on a German page: {found}"
    assert page.evaluate("() => document.documentElement.lang") == "de"


def test_a_german_participant_walks_a_whole_study(
    live_server, open_page, screenshot, make_stimulus_set, session_factory,  # noqa: ANN001
) -> None:
    """A study in German (its texts and the catalogue's) of two blocks, a break, an instructed
    catch trial, answered through the done page at 1280x800 with a phone beside it for the
    first pages: no English string on any page, every page passes axe."""
    from app.auth import create_admin
    from app.experiments.studies import open_study
    from app.experiments.study_file import parse_study

    set_ids = [make_stimulus_set(n_levels=3) for _ in range(2)]
    text = tomli_w.dumps({
        "slug": "deutsch", "title": "Welcher Läufer wirkt am natürlichsten?", "language": "de",
        "texts": {"consent": "Sie sehen kurze Videos ohne Ton.",
                  "instructions": "Wählen Sie das natürlichste Video.",
                  "break": "Ruhen Sie sich kurz aus.", "end": "Herzlichen Dank für Ihre Hilfe."},
        "recruitment": {"completion_code": "DEUTSCH"},
        "sets": [{"name": n, "set": s} for n, s in zip("ab", set_ids, strict=True)],
        "blocks": [{"name": "eins", "trials": ["a", "b"], "break_after": True},
                   {"name": "zwei", "trials": ["b", "a"]}],
        "catch": [{"kind": "instructed", "every": 2}],
    })
    with session_factory() as session:
        admin = create_admin(session, "leitung", "a-long-enough-password")
        open_study(session, admin, parse_study(text), dict(zip("ab", set_ids, strict=True)))
        session.commit()
    phrases = _english_phrases()
    assert "Which video looks the most natural?" in phrases  # the check can fail
    base = live_server.url
    phone = open_page(phone=True).page
    phone.goto(f"{base}/e/deutsch?PROLIFIC_PID=de-phone")
    _no_english(phone, phrases, "consent page on a phone")
    screenshot(phone, "de-consent-390x844")
    record = open_page(viewport=DESKTOP_800)
    page = record.page
    page.goto(f"{base}/e/deutsch?PROLIFIC_PID=de-desk")
    _no_english(page, phrases, "consent page")
    assert_accessible(page, "German consent page")
    screenshot(page, "de-consent-1280x800")
    page.click("#consent-continue")  # not ticked: the error is German too
    page.wait_for_load_state()
    page.check("#agree")
    page.click("#consent-continue")
    page.wait_for_url(f"{base}/p/*")
    token = page.url.rsplit("/", 1)[-1]
    seen = set()
    for index in range(6):  # 4 main trials and 2 catch trials
        if page.locator("#break-title").count():
            _no_english(page, phrases, "break page")
            assert "Ruhen Sie sich kurz aus." in page.inner_text("main")
            assert_accessible(page, "German break page")
            screenshot(page, "de-break")
            seen.add("break")
            page.click("#continue")
            page.wait_for_url(f"{base}/p/{token}")
        wait_ready(page, 3)
        position = 0
        if page.locator("#catch-prompt").count():
            label = page.inner_text("#catch-prompt").rsplit(" ", 1)[-1].rstrip(".")
            position = int(page.get_attribute(f'.video-card[data-label="{label}"]',
                                              "data-position"))
            seen.add("catch")
        page.locator(f'.video-card[data-position="{position}"] button.play').click()
        page.check(f'input[name="choice"][value="{position}"]')
        _no_english(page, phrases, f"trial {index + 1}")
        if index == 0:
            assert_accessible(page, "German trial page")
            screenshot(page, "de-trial-1280x800")
        target = f"{base}/p/{token}/done" if index == 5 else f"{base}/p/{token}"
        with page.expect_navigation(url=target):
            page.click("#confirm")
    _no_english(page, phrases, "done page")
    assert "Herzlichen Dank für Ihre Hilfe." in page.inner_text("main")
    assert page.inner_text("#completion-code") == "DEUTSCH"
    assert_accessible(page, "German done page")
    screenshot(page, "de-done")
    assert seen == {"break", "catch"}
    assert record.console_errors == []


def test_the_comparison_and_rating_tasks_work_from_the_keyboard(
    live_server, open_page, make_stimulus_set, session_factory,  # noqa: ANN001
) -> None:
    """Consent, play together, a pair's pick, a ranking of three and a rating screen, each
    confirmed, with the keyboard alone (Tab, Space, Enter, the arrow keys and digits)."""
    from app.models import Response
    from tests.browser.test_tasks import _open as open_tasks

    set_ids = [make_stimulus_set(n_levels=3, width=160, height=120) for _ in range(2)]
    open_tasks(session_factory, set_ids)
    page = open_page(viewport=DESKTOP_800).page
    base = live_server.url
    page.goto(f"{base}/e/browser-tasks?PROLIFIC_PID=keys-tasks")
    _tab_to(page, "#agree")
    page.keyboard.press("Space")
    _tab_to(page, "#consent-continue")
    page.keyboard.press("Enter")
    page.wait_for_url(f"{base}/p/*")
    token = page.url.rsplit("/", 1)[-1]
    for _trial in range(5):  # 3 pairs, 1 triple, 1 rating screen
        task = page.get_attribute("#participation", "data-task")
        wait_ready(page, 2 if task == "ab" else 3)
        _tab_to(page, "#play-together")
        page.keyboard.press("Enter")
        page.wait_for_function("() => Array.from(document.querySelectorAll('.video-card video'))"
                               ".every(v => !v.paused)")
        if task == "ab":
            _tab_to(page, "input[name=choice]")  # a radio group: Tab enters, arrows move
            page.keyboard.press("ArrowRight")
            assert page.is_checked(".video-card:nth-child(2) input[name=choice]")
        elif task == "abc":
            for k in range(3):
                _tab_to(page, f".video-card:nth-child({k + 1}) select.rank")
                page.keyboard.type(str(k + 1))
            assert "Ranked: videos" in page.text_content("#selected-note")
        else:
            for k in range(3):
                _tab_to(page, f".video-card:nth-child({k + 1}) input.rating-input")
                page.keyboard.press("ArrowRight")  # from point 1 to point 2
                page.keyboard.press("Space")
        _tab_to(page, "#confirm")
        with page.expect_navigation(wait_until="load"):
            page.keyboard.press("Enter")
    assert page.url == f"{base}/p/{token}/done"
    with session_factory() as session:
        rows = list(session.scalars(select(Response).join(Participant).where(
            Participant.token == token)))
    assert sorted(r.kind for r in rows) == ["pick"] * 3 + ["rank"] + ["rating"] * 3
    assert {r.value for r in rows if r.kind == "rating"} == {2.0}
