"""Which language a participant page is in, and the researcher's texts in it.

An experiment has a main language (its own title and texts) and may give its texts in more
languages (`translations`). With `browser_language` a visitor whose browser prefers one of those
gets it; otherwise everyone gets the main language. A participant keeps the language of their
consent page for every later page (stored at enrolment). A translated text left empty falls
back to the main language's text of that field, so nothing the researcher wrote is lost; the
built-in texts come from the language's catalogue."""

from __future__ import annotations

from typing import Any

from app.i18n import available_languages, negotiate
from app.models import Experiment, Participant


def offered_languages(experiment: Experiment) -> tuple[str, ...]:
    extra = sorted(k for k in (experiment.translations or {}) if k in available_languages())
    return (experiment.language or "en", *[k for k in extra if k != experiment.language])


def page_language(experiment: Experiment, accept_language: str = "",
                  participant: Participant | None = None) -> str:
    if participant is not None and participant.language:
        return participant.language
    main = experiment.language or "en"
    if not experiment.browser_language:
        return main
    return negotiate(accept_language, offered_languages(experiment)) or main


def translated(translations: dict[str, Any] | None, language: str, field: str,
               main_text: str) -> str:
    """`field` of the texts in `language`, else the main language's text."""
    texts = (translations or {}).get(language) or {}
    return str(texts.get(field) or "") or main_text


def title_in(experiment: Experiment, language: str) -> str:
    return translated(experiment.translations, language, "title", experiment.title)


def study_text_in(experiment: Experiment, language: str, field: str) -> str:
    """A study's break or end text in `language` (the study plan holds them)."""
    study = experiment.study or {}
    main = str((study.get("texts") or {}).get(field) or "")
    return translated(study.get("translations"), language, field, main)
