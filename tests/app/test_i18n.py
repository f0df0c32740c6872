"""The participant pages' text comes from gettext catalogues: every marked string is in the
template and in every language's catalogue, and a page renders in its study's language."""

from __future__ import annotations

import shutil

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


def test_a_page_renders_in_its_studys_language(tmp_path, monkeypatch, client, session_factory,
                                              make_stimulus_set):
    from babel.messages.catalog import Catalog
    from babel.messages.pofile import write_po

    from tests.app.test_study_flow import _enroll, _open

    locale = tmp_path / "locale"
    shutil.copytree(i18n.LOCALE_DIR, locale)
    catalog = Catalog(locale="de", domain="messages")
    catalog.add("Confirm my choice", "Auswahl bestätigen")
    catalog.add("Trial %(k)s of %(n)s", "Durchgang %(k)s von %(n)s")
    catalog.add("Saving your choice…", "Ihre Auswahl wird gespeichert…")
    (locale / "de" / "LC_MESSAGES").mkdir(parents=True)
    with open(locale / "de" / "LC_MESSAGES" / "messages.po", "wb") as handle:
        write_po(handle, catalog)
    monkeypatch.setattr(i18n, "LOCALE_DIR", locale)
    i18n.translations.cache_clear()
    try:
        set_ids = [make_stimulus_set(n_levels=3) for _ in range(3)]
        slug = _open(session_factory, set_ids, language="de")
        token = _enroll(client, slug, "sprache")
        page = client.get(f"/p/{token}").text
        assert '<html lang="de">' in page
        assert "Auswahl bestätigen" in page and "Durchgang 1 von 10" in page
        assert "Ihre Auswahl wird gespeichert" in page  # the script's strings
        assert "Comment (optional)" in page  # untranslated: the English source text
    finally:
        i18n.translations.cache_clear()
