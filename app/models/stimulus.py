"""Stimulus sets (one imported manifest) and their stimuli (one video per level)."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import Boolean, Float, ForeignKey, Integer, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column, relationship

from app.db import Base, utcnow
from app.models.types import JSONType, UTCDateTime


class StimulusSet(Base):
    __tablename__ = "stimulus_sets"

    id: Mapped[str] = mapped_column(String(16), primary_key=True)  # the manifest's set_id
    title: Mapped[str] = mapped_column(String(200), default="")
    source_kind: Mapped[str] = mapped_column(String(20))  # simulation | mocap
    source_name: Mapped[str] = mapped_column(String(200))  # runner name or clip name
    noise_type: Mapped[str] = mapped_column(String(40))
    injection: Mapped[str] = mapped_column(String(20))
    seed: Mapped[int] = mapped_column(Integer)
    n_levels: Mapped[int] = mapped_column(Integer)
    reference_dof: Mapped[str] = mapped_column(String(40))
    reference_nominal_p2p_rad: Mapped[float] = mapped_column(Float)
    maximum_rad_p2p: Mapped[float] = mapped_column(Float)
    maximum_pct_p2p: Mapped[float] = mapped_column(Float)
    manifest: Mapped[dict[str, Any]] = mapped_column(JSONType)
    manifest_sha256: Mapped[str] = mapped_column(String(64))
    folder: Mapped[str] = mapped_column(String(500))
    imported_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)

    stimuli: Mapped[list[Stimulus]] = relationship(
        back_populates="stimulus_set", lazy="raise", order_by="Stimulus.level"
    )


class Stimulus(Base):
    __tablename__ = "stimuli"
    __table_args__ = (UniqueConstraint("set_id", "level"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    set_id: Mapped[str] = mapped_column(
        ForeignKey("stimulus_sets.id", ondelete="CASCADE"), index=True
    )
    level: Mapped[int] = mapped_column(Integer)
    amplitude_rad_p2p: Mapped[float] = mapped_column(Float)
    amplitude_pct_p2p: Mapped[float] = mapped_column(Float)
    fraction_of_maximum: Mapped[float] = mapped_column(Float)
    fell: Mapped[bool] = mapped_column(Boolean, default=False)
    # The set's catch clip (a known-unnatural motion, `precompute --catch`): never a level.
    is_catch: Mapped[bool] = mapped_column(Boolean, default=False)
    video: Mapped[str] = mapped_column(String(300))
    video_sha256: Mapped[str] = mapped_column(String(64))
    poster: Mapped[str] = mapped_column(String(300))
    width: Mapped[int] = mapped_column(Integer)
    height: Mapped[int] = mapped_column(Integer)
    duration_s: Mapped[float] = mapped_column(Float)

    stimulus_set: Mapped[StimulusSet] = relationship(back_populates="stimuli", lazy="raise")
