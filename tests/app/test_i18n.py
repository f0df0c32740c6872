"""The participant pages' text comes from gettext catalogues: every marked string is in the
template and in every language's catalogue, and a page renders in its study's language."""

from __future__ import annotations

from babel.messages.extract import extract_from_dir
from babel.messages.pofile import read_po

import app.i18n as i18n
from simulation.core.paths import REPO_DIR


def _extracted() -> set[str]:
    method_map = [("app/participation/**.py", "python"), ("app/i18n.py", "python"),
                  ("app/templates/participation/**.html", "jinja2"),
                  ("app/templates/base.html", "jinja2")]
    found = extract_from_dir(str(REPO_DIR), method_map, keywords={"N_": None, "_": None})
    return {message for _file, _line, message, _comments, _context in found}


def _catalog(path) -> set[str]:  # noqa: ANN001
    with open(path, "rb") as handle:
        return {m.id for m in read_po(handle) if m.id}


def test_every_marked_string_is_in_every_catalogue():
    marked = _extracted()
    assert "Confirm my choice" in marked and "Trial %(k)s of %(n)s" in marked
    assert i18n.JS_MESSAGES["saving"] in marked
    assert _catalog(i18n.LOCALE_DIR / "messages.pot") == marked, "run `make messages`"
    for language in i18n.available_languages():
        po = i18n.LOCALE_DIR / language / "LC_MESSAGES" / "messages.po"
        assert marked <= _catalog(po), f"{language}: run `make messages`"
    assert "en" in i18n.available_languages()


def test_german_is_complete_with_the_same_placeholders():
    """Every message has a German text, with exactly the English placeholders."""
    import re

    with open(i18n.LOCALE_DIR / "de" / "LC_MESSAGES" / "messages.po", "rb") as handle:
        catalog = read_po(handle, locale="de")
    messages = [m for m in catalog if m.id]
    assert len(messages) == len(_extracted())
    holders = re.compile(r"%\(\w+\)s")
    for m in messages:
        assert m.string and m.string.strip(), f"no German text for {m.id!r}"
        assert sorted(holders.findall(m.id)) == sorted(holders.findall(m.string)), m.id
        assert not m.fuzzy, m.id


def test_accept_language_is_read_by_preference():
    assert i18n.preferred_languages("de-CH, fr;q=0.9, en;q=0.8") == ["de", "fr", "en"]
    assert i18n.preferred_languages("en;q=0.5, de;q=0.9") == ["de", "en"]
    assert i18n.preferred_languages("de;q=0, en") == ["en"]
    assert i18n.preferred_languages("*;q=0.1, 1234, de;q=abc, fr") == ["fr"]
    assert i18n.preferred_languages("") == []
    assert i18n.negotiate("fr, de;q=0.8", ("en", "de")) == "de"
    assert i18n.negotiate("fr", ("en", "de")) is None


def test_a_page_renders_in_its_studys_language(client, session_factory, make_stimulus_set):
    from tests.app.test_study_flow import _enroll, _open

    set_ids = [make_stimulus_set(n_levels=3) for _ in range(3)]
    slug = _open(session_factory, set_ids, language="de")
    token = _enroll(client, slug, "sprache")
    page = client.get(f"/p/{token}").text
    assert '<html lang="de">' in page
    assert "Meine Auswahl bestätigen" in page and "Durchgang 1 von 10" in page
    assert "Ihre Auswahl wird gespeichert" in page  # the script's strings
    assert "Kommentar (freiwillig)" in page and "Comment (optional)" not in page


def test_the_browser_language_picks_among_the_studys_languages(client, session_factory,
                                                               make_stimulus_set):
    """With browser_language a browser preferring German gets the German texts (the
    researcher's and the catalogue's) from the consent page on, and keeps them on every later
    page whatever it sends then; others get the main language. An empty translated text falls
    back to the main language's."""
    from app.models import Participant
    from tests.app.test_participation_support import consent_form, token_of
    from tests.app.test_study_flow import _open

    set_ids = [make_stimulus_set(n_levels=3) for _ in range(3)]
    slug = _open(session_factory, set_ids, browser_language=True, translations={"de": {
        "title": "Welcher Läufer wirkt am natürlichsten?",
        "consent": "Sie sehen kurze Videos.", "instructions": "",
        "break": "Ruhen Sie sich aus.", "end": "Danke schön."}})
    german = {"Accept-Language": "de-DE,de;q=0.9,en;q=0.5"}
    client.cookies.clear()
    consent = client.get(f"/e/{slug}", headers=german)
    assert '<html lang="de">' in consent.text and "Sie sehen kurze Videos." in consent.text
    assert "Welcher Läufer wirkt am natürlichsten?" in consent.text
    assert "<title>Welcher Läufer" in consent.text
    assert "Einwilligung" in consent.text and "Consent</h2>" not in consent.text
    enrolled = client.post(f"/e/{slug}", data=consent_form(PROLIFIC_PID="de-1"), headers=german,
                           follow_redirects=False)
    token = token_of(enrolled.headers["location"])
    page = client.get(f"/p/{token}", headers={"Accept-Language": "en"}).text  # stays German
    assert '<html lang="de">' in page and "Pick one." in page  # instructions: the main text
    with session_factory() as session:
        assert session.query(Participant).filter_by(token=token).one().language == "de"
    client.cookies.clear()
    other = client.get(f"/e/{slug}", headers={"Accept-Language": "fr, en;q=0.4"})
    assert '<html lang="en">' in other.text and "You will watch short videos." in other.text


