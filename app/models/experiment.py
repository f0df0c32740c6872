"""Experiments, their frozen versions (texts and conditions as participants saw them), and their
conditions (the stimulus sets participants are balanced across)."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import Boolean, ForeignKey, Integer, String, Text, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column, relationship

from app.db import Base, utcnow
from app.models.types import JSONType, UTCDateTime

DESIGNS = ("pick_one", "ab", "abc", "rate")
DISPLAY_ORDERS = ("increasing", "shuffled")
STATUSES = ("draft", "open", "closed")


class Experiment(Base):
    __tablename__ = "experiments"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    slug: Mapped[str] = mapped_column(String(80), unique=True)
    title: Mapped[str] = mapped_column(String(200))
    design: Mapped[str] = mapped_column(String(20), default="pick_one")
    status: Mapped[str] = mapped_column(String(20), default="draft")
    display_order: Mapped[str] = mapped_column(String(20), default="increasing")
    label_base: Mapped[int] = mapped_column(Integer, default=0)  # 0..N-1 as in the paper, or 1..N
    assignment_timeout_min: Mapped[int] = mapped_column(Integer, default=30)
    completion_code: Mapped[str] = mapped_column(String(80), default="")
    redirect_url: Mapped[str] = mapped_column(String(500), default="")
    exclude_experiments: Mapped[list[str]] = mapped_column(JSONType, default=list)
    exclusion_rules: Mapped[dict[str, Any]] = mapped_column(JSONType, default=dict)
    consent_text: Mapped[str] = mapped_column(Text, default="")
    instructions_text: Mapped[str] = mapped_column(Text, default="")
    # Every participant sees every video at this size in CSS px (the export states it).
    display_width_px: Mapped[int] = mapped_column(Integer, default=480)
    display_height_px: Mapped[int] = mapped_column(Integer, default=360)
    # Refuse phones and windows too small for that size before consent (`participation.gate`).
    device_gate: Mapped[bool] = mapped_column(Boolean, default=False)
    # The participant pages' language; with browser_language the browser's preferred language
    # is used instead when the experiment has texts in it (`translations`: language -> texts).
    language: Mapped[str] = mapped_column(String(16), default="en")
    browser_language: Mapped[bool] = mapped_column(Boolean, default=False)
    translations: Mapped[dict[str, Any]] = mapped_column(JSONType, default=dict)
    current_version: Mapped[int] = mapped_column(Integer, default=1)
    # A study opened from a study file: the file as written, and its resolved plan (blocks with
    # their sets' ids, order tables, catch trials, time limit). None for a single-trial experiment.
    study_text: Mapped[str | None] = mapped_column(Text, nullable=True)
    study: Mapped[dict[str, Any] | None] = mapped_column(JSONType, nullable=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    opened_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    closed_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)

    conditions: Mapped[list[Condition]] = relationship(
        back_populates="experiment", lazy="raise", order_by="Condition.id"
    )
    versions: Mapped[list[ExperimentVersion]] = relationship(
        back_populates="experiment", lazy="raise", order_by="ExperimentVersion.version"
    )


class ExperimentVersion(Base):
    """What participants of one version saw: texts, settings and conditions, frozen at opening."""

    __tablename__ = "experiment_versions"
    __table_args__ = (UniqueConstraint("experiment_id", "version"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id", ondelete="CASCADE"))
    version: Mapped[int] = mapped_column(Integer)
    consent_text: Mapped[str] = mapped_column(Text)
    instructions_text: Mapped[str] = mapped_column(Text)
    snapshot: Mapped[dict[str, Any]] = mapped_column(JSONType)  # settings and conditions
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)

    experiment: Mapped[Experiment] = relationship(back_populates="versions", lazy="raise")


class Condition(Base):
    __tablename__ = "conditions"
    __table_args__ = (UniqueConstraint("experiment_id", "stimulus_set_id"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    experiment_id: Mapped[int] = mapped_column(
        ForeignKey("experiments.id", ondelete="CASCADE"), index=True
    )
    stimulus_set_id: Mapped[str] = mapped_column(ForeignKey("stimulus_sets.id"))
    label: Mapped[str] = mapped_column(String(120), default="")
    target_n: Mapped[int] = mapped_column(Integer, default=10)
    active: Mapped[bool] = mapped_column(Boolean, default=True)

    experiment: Mapped[Experiment] = relationship(back_populates="conditions", lazy="raise")
