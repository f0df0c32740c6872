"""Experiment service: create, edit (with versions once opened), conditions, open and close,
the dashboard's listings of experiments, participants and the sets still to add, and deleting a
participant's data by Prolific PID. Services take a session and flush; the request's session
dependency commits.

Versioning rule: version 1 exists from creation. Until the experiment is first opened, edits
change the current version in place (only preview participants can have seen it). Once it has
been opened, any change to what participants see or how they are analysed (texts, design, order,
labels, conditions, exclusion rules, completion) makes a new version; participants record the
version they saw (Participant.experiment_version), and every version's snapshot is kept.
"""

from __future__ import annotations

import hashlib
from typing import Any, Literal

from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from app.auth import audit
from app.db import utcnow
from app.experiments.schemas import (
    SLUG_RE,
    VERSIONED_FIELDS,
    ConditionInput,
    ExperimentInput,
    ExperimentServiceError,
)
from app.models import (
    AdminUser,
    AuditLog,
    Choice,
    Condition,
    Experiment,
    ExperimentVersion,
    Participant,
    StimulusSet,
    Trial,
    TrialStimulus,
    ViewEvent,
)
from app.stimuli.service import list_sets

EXPERIMENT_ORDERS = {
    "id": Experiment.id,
    "newest": Experiment.created_at.desc(),
    "slug": Experiment.slug,
}


def get_experiment(session: Session, slug: str) -> Experiment | None:
    """The experiment, or None; a string that cannot be a slug never reaches the database
    (PostgreSQL refuses NUL characters with an error, which must not become a 500)."""
    if not isinstance(slug, str) or not SLUG_RE.match(slug):
        return None
    return session.scalar(select(Experiment).where(Experiment.slug == slug))


def list_experiments(
    session: Session, order: Literal["id", "newest", "slug"] = "id"
) -> list[Experiment]:
    """Every experiment: by id, newest first, or by slug."""
    return list(session.scalars(select(Experiment).order_by(EXPERIMENT_ORDERS[order])))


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


def condition_dicts(session: Session, experiment: Experiment) -> list[dict[str, Any]]:
    """The experiment's conditions as plain data (snapshots and the API)."""
    return [
        {
            "id": c.id,
            "stimulus_set_id": c.stimulus_set_id,
            "label": c.label,
            "target_n": c.target_n,
            "active": c.active,
        }
        for c in conditions_of(session, experiment)
    ]


def settings_of(experiment: Experiment) -> dict[str, Any]:
    """The experiment's editable settings (the versioned fields and the slug)."""
    data: dict[str, Any] = {name: getattr(experiment, name) for name in VERSIONED_FIELDS}
    data["slug"] = experiment.slug
    return data


def snapshot(session: Session, experiment: Experiment) -> dict[str, Any]:
    data = settings_of(experiment)
    data["conditions"] = condition_dicts(session, experiment)
    if experiment.study is not None:
        # A study's version freezes its file as written and the plan participants get.
        data["study_text"] = experiment.study_text
        data["study"] = experiment.study
    return data


def sets_to_add(session: Session, experiment: Experiment) -> list[StimulusSet]:
    """The imported sets that are not an active condition of the experiment, oldest first."""
    used = {c.stimulus_set_id for c in conditions_of(session, experiment) if c.active}
    return [s for s in list_sets(session) if s.id not in used]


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
    stimulus_set = session.get(StimulusSet, data.stimulus_set_id)
    if stimulus_set is None:
        raise ExperimentServiceError(
            f"stimulus_set_id: no imported stimulus set {data.stimulus_set_id!r}"
        )
    if not data.label.strip():
        data = data.model_copy(update={"label": default_condition_label(
            stimulus_set, {c.label for c in conditions_of(session, experiment)
                           if c.stimulus_set_id != data.stimulus_set_id})})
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


def default_condition_label(stimulus_set: StimulusSet, taken: set[str]) -> str:
    """A readable label for a condition the researcher did not label: the set's title (every
    set has one, from its request or the precompute's description), unique in the experiment."""
    base = (stimulus_set.title or f"{stimulus_set.source_name} {stimulus_set.noise_type} "
            f"seed {stimulus_set.seed}").strip()[:110]
    label, n = base, 2
    while label in taken:
        label, n = f"{base} ({n})", n + 1
    return label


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
    Prolific PID in any letter case, in every experiment: one action, logged. The log keeps a
    hash of the PID, not the PID, so the request can be evidenced without keeping the
    identifier."""
    pid = prolific_pid.strip()
    if not pid or len(pid) > 64 or "\x00" in pid:
        raise ExperimentServiceError("prolific_pid: give the participant's Prolific ID")
    ids = list(session.scalars(
        select(Participant.id).where(func.lower(Participant.prolific_pid) == pid.lower())))
    n = len(ids)
    if ids:
        # Children first, explicitly: SQLite enforces ON DELETE CASCADE only with foreign keys on,
        # and a bulk delete must not depend on the connection's pragmas.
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


def data_deletion_log(session: Session, limit: int = 50) -> list[AuditLog]:
    """The latest deletions of participant data (newest first)."""
    return list(
        session.scalars(
            select(AuditLog)
            .where(AuditLog.action == "participant_data_deleted")
            .order_by(AuditLog.id.desc())
            .limit(limit)
        )
    )


def chosen_counts(session: Session) -> dict[int, int]:
    """Experiment id -> choices of its non-preview participants (experiments without any are
    absent)."""
    return dict(
        session.execute(
            select(Participant.experiment_id, func.count(Choice.id))
            .join(Choice, Choice.participant_id == Participant.id)
            .where(Participant.is_preview.is_(False))
            .group_by(Participant.experiment_id)
        ).all()
    )


def participant_rows(
    session: Session,
    experiment: Experiment,
    excluded: dict[int, list[str]],
    *,
    only_excluded: bool = False,
    limit: int = 500,
) -> list[dict[str, Any]]:
    """The experiment's participants (previews included), newest first, each with their choice
    (or None) and their exclusion reasons from `excluded`; with `only_excluded`, those in
    `excluded` only."""
    query = (
        select(Participant, Choice)
        .outerjoin(Choice, Choice.participant_id == Participant.id)
        .where(Participant.experiment_id == experiment.id)
        .order_by(Participant.id.desc())
        .limit(limit)
    )
    if only_excluded:
        if not excluded:
            return []
        query = query.where(Participant.id.in_(list(excluded)[:limit]))
    return [
        {"p": p, "c": c, "reasons": excluded.get(p.id, [])}
        for p, c in session.execute(query).all()
    ]
