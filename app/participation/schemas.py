"""Request and response bodies of the participant API (`/api/v1/participants/{token}/...`).

Everything a participant's browser sends is untrusted: ids are short URL-safe strings, numbers are
finite, free-form details are small flat objects. A malformed body is a 422 naming the field.
"""

from __future__ import annotations

import json
import math
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

# The media events the issue asks for, plus the page's own milestones: `page_load` carries the
# environment, `video_loaded` / `video_load_failed` the whole-file fetch, `select` a radio choice
# before confirming, `visibilitychange` the page being hidden or shown.
EVENT_TYPES = (
    "page_load",
    "video_loaded",
    "video_load_failed",
    "play",
    "pause",
    "ended",
    "seek",
    "waiting",
    "ratechange",
    "visibilitychange",
    "select",
    # Videos played together (ab, abc, a rating screen): details.drift_s is the largest gap
    # between their clocks since the last sync event, details.loop the loop it closes.
    "sync",
    # An adjust trial's video switched level (position = the level now shown, media time where
    # it continues; details.from and from_time_s: the level and time it left).
    "switch",
)
EventType = Literal[
    "page_load",
    "video_loaded",
    "video_load_failed",
    "play",
    "pause",
    "ended",
    "seek",
    "waiting",
    "ratechange",
    "visibilitychange",
    "select",
    "sync",
    "switch",
]

CLIENT_ID_PATTERN = r"^[A-Za-z0-9_-]{8,64}$"
MAX_DETAILS_BYTES = 2048
MAX_COMMENT_CHARS = 5000


def _finite(value: float | None, name: str) -> float | None:
    if value is not None and not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number")
    return value


def _no_nul(value: str, name: str) -> str:
    # PostgreSQL cannot store NUL in text (nor unescape it from JSON): refuse it up front.
    if "\x00" in value:
        raise ValueError(f"{name} must not contain NUL characters")
    return value


def _small_flat(details: dict[str, Any]) -> dict[str, Any]:
    """Details are one level of scalars, at most MAX_DETAILS_BYTES of JSON: enough for sizes,
    frame counts and states, and no way to park large blobs in the database."""
    for key, value in details.items():
        _no_nul(key, "details keys")
        if isinstance(value, str):
            _no_nul(value, f"details.{key}")
        if len(key) > 40:
            raise ValueError(f"details key {key[:40]!r}... is longer than 40 characters")
        if value is not None and not isinstance(value, bool | int | float | str):
            raise ValueError(f"details.{key} must be a number, string, boolean or null")
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"details.{key} must be finite")
    if len(json.dumps(details)) > MAX_DETAILS_BYTES:
        raise ValueError(f"details must be at most {MAX_DETAILS_BYTES} bytes of JSON")
    return details


class EventIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    id: str = Field(pattern=CLIENT_ID_PATTERN, description="client-made id; a retry reuses it")
    type: EventType
    position: int | None = Field(
        default=None, ge=0, description="the video's shown position; null for page events"
    )
    media_time_s: float | None = Field(default=None, ge=0)
    client_ts_ms: float | None = Field(
        default=None, description="the browser's Date.now() in ms since the Unix epoch"
    )
    details: dict[str, Any] = Field(default_factory=dict)

    @field_validator("media_time_s")
    @classmethod
    def _media_time(cls, value: float | None) -> float | None:
        return _finite(value, "media_time_s")

    @field_validator("client_ts_ms")
    @classmethod
    def _client_ts(cls, value: float | None) -> float | None:
        return _finite(value, "client_ts_ms")

    @field_validator("details")
    @classmethod
    def _details(cls, value: dict[str, Any]) -> dict[str, Any]:
        return _small_flat(value)


class EventBatchIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    events: list[EventIn] = Field(min_length=1)
    trial_index: int | None = Field(
        default=None, ge=0, le=10_000,
        description="the trial the events belong to (default: the current trial)")
    client: dict[str, Any] | None = Field(
        default=None, description="the browser's environment (user agent, screen, pixel ratio)"
    )

    @field_validator("client")
    @classmethod
    def _client(cls, value: dict[str, Any] | None) -> dict[str, Any] | None:
        return None if value is None else _small_flat(value)


class EventBatchOut(BaseModel):
    received: int
    stored: int
    duplicates: int


class ChoiceIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    id: str = Field(pattern=CLIENT_ID_PATTERN, description="client-made id; a retry reuses it")
    position: int = Field(ge=0, description="the shown position of the chosen video")
    trial_index: int | None = Field(
        default=None, ge=0, le=10_000,
        description="the trial answered (default: the current trial); a retry names its trial")
    comment: str = Field(default="", max_length=MAX_COMMENT_CHARS)
    client_ts_ms: float | None = None

    @field_validator("comment")
    @classmethod
    def _comment(cls, value: str) -> str:
        return _no_nul(value, "comment")

    @field_validator("client_ts_ms")
    @classmethod
    def _client_ts(cls, value: float | None) -> float | None:
        return _finite(value, "client_ts_ms")


class ResponseIn(BaseModel):
    """A comparison or rating trial's whole answer: a pick (`ab`, `abc`, `detect`), a ranking of
    every shown position, most natural first (`abc` with ranks), or a rating of every video on
    the screen (`rate`: `values[i]` rates `positions[i]`). An `adjust` trial takes any number of
    moves (`move`: the position = level switched to) and then its final level (`adjust`)."""

    model_config = ConfigDict(extra="forbid")

    id: str = Field(pattern=CLIENT_ID_PATTERN, description="client-made id; a retry reuses it")
    kind: Literal["pick", "rank", "rating", "move", "adjust"]
    positions: list[int] = Field(min_length=1, max_length=12,
                                 description="shown positions (see the kinds above)")
    values: list[int] | None = Field(default=None, max_length=12,
                                     description="ratings, one per position (rate only)")
    trial_index: int | None = Field(
        default=None, ge=0, le=10_000,
        description="the trial answered (default: the current trial); a retry names its trial")
    client_ts_ms: float | None = None

    @field_validator("client_ts_ms")
    @classmethod
    def _client_ts(cls, value: float | None) -> float | None:
        return _finite(value, "client_ts_ms")


class ResponseOut(BaseModel):
    stored: bool
    kind: str
    positions: list[int]
    values: list[int] | None
    trial_index: int
    next_url: str = Field(description="where the page goes next: the next trial or the end")


class ChoiceOut(BaseModel):
    stored: bool
    position: int
    label: str
    done_url: str
    trial_index: int = 0
    next_url: str = Field(description="where the page goes next: the next trial or the end")


class StimulusOut(BaseModel):
    position: int
    label: str
    width: int
    height: int
    duration_s: float
    video_url: str
    poster_url: str


class SwitchOut(BaseModel):
    """Per shown position (= level) of an adjust trial, the video times (s) at which its gait
    phase passes each whole cycle: the page maps a switch's time to the same gait phase in the
    new level (identical lists on clip sets: the same frame index)."""
    position: int
    cycle_times_s: list[float]


class TaskOut(BaseModel):
    name: str = Field(description="ab, abc, rate, adjust or detect")
    answer: str = Field(description="the response kind the trial takes: pick, rank, rating or "
                        "adjust (after any number of moves)")
    scale_points: int | None = None
    labels: list[str] | None = None
    start_position: int | None = Field(default=None, description="adjust: the level shown first")
    confirm_after_s: float | None = Field(
        default=None, description="adjust: seconds from the trial's start before it can be "
        "confirmed")
    switch: list[SwitchOut] | None = Field(
        default=None, description="adjust: per level its whole-cycle times (the switch rule)")
    responses_url: str


class ParticipantStateOut(BaseModel):
    status: str
    design: str
    stimuli: list[StimulusOut]
    chosen_position: int | None
    done_url: str
    trial_index: int = 0
    trial_count: int = 1
    block: str = ""
    kind: str = "main"
    catch_label: str | None = Field(
        default=None, description="an instructed catch trial: the label the page asks for")
    task: TaskOut | None = Field(
        default=None, description="a comparison or rating trial: what it asks (pick_one: null)")

