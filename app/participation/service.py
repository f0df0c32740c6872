"""The participant side's rules: who may take part, which condition they get, what they saw, what
they did. Functions take a session and flush; the request's session dependency commits once.

Assignment is atomic per experiment: `enroll` first takes a write lock on the experiment's row (a
no-op UPDATE: a row lock on PostgreSQL, the database write lock on SQLite, where the UPDATE is the
transaction's first statement so the busy timeout applies), and only then counts and inserts. Two
arrivals can therefore never both see the same counts.
"""

from __future__ import annotations

import hashlib
import re
import secrets
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta
from fractions import Fraction
from typing import Any

import numpy as np
from sqlalchemy import func, or_, select, update
from sqlalchemy.orm import Session

from app.db import utcnow
from app.models import (
    Arrival,
    Choice,
    Condition,
    Experiment,
    ExperimentVersion,
    Participant,
    Stimulus,
    StimulusSet,
    Trial,
    TrialStimulus,
    ViewEvent,
)
from app.participation.schemas import ChoiceIn, EventBatchIn

TOKEN_BYTES = 32  # 256 bits; the brief asks for at least 128
TOKEN_PATTERN = re.compile(r"^[A-Za-z0-9_-]{22,64}$")
# Prolific ids are 24 hex digits; other panels use similar opaque ids. Anything outside this set
# is refused rather than stored, so ids can be matched and exported safely.
EXTERNAL_ID_PATTERN = re.compile(r"^[A-Za-z0-9_.:@-]{1,64}$")
SUPPORTED_DESIGNS = ("pick_one",)
# Wider than the admin's slug rule on purpose: this only keeps junk away from the database.
SLUG_PATTERN = re.compile(r"^[A-Za-z0-9_-]{1,80}$")


class ParticipationError(ValueError):
    """A participant-side refusal with a message fit to show the participant."""

    status_code = 422


class ExperimentNotFoundError(ParticipationError):
    status_code = 404


class ExperimentClosedError(ParticipationError):
    status_code = 410


class StudyFullError(ParticipationError):
    status_code = 409


class AlreadyParticipatedError(ParticipationError):
    status_code = 409


class NotEligibleError(ParticipationError):
    status_code = 403


class ConsentChangedError(ParticipationError):
    status_code = 409


class UnsupportedDesignError(ParticipationError):
    status_code = 409


class ParticipantNotFoundError(ParticipationError):
    status_code = 404


class ChoiceConflictError(ParticipationError):
    status_code = 409


class InvalidInputError(ParticipationError):
    status_code = 422


@dataclass(frozen=True)
class Identity:
    """Who is arriving, as far as the URL, the browser cookie and the request tell."""

    prolific_pid: str | None = None
    study_id: str | None = None
    session_id: str | None = None
    external_pid: str | None = None
    browser_key: str | None = None
    user_agent: str = ""
    is_preview: bool = False


def clean_external_id(value: str | None, name: str) -> str | None:
    """An id from the URL: None when absent or blank; InvalidInputError naming the parameter
    when it is not a plain id of at most 64 characters."""
    if value is None or value.strip() == "":
        return None
    value = value.strip()
    if not EXTERNAL_ID_PATTERN.match(value):
        raise InvalidInputError(
            f"URL parameter {name} must be 1 to 64 letters, digits or the characters _ . : @ -"
        )
    return value


def new_token() -> str:
    return secrets.token_urlsafe(TOKEN_BYTES)


def token_looks_valid(token: str) -> bool:
    return bool(TOKEN_PATTERN.match(token))


# ----------------------------------------------------------------------------------------------
# Experiments and their texts


@dataclass(frozen=True)
class ConsentTexts:
    version: int
    consent_text: str
    instructions_text: str


def experiment_by_slug(session: Session, slug: str, *, preview: bool = False) -> Experiment:
    """The experiment participants join at /e/{slug}: open ones only, drafts too for previews."""
    # Only a plausible slug reaches the database (PostgreSQL refuses NUL characters outright).
    if not SLUG_PATTERN.match(slug):
        raise ExperimentNotFoundError("There is no study at this address.")
    experiment = session.scalar(select(Experiment).where(Experiment.slug == slug))
    if experiment is None or (experiment.status == "draft" and not preview):
        raise ExperimentNotFoundError("There is no study at this address.")
    if experiment.status == "closed" and not preview:
        raise ExperimentClosedError("This study is closed. Thank you for your interest.")
    return experiment


def consent_texts(session: Session, experiment: Experiment) -> ConsentTexts:
    """The texts of the experiment's current version: the frozen ExperimentVersion row when the
    experiment was opened (what every participant of that version saw), else the live texts."""
    frozen = session.scalar(
        select(ExperimentVersion).where(
            ExperimentVersion.experiment_id == experiment.id,
            ExperimentVersion.version == experiment.current_version,
        )
    )
    if frozen is not None:
        return ConsentTexts(frozen.version, frozen.consent_text, frozen.instructions_text)
    return ConsentTexts(
        experiment.current_version, experiment.consent_text, experiment.instructions_text
    )


# ----------------------------------------------------------------------------------------------
# Balanced assignment


@dataclass(frozen=True)
class ConditionLoad:
    condition_id: int
    taken: int  # completed + active (assigned within the timeout, not completed)
    target_n: int


def choose_condition(loads: Sequence[ConditionLoad], *, allow_full: bool = False) -> int | None:
    """The condition with the lowest taken / target among those not full; ties go to the lowest id.
    None when every condition is full (or none has a positive target). `allow_full` (previews,
    which never count) also considers full conditions."""
    best: tuple[Fraction, int] | None = None
    for load in loads:
        if load.target_n <= 0 or (load.taken >= load.target_n and not allow_full):
            continue
        key = (Fraction(load.taken, load.target_n), load.condition_id)
        if best is None or key < best:
            best = key
    return None if best is None else best[1]


def condition_loads(session: Session, experiment: Experiment, now: datetime) -> list[ConditionLoad]:
    """Completed plus active participants per active condition; previews never count."""
    active_since = now - timedelta(minutes=experiment.assignment_timeout_min)
    taken = (
        select(Participant.condition_id, func.count(Participant.id))
        .where(
            Participant.experiment_id == experiment.id,
            Participant.is_preview.is_(False),
            Participant.condition_id.is_not(None),
            or_(
                Participant.status == "completed",
                Participant.assigned_at >= active_since,
            ),
        )
        .group_by(Participant.condition_id)
    )
    counts = {cid: n for cid, n in session.execute(taken)}
    conditions = session.scalars(
        select(Condition)
        .where(Condition.experiment_id == experiment.id, Condition.active.is_(True))
        .order_by(Condition.id)
    )
    return [ConditionLoad(c.id, counts.get(c.id, 0), c.target_n) for c in conditions]


NOT_READY = "This study has no videos to show yet. Please try again later."
FULL = "This study is full. Thank you for your interest."


def check_room(session: Session, experiment: Experiment, now: datetime | None = None) -> None:
    """StudyFullError unless a new participant could be assigned now."""
    loads = condition_loads(session, experiment, now or utcnow())
    if not loads:
        raise StudyFullError(NOT_READY)
    if choose_condition(loads) is None:
        raise StudyFullError(FULL)


def is_full(session: Session, experiment: Experiment, now: datetime | None = None) -> bool:
    return choose_condition(condition_loads(session, experiment, now or utcnow())) is None


def _lock_experiment(session: Session, experiment_id: int) -> None:
    session.execute(
        update(Experiment)
        .where(Experiment.id == experiment_id)
        .values(current_version=Experiment.current_version)
        .execution_options(synchronize_session=False)
    )


def _lock_participant(session: Session, participant_id: int) -> None:
    session.execute(
        update(Participant)
        .where(Participant.id == participant_id)
        .values(status=Participant.status)
        .execution_options(synchronize_session=False)
    )


# ----------------------------------------------------------------------------------------------
# Repeat participation


def _identity_clauses(identity: Identity) -> list[Any]:
    clauses: list[Any] = []
    if identity.prolific_pid:
        clauses.append(Participant.prolific_pid == identity.prolific_pid)
    if identity.external_pid:
        clauses.append(Participant.external_pid == identity.external_pid)
    if identity.browser_key:
        clauses.append(Participant.browser_key == identity.browser_key)
    return clauses


def record_arrival(
    session: Session, experiment: Experiment, identity: Identity, now: datetime | None = None
) -> bool:
    """Record this browser's first view of the experiment's consent page, once per browser even
    for two requests racing; False for previews and requests without a browser key, which are
    not arrivals."""
    if identity.is_preview or not identity.browser_key:
        return False
    session.execute(
        _dialect_insert(session)(Arrival)
        .values(experiment_id=experiment.id, browser_key=identity.browser_key,
                prolific_pid=identity.prolific_pid, arrived_at=now or utcnow())
        .on_conflict_do_nothing(index_elements=["experiment_id", "browser_key"])
    )  # fmt: skip
    return True


def _arrived_at(session: Session, experiment: Experiment, browser_key: str) -> datetime | None:
    return session.scalar(
        select(Arrival.arrived_at).where(
            Arrival.experiment_id == experiment.id, Arrival.browser_key == browser_key
        )
    )


def existing_participant(
    session: Session, experiment: Experiment, identity: Identity
) -> Participant | None:
    """The participant this arrival already is, to resume; AlreadyParticipatedError when this
    person or browser has completed the experiment, or the browser holds someone else's session."""
    if identity.is_preview:
        return None
    clauses = _identity_clauses(identity)
    if not clauses:
        return None
    matches = list(
        session.scalars(
            select(Participant)
            .where(
                Participant.experiment_id == experiment.id,
                Participant.is_preview.is_(False),
                or_(*clauses),
            )
            .order_by(Participant.id)
        )
    )
    if not matches:
        return None
    if any(m.status == "completed" for m in matches):
        raise AlreadyParticipatedError("You have already taken part in this study. Thank you!")
    arriving = identity.prolific_pid or identity.external_pid
    for match in matches:
        known = match.prolific_pid or match.external_pid
        if arriving is None or known is None or known == arriving:
            return match
    # The browser holds an unfinished session of a different panel id: one browser, one person.
    raise AlreadyParticipatedError("This browser has already been used to take part in this study.")


def check_exclusions(session: Session, experiment: Experiment, identity: Identity) -> None:
    """NotEligibleError when this person or browser took part in an experiment listed in
    `exclude_experiments` (by slug): the paper used new subjects for every experiment."""
    slugs = [s for s in (experiment.exclude_experiments or []) if isinstance(s, str) and s]
    clauses = _identity_clauses(identity)
    if identity.is_preview or not slugs or not clauses:
        return
    earlier = session.scalar(
        select(func.count(Participant.id))
        .join(Experiment, Experiment.id == Participant.experiment_id)
        .where(
            Experiment.slug.in_(slugs),
            Experiment.id != experiment.id,
            Participant.is_preview.is_(False),
            or_(*clauses),
        )
    )
    if earlier:
        raise NotEligibleError(
            "You are not eligible for this study because you took part in a related one. "
            "Thank you for your interest."
        )


# ----------------------------------------------------------------------------------------------
# Enrolment


@dataclass(frozen=True)
class Enrolment:
    participant: Participant
    resumed: bool


def shown_order(n: int, display_order: str, token: str) -> list[int]:
    """Indices into the level-sorted stimuli, in the order shown. Shuffled orders come from a
    Generator seeded by the participant's token, so an order can be recomputed (it is also
    stored, in trial_stimuli)."""
    if display_order == "increasing":
        return list(range(n))
    if display_order == "shuffled":
        seed = int.from_bytes(hashlib.sha256(token.encode()).digest(), "big")
        rng = np.random.default_rng(np.random.SeedSequence(seed))
        return [int(i) for i in rng.permutation(n)]
    raise InvalidInputError(
        f"display_order must be 'increasing' or 'shuffled', not {display_order!r}"
    )


def enroll(
    session: Session,
    experiment: Experiment,
    identity: Identity,
    *,
    consent_version: int,
    now: datetime | None = None,
) -> Enrolment:
    """Consent given: resume the arrival's existing session, or create a participant assigned to
    the least-filled condition with its trial. Raises ConsentChangedError, AlreadyParticipatedError,
    NotEligibleError, StudyFullError or UnsupportedDesignError."""
    now = now or utcnow()
    if experiment.design not in SUPPORTED_DESIGNS:
        raise UnsupportedDesignError(
            f"This study uses the design {experiment.design!r}, which stridelab cannot run yet."
        )
    _lock_experiment(session, experiment.id)
    session.refresh(experiment)
    texts = consent_texts(session, experiment)
    if consent_version != texts.version:
        raise ConsentChangedError(
            "The consent text of this study has changed since you opened it; please read it again."
        )
    found = existing_participant(session, experiment, identity)
    if found is not None:
        return Enrolment(found, resumed=True)
    check_exclusions(session, experiment, identity)

    loads = condition_loads(session, experiment, now)
    condition_id = choose_condition(loads, allow_full=identity.is_preview)
    if condition_id is None:
        raise StudyFullError(FULL if loads else NOT_READY)
    condition = session.get_one(Condition, condition_id)
    stimuli = list(
        session.scalars(
            select(Stimulus)
            .where(Stimulus.set_id == condition.stimulus_set_id)
            .order_by(Stimulus.level)
        )
    )
    if not stimuli:
        raise StudyFullError(NOT_READY)

    token = new_token()
    # A POST without the GET before it (a resubmitted form, a cleared cookie) arrives here.
    arrived_at = now
    if record_arrival(session, experiment, identity, now):
        arrived_at = _arrived_at(session, experiment, str(identity.browser_key)) or now
    participant = Participant(
        token=token,
        experiment_id=experiment.id,
        experiment_version=texts.version,
        condition_id=condition.id,
        status="assigned",
        is_preview=identity.is_preview,
        # A preview must never block its researcher's browser from the real study.
        prolific_pid=None if identity.is_preview else identity.prolific_pid,
        study_id=identity.study_id,
        session_id=identity.session_id,
        external_pid=None if identity.is_preview else identity.external_pid,
        browser_key=None if identity.is_preview else identity.browser_key,
        consent_version=texts.version,
        user_agent=identity.user_agent[:500],
        client_info={},
        arrived_at=arrived_at,
        consented_at=now,
        assigned_at=now,
    )
    session.add(participant)
    session.flush()
    trial = Trial(participant_id=participant.id, index=0, design=experiment.design, created_at=now)
    session.add(trial)
    session.flush()
    base = experiment.label_base
    for position, index in enumerate(shown_order(len(stimuli), experiment.display_order, token)):
        session.add(
            TrialStimulus(
                trial_id=trial.id,
                position=position,
                stimulus_id=stimuli[index].id,
                label=str(position + base),
            )
        )
    session.flush()
    return Enrolment(participant, resumed=False)


# ----------------------------------------------------------------------------------------------
# The choice page's data


@dataclass(frozen=True)
class OfferedStimulus:
    position: int
    label: str
    stimulus_id: int
    level: int
    set_id: str
    video: str
    poster: str
    width: int
    height: int
    duration_s: float


@dataclass(frozen=True)
class TrialView:
    trial_id: int
    design: str
    offered: list[OfferedStimulus]
    folder: str


def participant_by_token(session: Session, token: str) -> Participant:
    if not token_looks_valid(token):
        raise ParticipantNotFoundError("unknown participant token")
    participant = session.scalar(select(Participant).where(Participant.token == token))
    if participant is None:
        raise ParticipantNotFoundError("unknown participant token")
    return participant


def trial_view(session: Session, participant: Participant) -> TrialView:
    trial = session.scalar(
        select(Trial).where(Trial.participant_id == participant.id).order_by(Trial.index).limit(1)
    )
    if trial is None:
        raise ParticipantNotFoundError("this participant has no trial")
    rows = session.execute(
        select(TrialStimulus, Stimulus, StimulusSet.folder)
        .join(Stimulus, Stimulus.id == TrialStimulus.stimulus_id)
        .join(StimulusSet, StimulusSet.id == Stimulus.set_id)
        .where(TrialStimulus.trial_id == trial.id)
        .order_by(TrialStimulus.position)
    ).all()
    offered = [
        OfferedStimulus(
            position=ts.position,
            label=ts.label,
            stimulus_id=s.id,
            level=s.level,
            set_id=s.set_id,
            video=s.video,
            poster=s.poster,
            width=s.width,
            height=s.height,
            duration_s=s.duration_s,
        )
        for ts, s, _folder in rows
    ]
    folder = rows[0][2] if rows else ""
    return TrialView(trial.id, trial.design, offered, folder)


def offered_at(view: TrialView, position: int) -> OfferedStimulus:
    for offered in view.offered:
        if offered.position == position:
            return offered
    raise InvalidInputError(
        f"position {position} is not one of the {len(view.offered)} videos shown"
    )


def stored_choice(session: Session, trial_id: int) -> Choice | None:
    return session.scalar(select(Choice).where(Choice.trial_id == trial_id))


def completion_code(experiment: Experiment, participant: Participant) -> str:
    """The experiment's code (Prolific's); without one, a per-participant reference derived from
    the token, so the participant still has something to quote."""
    if experiment.completion_code:
        return experiment.completion_code
    return hashlib.sha256(participant.token.encode()).hexdigest()[:10].upper()


# ----------------------------------------------------------------------------------------------
# Recording


@dataclass(frozen=True)
class EventsResult:
    received: int
    stored: int
    duplicates: int


def _insert_ignoring_duplicates(session: Session, rows: list[dict[str, Any]]) -> int:
    """Insert the rows, skipping any whose (participant, client id) is already stored, even by a
    concurrent request; returns how many were inserted."""
    statement = (
        _dialect_insert(session)(ViewEvent)
        .values(rows)
        .on_conflict_do_nothing(index_elements=["participant_id", "client_event_id"])
        .returning(ViewEvent.client_event_id)
    )
    return len(session.execute(statement).all())


def _dialect_insert(session: Session):  # noqa: ANN202 - the dialect's insert() construct
    """The backend's INSERT construct, which has ON CONFLICT DO NOTHING."""
    dialect = session.get_bind().dialect.name
    if dialect == "postgresql":
        from sqlalchemy.dialects.postgresql import insert
    elif dialect == "sqlite":
        from sqlalchemy.dialects.sqlite import insert
    else:  # pragma: no cover - stridelab supports these two
        raise RuntimeError(f"unsupported database dialect {dialect}")
    return insert


def record_events(
    session: Session, participant: Participant, batch: EventBatchIn, now: datetime | None = None
) -> EventsResult:
    """Store a batch of view events once each: an id already stored (a retry, a beacon after a
    failed fetch) is skipped, here and, for two copies racing, by the unique constraint."""
    now = now or utcnow()
    view = trial_view(session, participant)
    by_position = {o.position: o for o in view.offered}
    for event in batch.events:
        if event.position is not None and event.position not in by_position:
            raise InvalidInputError(
                f"event {event.id}: position {event.position} is not one of the "
                f"{len(by_position)} videos shown"
            )
    ids = [e.id for e in batch.events]
    already = set(
        session.scalars(
            select(ViewEvent.client_event_id).where(
                ViewEvent.participant_id == participant.id, ViewEvent.client_event_id.in_(ids)
            )
        )
    )
    rows: list[dict[str, Any]] = []
    seen: set[str] = set(already)
    for event in batch.events:
        if event.id in seen:
            continue
        seen.add(event.id)
        offered = by_position.get(event.position) if event.position is not None else None
        rows.append(
            {
                "participant_id": participant.id,
                "trial_id": view.trial_id,
                "stimulus_id": offered.stimulus_id if offered else None,
                "client_event_id": event.id,
                "type": event.type,
                "media_time_s": event.media_time_s,
                "client_ts_ms": event.client_ts_ms,
                "server_ts": now,
                "details": {**event.details, "position": event.position},
            }
        )
    stored = _insert_ignoring_duplicates(session, rows) if rows else 0
    if batch.client:
        participant.client_info = {**(participant.client_info or {}), **batch.client}
    session.flush()
    received = len(batch.events)
    return EventsResult(received, stored, received - stored)


@dataclass(frozen=True)
class ChoiceResult:
    choice: Choice
    newly_stored: bool


def record_choice(
    session: Session, participant: Participant, body: ChoiceIn, now: datetime | None = None
) -> ChoiceResult:
    """Store the one choice of the participant's trial and complete the participant. A retry of the
    same client id returns the stored choice; any other second choice is a ChoiceConflictError
    and the first stands."""
    now = now or utcnow()
    _lock_participant(session, participant.id)
    session.refresh(participant)
    view = trial_view(session, participant)
    existing = stored_choice(session, view.trial_id)
    if existing is not None:
        if existing.client_choice_id == body.id and existing.position == body.position:
            return ChoiceResult(existing, newly_stored=False)
        raise ChoiceConflictError(
            f"a choice is already stored for this participant (label {existing.shown_label}); "
            "the first choice stands"
        )
    offered = offered_at(view, body.position)
    choice = Choice(
        trial_id=view.trial_id,
        participant_id=participant.id,
        stimulus_id=offered.stimulus_id,
        level=offered.level,
        position=offered.position,
        shown_label=offered.label,
        comment=body.comment.strip(),
        client_choice_id=body.id,
        client_ts_ms=body.client_ts_ms,
        chosen_at=now,
    )
    session.add(choice)
    participant.status = "completed"
    participant.completed_at = now
    session.flush()
    return ChoiceResult(choice, newly_stored=True)
