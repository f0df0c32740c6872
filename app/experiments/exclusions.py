"""Exclusion rules: stated per experiment before data arrive, applied identically by the dashboard,
the API and the exports (all go through `evaluate`).

The facts per participant come from SQL (queries.participant_facts) over the view events the
participant's browser recorded; this module is pure. Event vocabulary used here (the participant
page's events, ViewEvent.type and ViewEvent.details):
  `ended` (stimulus_id set)                 -> a video watched to its end
  `ratechange` details.rate                 -> playback rate changed (any rate other than 1)
  `visibilitychange` details.state="hidden"   -> the tab was hidden; counted as "while a video
      played" when details.playing is true, or when the page did not say (details.playing absent)
  any event details.dropped_frames, details.total_frames (cumulative, getVideoPlaybackQuality)
  any event details.displayed_w against details.intended_w (CSS px against the experiment's
      display size), or details.native_w (the file's pixels) where a page did not report it
"""

from __future__ import annotations

from dataclasses import dataclass

from pydantic import BaseModel, Field


class ExclusionRules(BaseModel):
    """Which participants are excluded from the analysis. All off by default."""

    model_config = {"extra": "forbid"}

    require_all_ended: bool = Field(
        default=False, description="exclude unless every offered video was watched to its end"
    )
    max_dropped_frame_fraction: float | None = Field(
        default=None,
        ge=0.0,
        le=1.0,
        description="exclude when a video dropped more than this fraction of its frames",
    )
    exclude_rate_changed: bool = Field(
        default=False, description="exclude when the playback rate was changed from 1"
    )
    exclude_hidden_while_playing: bool = Field(
        default=False, description="exclude when the tab was hidden while a video played"
    )
    exclude_small_display: bool = Field(
        default=False, description="exclude when a video was displayed smaller than the "
        "experiment's display size"
    )

    @property
    def any_active(self) -> bool:
        return (
            self.require_all_ended
            or self.max_dropped_frame_fraction is not None
            or self.exclude_rate_changed
            or self.exclude_hidden_while_playing
            or self.exclude_small_display
        )

    @property
    def needs_events(self) -> bool:
        return self.any_active

    def describe(self) -> list[str]:
        out = []
        if self.require_all_ended:
            out.append("every offered video watched to its end")
        if self.max_dropped_frame_fraction is not None:
            out.append(f"at most {self.max_dropped_frame_fraction:.0%} of frames dropped")
        if self.exclude_rate_changed:
            out.append("playback rate never changed")
        if self.exclude_hidden_while_playing:
            out.append("tab never hidden while a video played")
        if self.exclude_small_display:
            out.append("no video displayed smaller than the display size")
        return out or ["none (every completed participant counts)"]


@dataclass(frozen=True)
class ParticipantFacts:
    participant_id: int
    n_offered: int = 0
    n_ended: int = 0
    max_dropped_fraction: float | None = None
    rate_changes: int = 0
    hidden_while_playing: int = 0
    min_display_ratio: float | None = None  # displayed width / native width, smallest seen
    condition_id: int | None = None
    level: int | None = None  # the level chosen


def evaluate(facts: ParticipantFacts, rules: ExclusionRules) -> list[str]:
    """The reasons this participant is excluded (empty: included)."""
    reasons: list[str] = []
    if rules.require_all_ended and facts.n_ended < facts.n_offered:
        reasons.append(f"watched {facts.n_ended} of {facts.n_offered} videos to the end")
    limit = rules.max_dropped_frame_fraction
    if (
        limit is not None
        and facts.max_dropped_fraction is not None
        and (facts.max_dropped_fraction > limit)
    ):
        reasons.append(f"dropped {facts.max_dropped_fraction:.1%} of frames (limit {limit:.1%})")
    if rules.exclude_rate_changed and facts.rate_changes > 0:
        reasons.append(f"playback rate changed ({facts.rate_changes} times)")
    if rules.exclude_hidden_while_playing and facts.hidden_while_playing > 0:
        reasons.append("tab hidden while a video played")
    if (
        rules.exclude_small_display
        and facts.min_display_ratio is not None
        and (facts.min_display_ratio < 1.0 - 1e-6)
    ):
        reasons.append(f"video displayed at {facts.min_display_ratio:.0%} of its size")
    return reasons
