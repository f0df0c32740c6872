"""A participant's trial: what the choice page shows (the offered videos in their shown order),
the view events the browser sends (each stored once), and the one choice, which completes the
participant. Functions take a session and flush; the request's session dependency commits once.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from app.db import as_utc, dialect_insert, utcnow
from app.i18n import N_
from app.models import (
    Choice,
    Experiment,
    Participant,
    Stimulus,
    StimulusSet,
    Trial,
    TrialStimulus,
    ViewEvent,
)
from app.participation.assignment import token_looks_valid
from app.participation.errors import (
    ChoiceConflictError,
    InvalidInputError,
    ParticipantNotFoundError,
    TimeLimitError,
)
from app.participation.file_cache import OfferedFile
from app.participation.schemas import ChoiceIn, EventBatchIn


def lock_participant(session: Session, participant_id: int) -> None:
    session.execute(
        update(Participant)
        .where(Participant.id == participant_id)
        .values(status=Participant.status)
        .execution_options(synchronize_session=False)
    )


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
    index: int = 0
    count: int = 1  # the participant's trials in all
    block: str = ""
    kind: str = "main"
    catch_kind: str | None = None
    catch_position: int | None = None

    @property
    def catch_label(self) -> str | None:
        """The label an instructed catch trial asks the participant to pick."""
        if self.catch_position is None:
            return None
        return next((o.label for o in self.offered if o.position == self.catch_position), None)


def participant_by_token(session: Session, token: str) -> Participant:
    if not token_looks_valid(token):
        raise ParticipantNotFoundError("unknown participant token")
    participant = session.scalar(select(Participant).where(Participant.token == token))
    if participant is None:
        raise ParticipantNotFoundError("unknown participant token")
    return participant


def experiment_of(session: Session, participant: Participant) -> Experiment:
    return session.get_one(Experiment, participant.experiment_id)


def trial_count(session: Session, participant: Participant) -> int:
    return int(session.scalar(
        select(func.count(Trial.id)).where(Trial.participant_id == participant.id)) or 0)


def current_index(session: Session, participant: Participant) -> int | None:
    """The index of the participant's first trial not yet answered; None when all are."""
    return session.scalar(
        select(func.min(Trial.index))
        .where(Trial.participant_id == participant.id, Trial.answered_at.is_(None))
    )


def trial_view(session: Session, participant: Participant, index: int | None = None
               ) -> TrialView:
    """A trial of the participant and what it offers: trial `index`, or by default the first
    without a choice (the last trial once every one is answered)."""
    if index is None:
        index = current_index(session, participant)
    query = select(Trial).where(Trial.participant_id == participant.id)
    if index is None:
        trial = session.scalar(query.order_by(Trial.index.desc()).limit(1))
    else:
        trial = session.scalar(query.where(Trial.index == index))
    if trial is None:
        raise ParticipantNotFoundError(
            "this participant has no trial" if index is None else f"no trial {index}")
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
    return TrialView(trial.id, trial.design, offered, folder, index=trial.index,
                     count=trial_count(session, participant), block=trial.block,
                     kind=trial.kind, catch_kind=trial.catch_kind,
                     catch_position=trial.catch_position)


def trial_files(session: Session, token: str, index: int) -> dict[int, OfferedFile]:
    """Position -> the files trial `index` shows there, in one query (the participant API's
    most frequent call: a trial's page fetches each of its videos and posters). Its errors are
    trial_view's."""
    if not token_looks_valid(token):
        raise ParticipantNotFoundError("unknown participant token")
    rows = session.execute(
        select(TrialStimulus.position, Stimulus.set_id, Stimulus.video, Stimulus.poster)
        .join(Stimulus, Stimulus.id == TrialStimulus.stimulus_id)
        .join(Trial, Trial.id == TrialStimulus.trial_id)
        .join(Participant, Participant.id == Trial.participant_id)
        .where(Participant.token == token, Trial.index == index)
    ).all()
    if rows:
        return {int(pos): OfferedFile(set_id, video, poster)
                for pos, set_id, video, poster in rows}
    # Say which part is wrong, as trial_view would.
    trial_view(session, participant_by_token(session, token), index)
    raise ParticipantNotFoundError(f"no trial {index}")  # a trial always shows its videos


def files_of(view: TrialView) -> dict[int, OfferedFile]:
    return {o.position: OfferedFile(o.set_id, o.video, o.poster) for o in view.offered}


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
        dialect_insert(session)(ViewEvent)
        .values(rows)
        .on_conflict_do_nothing(index_elements=["participant_id", "client_event_id"])
        .returning(ViewEvent.client_event_id)
    )
    return len(session.execute(statement).all())


def record_events(
    session: Session, participant: Participant, batch: EventBatchIn, now: datetime | None = None
) -> EventsResult:
    """Store a batch of view events once each: an id already stored (a retry, a beacon after a
    failed fetch) is skipped, here and, for two copies racing, by the unique constraint."""
    now = now or utcnow()
    view = trial_view(session, participant, batch.trial_index)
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
        # A fact measured once (the refresh rate) is not erased by a batch sent before it was.
        known = {k: v for k, v in batch.client.items() if v is not None}
        participant.client_info = {**(participant.client_info or {}), **known}
    session.flush()
    received = len(batch.events)
    return EventsResult(received, stored, received - stored)


@dataclass(frozen=True)
class ChoiceResult:
    choice: Choice
    newly_stored: bool
    trial_index: int = 0


def record_choice(
    session: Session, participant: Participant, body: ChoiceIn, now: datetime | None = None
) -> ChoiceResult:
    """Store the one choice of a trial (the participant's current trial, or `body.trial_index`)
    and, after the last trial, complete the participant. A retry of the same client id returns
    the stored choice; any other second choice of a trial is a ChoiceConflictError and the first
    stands. A study's time limit refuses answers after it (TimeLimitError)."""
    now = now or utcnow()
    lock_participant(session, participant.id)
    session.refresh(participant)
    current = current_index(session, participant)
    index = body.trial_index
    if index is None:
        view = trial_view(session, participant)
    else:
        if current is not None and index > current:
            raise InvalidInputError(
                f"trial_index: trial {index} comes after the current trial {current}")
        view = trial_view(session, participant, index)
    existing = stored_choice(session, view.trial_id)
    if existing is not None:
        if existing.client_choice_id == body.id and existing.position == body.position:
            return ChoiceResult(existing, newly_stored=False, trial_index=view.index)
        raise ChoiceConflictError(
            f"a choice is already stored for this participant (label {existing.shown_label}); "
            "the first choice stands"
        )
    if view.design != "pick_one":
        raise InvalidInputError(
            f"trial {view.index} is a {view.design} trial: post its answer to "
            "/api/v1/participants/<token>/responses")
    deadline = participant.deadline_at
    if deadline is not None and now > as_utc(deadline):
        raise TimeLimitError(TIME_UP)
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
    mark_answered(session, participant, view.trial_id, now)
    return ChoiceResult(choice, newly_stored=True, trial_index=view.index)


def mark_answered(session: Session, participant: Participant, trial_id: int, now: datetime
                  ) -> None:
    """The trial's answer is stored whole: it is no longer current, and after the last trial
    the participant is complete."""
    session.get_one(Trial, trial_id).answered_at = now  # in the identity map: no query
    session.flush()
    if current_index(session, participant) is None:
        participant.status = "completed"
        participant.completed_at = now
        session.flush()


TIME_UP = N_("The time for this study has run out, so no more answers can be stored. Thank "
             "you for your time.")


def time_is_up(participant: Participant, now: datetime | None = None) -> bool:
    deadline = participant.deadline_at
    return (deadline is not None and participant.status != "completed"
            and (now or utcnow()) > as_utc(deadline))
