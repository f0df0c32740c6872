"""Participant-facing text through gettext message catalogues (`app/locale/<language>/
LC_MESSAGES/messages.po`, template `app/locale/messages.pot`, kept current by `make messages`
and checked by a test). Catalogues are read with Babel at first use; a language without one, or a
message it does not translate, falls back to the English source text.

Python messages shown to participants are marked with `N_` where they are defined and
translated with `gettext_for(language)` where they are shown; templates call `_` from their
context; the participant page's script gets its strings from `js_strings`."""

from __future__ import annotations

import gettext
import io
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path

from babel.messages.mofile import write_mo
from babel.messages.pofile import read_po

LOCALE_DIR = Path(__file__).resolve().parent / "locale"
DOMAIN = "messages"
DEFAULT_LANGUAGE = "en"


def N_(message: str) -> str:  # noqa: N802 - the gettext convention's name
    """Mark a message for extraction; it is translated where it is shown."""
    return message


def available_languages() -> tuple[str, ...]:
    """The languages with a catalogue."""
    found = LOCALE_DIR.glob(f"*/LC_MESSAGES/{DOMAIN}.po")
    return tuple(sorted(p.parent.parent.name for p in found))


@lru_cache(maxsize=16)
def translations(language: str) -> gettext.NullTranslations:
    po = LOCALE_DIR / language / "LC_MESSAGES" / f"{DOMAIN}.po"
    if not po.is_file():
        return gettext.NullTranslations()
    with po.open("rb") as handle:
        catalog = read_po(handle, locale=language, domain=DOMAIN)
    compiled = io.BytesIO()
    write_mo(compiled, catalog)
    compiled.seek(0)
    return gettext.GNUTranslations(compiled)


def gettext_for(language: str | None) -> Callable[[str], str]:
    return translations(language or DEFAULT_LANGUAGE).gettext


# The participant page's script's strings, by key (translated into the page's language).
JS_MESSAGES: dict[str, str] = {
    "play": N_("Play"),
    "pause": N_("Pause"),
    "play_again": N_("Play again"),
    "loading": N_("Loading"),
    "retrying": N_("Retrying…"),
    "load_failed": N_("Could not load this video. Please reload the page."),
    "ready": N_("Ready"),
    "select_first": N_("Select the video that looks the most natural first."),
    "selected": N_("Selected: video"),
    "saving": N_("Saving your choice…"),
    "stored": N_("Your choice is stored."),
    "stored_before": N_("A choice was already stored for you; the first one stands."),
    "not_saved": N_("Your choice could not be saved:"),
    "error": N_("error"),
    "offline": N_("Could not reach the server; trying again…"),
    "play_together": N_("Play together"),
    "pause_together": N_("Pause"),
    "pick_first_ab": N_("Select the video that looks more natural first."),
    "rank_first": N_("Give each video a different rank first."),
    "rate_first": N_("Rate every video first."),
    "ranked": N_("Ranked: videos"),
    "rated": N_("Rated: all videos."),
    "saving_answer": N_("Saving your answer…"),
    "stored_answer": N_("Your answer is stored."),
    "stored_answer_before": N_("An answer was already stored for you; the first one stands."),
    "answer_not_saved": N_("Your answer could not be saved:"),
    "pick_first_detect": N_("Select the video that has noise added first."),
    "adjust_ready": N_("Confirm when the runner looks the most natural."),
    "adjust_wait": N_("Watch and adjust; you can confirm in a moment."),
    "adjust_loaded": N_("Settings loaded:"),
    "adjust_order": N_("The settings nearest the start load first; the others follow while you "
                       "watch."),
    "adjust_all_loaded": N_("All settings are loaded."),
    "adjust_loading": N_("Loading this setting…"),
}


def js_strings(language: str | None) -> dict[str, str]:
    _ = gettext_for(language)
    return {key: _(message) for key, message in JS_MESSAGES.items()}


def preferred_languages(accept_language: str) -> list[str]:
    """The primary language tags of an Accept-Language header, most preferred first (by q, then
    by order); q=0 and malformed entries are left out."""
    ranked: list[tuple[float, int, str]] = []
    for order, part in enumerate(accept_language.split(",")[:32]):
        tag, _sep, params = part.strip().partition(";")
        primary = tag.strip().split("-")[0].lower()
        if not primary.isalpha() or len(primary) > 8:
            continue
        q = 1.0
        for param in params.split(";"):
            name, _eq, raw = param.strip().partition("=")
            if name.strip().lower() == "q":
                try:
                    q = float(raw)
                except ValueError:
                    q = -1.0
        if 0.0 < q <= 1.0:
            ranked.append((-q, order, primary))
    seen: list[str] = []
    for _q, _order, primary in sorted(ranked):
        if primary not in seen:
            seen.append(primary)
    return seen


def negotiate(accept_language: str, offered: tuple[str, ...]) -> str | None:
    """The browser's most preferred language among `offered`, or None."""
    for language in preferred_languages(accept_language):
        if language in offered:
            return language
    return None
