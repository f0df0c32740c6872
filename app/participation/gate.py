"""The device gate (`experiments.device_gate`): a study that shows its videos at a fixed size
refuses phones, tablets and windows too small for two videos a row, before consent, with a page
that says why and what to do (instead of excluding those participants after their work).

The consent page's script checks the window and the pointer and fills the form's hidden fields;
the server checks them again when consent is given (and the user agent on both requests), so a
page without the script cannot pass. The minimum window is two videos of the display size side
by side with their cards' padding and borders, the gap between them and the page's margins,
plus a scroll bar; and one video's height with the instructions above it partly scrolled."""

from __future__ import annotations

from dataclasses import dataclass

from app.i18n import N_

# Two cards of (video + 2 x 12 px padding + 2 x 2 px border), a 16 px gap, 2 x 19 px page
# padding, a 16 px scroll bar, and some slack: 2 w + 130 (1090 px for 480-px videos).
CARD_CHROME_PX = 28
ROW_CHROME_PX = 74
EXTRA_HEIGHT_PX = 240  # the trial's legend, a card's title and buttons, the confirm row
PHONE_MARKERS = ("Mobi", "Android", "iPhone", "iPad", "iPod", "Silk/", "Kindle")

TITLE = N_("Please use a computer with a larger window")
PHONE = N_("This study shows its videos at a fixed size that does not fit a phone or a tablet. "
           "Please open the same link on a desktop or laptop computer.")
SMALL = N_("Your browser window is too small for this study's videos: it needs at least "
           "%(w)s × %(h)s pixels, and it is %(got_w)s × %(got_h)s. Please make the window "
           "larger, or use a larger screen, and reload the page.")
NO_FACTS = N_("This study needs JavaScript to check the size of your window. Please enable it "
              "and reload the page.")


def gate_minimum(display_w_px: int, display_h_px: int) -> tuple[int, int]:
    """The smallest window (CSS px) that shows two videos a row at the display size."""
    return (2 * (display_w_px + CARD_CHROME_PX) + ROW_CHROME_PX,
            display_h_px + EXTRA_HEIGHT_PX)


def is_phone_agent(user_agent: str) -> bool:
    return any(marker in user_agent for marker in PHONE_MARKERS)


@dataclass(frozen=True)
class GateFacts:
    """What the consent page's script measured."""

    window_w: int
    window_h: int
    touch_only: bool  # no fine pointer (mouse, trackpad) at all


def gate_facts(window_w: str | None, window_h: str | None, touch_only: str | None
               ) -> GateFacts | None:
    """The form's measured facts, or None when they are missing or not numbers."""
    try:
        w, h = int(window_w or ""), int(window_h or "")
    except ValueError:
        return None
    if not (0 < w < 100_000 and 0 < h < 100_000):
        return None
    return GateFacts(w, h, touch_only == "1")


@dataclass(frozen=True)
class Refusal:
    message: str  # a catalogue message (translated where shown)
    values: dict[str, int]


def refused_by_gate(display_w_px: int, display_h_px: int, user_agent: str,
                    facts: GateFacts | None, *, need_facts: bool) -> Refusal | None:
    """Why the gate refuses this visitor, or None. `need_facts`: consent is being given, so the
    script's measurements must be there (on the consent page's first view they cannot be)."""
    if is_phone_agent(user_agent):
        return Refusal(PHONE, {})
    if facts is None:
        return Refusal(NO_FACTS, {}) if need_facts else None
    if facts.touch_only:
        return Refusal(PHONE, {})
    min_w, min_h = gate_minimum(display_w_px, display_h_px)
    if facts.window_w < min_w or facts.window_h < min_h:
        return Refusal(SMALL, {"w": min_w, "h": min_h, "got_w": facts.window_w,
                               "got_h": facts.window_h})
    return None
