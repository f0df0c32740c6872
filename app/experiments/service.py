"""Experiment service: create, edit (with versions once opened), conditions, open and close, and
deleting a participant's data by Prolific PID. Services take a session and flush; the request's
session dependency commits.

Versioning rule: version 1 exists from creation. Until the experiment is first opened, edits
change the current version in place (only preview participants can have seen it). Once it has
been opened, any change to what participants see or how they are analysed (texts, design, order,
labels, conditions, exclusion rules, completion) makes a new version; participants record the
version they saw (Participant.experiment_version), and every version's snapshot is kept.
"""

from __future__ import annotations

import hashlib
import re
from typing import Any

from pydantic import BaseModel, Field, ValidationError, field_validator
from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from app.admin.auth import audit
from app.analysis.exclusions import ExclusionRules
from app.db import utcnow
from app.models import (
    AdminUser,
    Condition,
    Experiment,
    ExperimentVersion,
    Participant,
    StimulusSet,
)
from app.models.experiment import DISPLAY_ORDERS

SLUG_RE = re.compile(r"^[a-z0-9][a-z0-9-]{0,78}[a-z0-9]$|^[a-z0-9]$")
# Path words under /admin/experiments/ that a slug would shadow.
RESERVED_SLUGS = frozenset({"new"})
# Designs the participant flow implements today; `ab` and `abc` exist in the model for later.
SUPPORTED_DESIGNS = ("pick_one",)


class ExperimentServiceError(ValueError):
    """A bad experiment operation; the message names the field."""


class ExperimentInput(BaseModel):
    """The editable settings of an experiment (forms and API alike)."""

    model_config = {"extra": "forbid"}

    title: str = Field(min_length=1, max_length=200)
    slug: str = Field(min_length=1, max_length=80)
    consent_text: str = Field(default="", max_length=50_000)
    instructions_text: str = Field(default="", max_length=50_000)
    design: str = "pick_one"
    display_order: str = "increasing"
    label_base: int = Field(default=0, ge=0, le=1)
    assignment_timeout_min: int = Field(default=30, ge=1, le=24 * 60)
    completion_code: str = Field(default="", max_length=80)
    redirect_url: str = Field(default="", max_length=500)
    exclude_experiments: list[str] = Field(default_factory=list)
    exclusion_rules: ExclusionRules = Field(default_factory=ExclusionRules)

    @field_validator("*", mode="before")
    @classmethod
    def _text(cls, value: Any, info: Any) -> Any:
        return _no_nul(value, info.field_name)

    @field_validator("slug")
    @classmethod
    def _slug(cls, value: str) -> str:
        if not SLUG_RE.match(value):
            raise ValueError("use lower-case letters, digits and hyphens (e.g. male-seed-1)")
        if value in RESERVED_SLUGS:
            raise ValueError(f"{value!r} is reserved; choose another slug")
        return value

    @field_validator("design")
    @classmethod
    def _design(cls, value: str) -> str:
        if value not in SUPPORTED_DESIGNS:
            raise ValueError(f"must be one of {', '.join(SUPPORTED_DESIGNS)}")
        return value

    @field_validator("display_order")
    @classmethod
    def _order(cls, value: str) -> str:
        if value not in DISPLAY_ORDERS:
            raise ValueError(f"must be one of {', '.join(DISPLAY_ORDERS)}")
        return value

    @field_validator("redirect_url")
    @classmethod
    def _redirect(cls, value: str) -> str:
        if value and not value.startswith("https://"):
            raise ValueError("must be empty or start with https://")
        return value

    @field_validator("exclude_experiments")
    @classmethod
    def _excluded(cls, value: list[str]) -> list[str]:
        for slug in value:
            if not SLUG_RE.match(slug):
                raise ValueError(f"{slug!r} is not an experiment slug")
        return sorted(set(value))


class ConditionInput(BaseModel):
    model_config = {"extra": "forbid"}

    stimulus_set_id: str = Field(pattern=r"^[0-9a-f]{16}$")
    label: str = Field(default="", max_length=120)
    target_n: int = Field(default=10, ge=1, le=100_000)

    @field_validator("*", mode="before")
    @classmethod
    def _text(cls, value: Any, info: Any) -> Any:
        return _no_nul(value, info.field_name)


def explain(exc: ValidationError) -> dict[str, str]:
    """Field name -> message, for forms and 422 bodies."""
    out: dict[str, str] = {}
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"]) or "input"
        out[loc] = err["msg"].removeprefix("Value error, ")
    return out


VERSIONED_FIELDS = (
    "title",
    "consent_text",
    "instructions_text",
    "design",
    "display_order",
    "label_base",
    "assignment_timeout_min",
    "completion_code",
    "redirect_url",
    "exclude_experiments",
    "exclusion_rules",
)


SET_ID_RE = re.compile(r"^[0-9a-f]{16}$")


def get_experiment(session: Session, slug: str) -> Experiment | None:
    """The experiment, or None; a string that cannot be a slug never reaches the database
    (PostgreSQL refuses NUL characters with an error, which must not become a 500)."""
    if not isinstance(slug, str) or not SLUG_RE.match(slug):
        return None
    return session.scalar(select(Experiment).where(Experiment.slug == slug))


def get_stimulus_set(session: Session, set_id: str) -> StimulusSet | None:
    if not isinstance(set_id, str) or not SET_ID_RE.match(set_id):
        return None
    return session.get(StimulusSet, set_id)


def _no_nul(value: Any, name: str) -> Any:
    """Text fields may not hold NUL characters (PostgreSQL cannot store them)."""
    if isinstance(value, str) and "\x00" in value:
        raise ValueError(f"{name} must not contain NUL characters")
    if isinstance(value, list):
        for item in value:
            _no_nul(item, name)
    return value


def conditions_of(session: Session, experiment: Experiment) -> list[Condition]:
    return list(
        session.scalars(
            select(Condition).where(Condition.experiment_id == experiment.id).order_by(Condition.id)
        )
    )


def versions_of(session: Session, experiment: Experiment) -> list[ExperimentVersion]:
    return list(
        session.scalars(
            select(ExperimentVersion)
            .where(ExperimentVersion.experiment_id == experiment.id)
            .order_by(ExperimentVersion.version)
        )
    )


def snapshot(session: Session, experiment: Experiment) -> dict[str, Any]:
    data: dict[str, Any] = {name: getattr(experiment, name) for name in VERSIONED_FIELDS}
    data["slug"] = experiment.slug
    data["conditions"] = [
        {
            "id": c.id,
            "stimulus_set_id": c.stimulus_set_id,
            "label": c.label,
            "target_n": c.target_n,
            "active": c.active,
        }
        for c in conditions_of(session, experiment)
    ]
    return data


def _write_version(session: Session, experiment: Experiment) -> None:
    """Make the current version's row match the experiment (in place or new)."""
    session.flush()
    row = session.scalar(
        select(ExperimentVersion).where(
            ExperimentVersion.experiment_id == experiment.id,
            ExperimentVersion.version == experiment.current_version,
        )
    )
    snap = snapshot(session, experiment)
    if row is None:
        row = ExperimentVersion(experiment_id=experiment.id, version=experiment.current_version)
        session.add(row)
    row.consent_text = experiment.consent_text
    row.instructions_text = experiment.instructions_text
    row.snapshot = snap
    session.flush()


def _begin_change(session: Session, experiment: Experiment) -> None:
    """Before a versioned change: once opened, the change goes into a new version."""
    if experiment.opened_at is not None:
        experiment.current_version += 1


def create_experiment(session: Session, admin: AdminUser, data: ExperimentInput) -> Experiment:
    if get_experiment(session, data.slug) is not None:
        raise ExperimentServiceError(f"slug: an experiment {data.slug!r} already exists")
    fields = data.model_dump()
    fields["exclusion_rules"] = data.exclusion_rules.model_dump()
    experiment = Experiment(status="draft", current_version=1, **fields)
    session.add(experiment)
    session.flush()
    _write_version(session, experiment)
    audit(session, admin.id, "experiment_created", {"slug": experiment.slug})
    return experiment


def update_experiment(
    session: Session, admin: AdminUser, experiment: Experiment, data: ExperimentInput
) -> bool:
    """Apply the edit; returns True when something changed. The slug cannot change (it is in
    every participant link already handed out)."""
    if data.slug != experiment.slug:
        raise ExperimentServiceError("slug: the slug of an existing experiment cannot change")
    new = data.model_dump()
    new["exclusion_rules"] = data.exclusion_rules.model_dump()
    changed = {k: v for k, v in new.items() if k != "slug" and getattr(experiment, k) != v}
    if not changed:
        return False
    _begin_change(session, experiment)
    for key, value in changed.items():
        setattr(experiment, key, value)
    _write_version(session, experiment)
    audit(
        session,
        admin.id,
        "experiment_edited",
        {"slug": experiment.slug, "version": experiment.current_version, "fields": sorted(changed)},
    )
    return True


def add_condition(
    session: Session, admin: AdminUser, experiment: Experiment, data: ConditionInput
) -> Condition:
    if session.get(StimulusSet, data.stimulus_set_id) is None:
        raise ExperimentServiceError(
            f"stimulus_set_id: no imported stimulus set {data.stimulus_set_id!r}"
        )
    existing = session.scalar(
        select(Condition).where(
            Condition.experiment_id == experiment.id,
            Condition.stimulus_set_id == data.stimulus_set_id,
        )
    )
    if existing is not None and existing.active:
        raise ExperimentServiceError("stimulus_set_id: this set is already a condition")
    _begin_change(session, experiment)
    if existing is not None:
        existing.active = True
        existing.label = data.label
        existing.target_n = data.target_n
        condition = existing
    else:
        condition = Condition(
            experiment_id=experiment.id,
            stimulus_set_id=data.stimulus_set_id,
            label=data.label,
            target_n=data.target_n,
            active=True,
        )
        session.add(condition)
    _write_version(session, experiment)
    audit(
        session,
        admin.id,
        "condition_added",
        {"slug": experiment.slug, "set_id": data.stimulus_set_id},
    )
    return condition


def set_condition_active(
    session: Session, admin: AdminUser, experiment: Experiment, condition_id: int, active: bool
) -> Condition:
    """Conditions are never deleted (participants point at them); they are deactivated."""
    condition = session.get(Condition, condition_id)
    if condition is None or condition.experiment_id != experiment.id:
        raise ExperimentServiceError(f"condition_id: no condition {condition_id} here")
    if condition.active != active:
        _begin_change(session, experiment)
        condition.active = active
        _write_version(session, experiment)
        audit(
            session,
            admin.id,
            "condition_active",
            {"slug": experiment.slug, "condition_id": condition_id, "active": active},
        )
    return condition


def open_experiment(session: Session, admin: AdminUser, experiment: Experiment) -> None:
    active = [c for c in conditions_of(session, experiment) if c.active]
    if not active:
        raise ExperimentServiceError("conditions: add at least one stimulus set before opening")
    if not experiment.consent_text.strip():
        raise ExperimentServiceError("consent_text: write the consent text before opening")
    experiment.status = "open"
    if experiment.opened_at is None:
        experiment.opened_at = utcnow()
    experiment.closed_at = None
    _write_version(session, experiment)
    audit(
        session,
        admin.id,
        "experiment_opened",
        {"slug": experiment.slug, "version": experiment.current_version},
    )


def close_experiment(session: Session, admin: AdminUser, experiment: Experiment) -> None:
    if experiment.status != "open":
        raise ExperimentServiceError("status: only an open experiment can be closed")
    experiment.status = "closed"
    experiment.closed_at = utcnow()
    audit(session, admin.id, "experiment_closed", {"slug": experiment.slug})


def prolific_link(base_url: str, slug: str) -> str:
    """The study URL to paste into Prolific (its placeholders are filled in by Prolific)."""
    return (
        f"{base_url}/e/{slug}?PROLIFIC_PID={{{{%PROLIFIC_PID%}}}}"
        "&STUDY_ID={{%STUDY_ID%}}&SESSION_ID={{%SESSION_ID%}}"
    )


def delete_participant_data(session: Session, admin: AdminUser, prolific_pid: str) -> int:
    """Delete every participant row (and by cascade their trials, events and choices) with this
    Prolific PID, in every experiment: one action, logged. The log keeps a hash of the PID, not
    the PID, so the request can be evidenced without keeping the identifier."""
    pid = prolific_pid.strip()
    if not pid or len(pid) > 64 or "\x00" in pid:
        raise ExperimentServiceError("prolific_pid: give the participant's Prolific ID")
    ids = list(session.scalars(select(Participant.id).where(Participant.prolific_pid == pid)))
    n = len(ids)
    if ids:
        # Children first, explicitly: SQLite enforces ON DELETE CASCADE only with foreign keys on,
        # and a bulk delete must not depend on the connection's pragmas.
        from app.models import Choice, Trial, TrialStimulus, ViewEvent

        trial_ids = select(Trial.id).where(Trial.participant_id.in_(ids))
        session.execute(delete(Choice).where(Choice.participant_id.in_(ids)))
        session.execute(delete(ViewEvent).where(ViewEvent.participant_id.in_(ids)))
        session.execute(delete(TrialStimulus).where(TrialStimulus.trial_id.in_(trial_ids)))
        session.execute(delete(Trial).where(Trial.participant_id.in_(ids)))
        session.execute(delete(Participant).where(Participant.id.in_(ids)))
    audit(
        session,
        admin.id,
        "participant_data_deleted",
        {"pid_sha256": hashlib.sha256(pid.encode()).hexdigest(), "participants": n},
    )
    session.flush()
    return n


def participant_counts(session: Session, experiment: Experiment) -> dict[str, int]:
    rows = session.execute(
        select(Participant.is_preview, func.count())
        .where(Participant.experiment_id == experiment.id)
        .group_by(Participant.is_preview)
    ).all()
    out = {"participants": 0, "preview": 0}
    for is_preview, n in rows:
        out["preview" if is_preview else "participants"] += int(n)
    return out
