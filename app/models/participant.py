"""Participants and what they did: trials (an ordered list of offered stimuli), view events, the
one choice of a `pick_one` trial, and the responses (picks, ranks, ratings) of the comparison and
rating tasks."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import (
    Boolean,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    UniqueConstraint,
    func,
)
from sqlalchemy.orm import Mapped, mapped_column, relationship

from app.db import Base, utcnow
from app.models.types import JSONType, UTCDateTime

# A participant row is written at consent, when the condition is assigned in the same
# transaction; a visit that stops at the consent page is an Arrival only.
PARTICIPANT_STATUSES = ("assigned", "completed")


class Arrival(Base):
    """One real (non-preview) visitor's first view of an experiment's consent page: the top of the
    funnel. One row per browser per experiment, so reloads do not count twice."""

    __tablename__ = "arrivals"
    __table_args__ = (UniqueConstraint("experiment_id", "browser_key"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    experiment_id: Mapped[int] = mapped_column(
        ForeignKey("experiments.id", ondelete="CASCADE"), index=True
    )
    browser_key: Mapped[str] = mapped_column(String(64))
    prolific_pid: Mapped[str | None] = mapped_column(String(64), nullable=True)
    arrived_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class Participant(Base):
    __tablename__ = "participants"
    # One PROLIFIC_PID per experiment whatever its case (Prolific's IDs are case-insensitive):
    # the unique index on lower(prolific_pid) below the class; the exact-case constraint stays
    # from the first schema (migration 0006 says why).
    __table_args__ = (
        UniqueConstraint("experiment_id", "prolific_pid"),
        UniqueConstraint("experiment_id", "browser_key"),
        # The results' counts per condition read only this index.
        Index(
            "ix_participants_experiment_preview_condition",
            "experiment_id",
            "is_preview",
            "condition_id",
        ),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    token: Mapped[str] = mapped_column(String(64), unique=True)  # >= 128 bits, URL-safe
    experiment_id: Mapped[int] = mapped_column(
        ForeignKey("experiments.id", ondelete="CASCADE"), index=True
    )
    experiment_version: Mapped[int] = mapped_column(Integer)
    condition_id: Mapped[int | None] = mapped_column(
        ForeignKey("conditions.id", ondelete="SET NULL"), nullable=True, index=True
    )
    status: Mapped[str] = mapped_column(String(20), default="assigned")
    is_preview: Mapped[bool] = mapped_column(Boolean, default=False)
    prolific_pid: Mapped[str | None] = mapped_column(String(64), nullable=True, index=True)
    study_id: Mapped[str | None] = mapped_column(String(64), nullable=True)
    session_id: Mapped[str | None] = mapped_column(String(64), nullable=True)
    external_pid: Mapped[str | None] = mapped_column(String(64), nullable=True)
    browser_key: Mapped[str | None] = mapped_column(String(64), nullable=True, index=True)
    consent_version: Mapped[int | None] = mapped_column(Integer, nullable=True)
    user_agent: Mapped[str] = mapped_column(String(500), default="")
    client_info: Mapped[dict[str, Any]] = mapped_column(JSONType, default=dict)
    # The language of the pages this participant was shown (fixed at enrolment).
    language: Mapped[str | None] = mapped_column(String(16), nullable=True)
    # The browser's first view of the consent page (its Arrival), else the time of consent.
    arrived_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    consented_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    assigned_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    completed_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)

    # A study's time limit: no answer is stored after it (None: no limit).
    deadline_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    # The breaks a study participant has been through (block names), so a reload resumes after.
    breaks_done: Mapped[list[str]] = mapped_column(JSONType, default=list)

    trials: Mapped[list[Trial]] = relationship(
        back_populates="participant", lazy="raise", order_by="Trial.index"
    )


Index(
    "uq_participants_experiment_id_lower_prolific_pid",
    Participant.experiment_id,
    func.lower(Participant.prolific_pid),
    unique=True,
)


class ParticipantOrder(Base):
    """The counterbalancing row a study participant got in one block (least-filled first)."""

    __tablename__ = "participant_orders"
    __table_args__ = (UniqueConstraint("participant_id", "block"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    participant_id: Mapped[int] = mapped_column(
        ForeignKey("participants.id", ondelete="CASCADE"), index=True
    )
    experiment_id: Mapped[int] = mapped_column(
        ForeignKey("experiments.id", ondelete="CASCADE"), index=True
    )
    block: Mapped[str] = mapped_column(String(63))
    row: Mapped[int] = mapped_column(Integer)
    sequence: Mapped[list[int]] = mapped_column(JSONType, default=list)  # the slots in order


class Trial(Base):
    """One screen offered to a participant: `pick_one` offers the N stimuli of a set; `ab` and
    `abc` offer 2 or 3 of its levels; `rate` the levels of one screen of ratings."""

    __tablename__ = "trials"
    __table_args__ = (UniqueConstraint("participant_id", "index"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    participant_id: Mapped[int] = mapped_column(
        ForeignKey("participants.id", ondelete="CASCADE"), index=True
    )
    index: Mapped[int] = mapped_column(Integer, default=0)
    design: Mapped[str] = mapped_column(String(20))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    # A study's trial: its block, main or catch, the main trial's slot in its block, the study
    # file's name of its set; an instructed catch trial's position to pick. A single-trial
    # experiment's trial keeps the defaults.
    block: Mapped[str] = mapped_column(String(63), default="")
    kind: Mapped[str] = mapped_column(String(20), default="main")
    slot: Mapped[int | None] = mapped_column(Integer, nullable=True)
    set_name: Mapped[str] = mapped_column(String(63), default="")
    catch_kind: Mapped[str | None] = mapped_column(String(20), nullable=True)
    catch_position: Mapped[int | None] = mapped_column(Integer, nullable=True)
    # When the trial's answer was stored whole (its choice, or every response its task asks
    # for); None while it is open. The participant's current trial is the first still open.
    answered_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    # An adjustment trial's start: the shown position (= level) its video starts at.
    start_position: Mapped[int | None] = mapped_column(Integer, nullable=True)

    participant: Mapped[Participant] = relationship(back_populates="trials", lazy="raise")
    stimuli: Mapped[list[TrialStimulus]] = relationship(
        back_populates="trial", lazy="raise", order_by="TrialStimulus.position"
    )


class TrialStimulus(Base):
    """A stimulus offered in a trial, at a shown position with a shown label."""

    __tablename__ = "trial_stimuli"
    __table_args__ = (
        UniqueConstraint("trial_id", "position"),
        UniqueConstraint("trial_id", "stimulus_id"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trials.id", ondelete="CASCADE"), index=True)
    position: Mapped[int] = mapped_column(Integer)
    stimulus_id: Mapped[int] = mapped_column(ForeignKey("stimuli.id"))
    label: Mapped[str] = mapped_column(String(20))

    trial: Mapped[Trial] = relationship(back_populates="stimuli", lazy="raise")


class ViewEvent(Base):
    __tablename__ = "view_events"
    __table_args__ = (UniqueConstraint("participant_id", "client_event_id"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    participant_id: Mapped[int] = mapped_column(
        ForeignKey("participants.id", ondelete="CASCADE"), index=True
    )
    trial_id: Mapped[int | None] = mapped_column(
        ForeignKey("trials.id", ondelete="CASCADE"), nullable=True
    )
    stimulus_id: Mapped[int | None] = mapped_column(ForeignKey("stimuli.id"), nullable=True)
    client_event_id: Mapped[str] = mapped_column(String(64))
    type: Mapped[str] = mapped_column(String(30))
    media_time_s: Mapped[float | None] = mapped_column(Float, nullable=True)
    client_ts_ms: Mapped[float | None] = mapped_column(Float, nullable=True)
    server_ts: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    details: Mapped[dict[str, Any]] = mapped_column(JSONType, default=dict)


class Choice(Base):
    __tablename__ = "choices"
    __table_args__ = (
        # Counts per (condition, level) and the time to choose come from this index alone.
        Index("ix_choices_participant_level_chosen", "participant_id", "level", "chosen_at"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trials.id", ondelete="CASCADE"), unique=True)
    participant_id: Mapped[int] = mapped_column(
        ForeignKey("participants.id", ondelete="CASCADE"), index=True
    )
    stimulus_id: Mapped[int] = mapped_column(ForeignKey("stimuli.id"))
    level: Mapped[int] = mapped_column(Integer)
    position: Mapped[int] = mapped_column(Integer)
    shown_label: Mapped[str] = mapped_column(String(20))
    comment: Mapped[str] = mapped_column(Text, default="")
    client_choice_id: Mapped[str] = mapped_column(String(64))
    client_ts_ms: Mapped[float | None] = mapped_column(Float, nullable=True)
    chosen_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


RESPONSE_KINDS = ("pick", "rank", "rating")


class Response(Base):
    """One answer of a comparison or rating trial: a pick (`ab`, `abc`), a ranking of every
    offered video (`abc` with `rank`), or one video's rating (`rate`, one row per rated video).
    A trial's answer arrives in one request, whose client id makes a retry idempotent."""

    __tablename__ = "responses"
    __table_args__ = (
        UniqueConstraint("participant_id", "client_response_id"),
        # One pick or ranking per trial (item 0), one rating per rated position.
        UniqueConstraint("trial_id", "kind", "item"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trials.id", ondelete="CASCADE"), index=True)
    participant_id: Mapped[int] = mapped_column(
        ForeignKey("participants.id", ondelete="CASCADE"), index=True
    )
    kind: Mapped[str] = mapped_column(String(20))
    # rating: the rated position; pick and rank: 0.
    item: Mapped[int] = mapped_column(Integer, default=0)
    # Shown positions: a pick's [chosen]; a ranking's every position, most natural first; a
    # rating's [rated]. `levels` are the set levels at those positions, in the same order.
    positions: Mapped[list[int]] = mapped_column(JSONType, default=list)
    levels: Mapped[list[int]] = mapped_column(JSONType, default=list)
    value: Mapped[float | None] = mapped_column(Float, nullable=True)  # a rating, 1..points
    client_response_id: Mapped[str] = mapped_column(String(80))
    client_ts_ms: Mapped[float | None] = mapped_column(Float, nullable=True)
    server_ts: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class DetectionRun(Base):
    """One detection run of a participant (a `detect` block's slot): the adaptive method's state
    after the answers so far (QUEST+'s posterior, or the staircase's answers), the level its
    next trial shows, and the threshold estimate with its 95% interval (rad)."""

    __tablename__ = "detection_runs"
    __table_args__ = (UniqueConstraint("participant_id", "block", "slot"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    participant_id: Mapped[int] = mapped_column(
        ForeignKey("participants.id", ondelete="CASCADE"))
    block: Mapped[str] = mapped_column(String(63))
    slot: Mapped[int] = mapped_column(Integer)
    set_name: Mapped[str] = mapped_column(String(63))
    method: Mapped[str] = mapped_column(String(20))
    trials: Mapped[int] = mapped_column(Integer, default=0)  # answers so far
    next_level: Mapped[int] = mapped_column(Integer)
    threshold_rad: Mapped[float | None] = mapped_column(Float, nullable=True)
    ci_low_rad: Mapped[float | None] = mapped_column(Float, nullable=True)
    ci_high_rad: Mapped[float | None] = mapped_column(Float, nullable=True)
    state: Mapped[dict[str, Any]] = mapped_column(JSONType, default=dict)
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
