"""The answers of comparison and rating trials (`ab`, `abc`, `rate`): what a trial's task asks,
and its whole answer stored in one request as response rows (a pick, a ranking, or one rating per
video). Like a choice, a retry of the same answer is acknowledged again and any other second
answer is refused (the first stands); the last answered trial completes the participant."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db import as_utc, utcnow
from app.experiments.study_file import DEFAULT_LABELS
from app.models import Experiment, Participant, Response, Trial
from app.participation.errors import ChoiceConflictError, InvalidInputError, TimeLimitError
from app.participation.schemas import ResponseIn
from app.participation.trials import (
    TIME_UP,
    TrialView,
    current_index,
    lock_participant,
    mark_answered,
    trial_view,
)


@dataclass(frozen=True)
class TaskOptions:
    """What a comparison or rating trial asks, from its block in the study plan."""
    name: str  # ab | abc | rate
    rank: bool = False
    scale_points: int = 7
    labels: tuple[str, ...] = DEFAULT_LABELS

    @property
    def answer(self) -> str:
        """The response kind the trial takes."""
        if self.name == "rate":
            return "rating"
        return "rank" if self.rank else "pick"


def task_options(experiment: Experiment, view: TrialView) -> TaskOptions | None:
    """The trial's task, or None for a pick_one trial (answered by a choice)."""
    if view.design == "pick_one":
        return None
    block = next((b for b in (experiment.study or {}).get("blocks", [])
                  if b["name"] == view.block), {})
    return TaskOptions(
        name=view.design, rank=bool(block.get("rank", False)),
        scale_points=int(block.get("scale_points", 7)),
        labels=tuple(block.get("labels", DEFAULT_LABELS)))


@dataclass(frozen=True)
class ResponseResult:
    rows: list[Response]
    newly_stored: bool
    trial_index: int


def stored_responses(session: Session, trial_id: int) -> list[Response]:
    return list(session.scalars(
        select(Response).where(Response.trial_id == trial_id).order_by(Response.item)))


def _rating_id(client_id: str, position: int) -> str:
    # "." is outside the client id alphabet, so a rating row's id never equals a client's id.
    return f"{client_id}.{position}"


def _same_answer(rows: list[Response], body: ResponseIn) -> bool:
    if any(r.kind != body.kind for r in rows):
        return False
    if body.kind == "rating":
        values = body.values or []
        asked = {_rating_id(body.id, p): (p, float(v))
                 for p, v in zip(body.positions, values, strict=False)}
        return {r.client_response_id: (r.item, r.value) for r in rows} == asked
    return (len(rows) == 1 and rows[0].client_response_id == body.id
            and list(rows[0].positions) == list(body.positions))


def _check(view: TrialView, task: TaskOptions, body: ResponseIn) -> None:
    """The answer fits the trial: its kind, its positions, its ratings; else InvalidInputError
    naming the field."""
    where = f"trial {view.index} ({task.name})"
    if body.kind != task.answer:
        raise InvalidInputError(f"kind: {where} takes a {task.answer}, got {body.kind}")
    shown = sorted(o.position for o in view.offered)
    unknown = [p for p in body.positions if p not in shown]
    if unknown:
        raise InvalidInputError(
            f"positions: {unknown[0]} is not one of the {len(shown)} videos shown ({where})")
    if body.kind != "rating" and body.values is not None:
        raise InvalidInputError(f"values: only a rating has values ({where} takes a {body.kind})")
    if body.kind == "pick":
        if len(body.positions) != 1:
            raise InvalidInputError(
                f"positions: a pick names one video, got {len(body.positions)} ({where})")
        return
    if sorted(body.positions) != shown:
        what = "rank" if body.kind == "rank" else "rate"
        raise InvalidInputError(
            f"positions: {what} every video shown once ({shown}), got {body.positions} ({where})")
    if body.kind == "rating":
        values = body.values
        if values is None or len(values) != len(body.positions):
            raise InvalidInputError(
                f"values: one rating per position ({len(body.positions)}), got "
                f"{0 if values is None else len(values)} ({where})")
        bad = [v for v in values if not 1 <= v <= task.scale_points]
        if bad:
            raise InvalidInputError(
                f"values: ratings are 1 to {task.scale_points}, got {bad[0]} ({where})")


def _rows(view: TrialView, body: ResponseIn, participant_id: int, now: datetime
          ) -> list[Response]:
    level_at = {o.position: o.level for o in view.offered}
    common = {"trial_id": view.trial_id, "participant_id": participant_id, "kind": body.kind,
              "client_ts_ms": body.client_ts_ms, "server_ts": now}
    if body.kind == "rating":
        return [Response(item=p, positions=[p], levels=[level_at[p]], value=float(v),
                         client_response_id=_rating_id(body.id, p), **common)
                for p, v in zip(body.positions, body.values or [], strict=True)]
    return [Response(item=0, positions=list(body.positions),
                     levels=[level_at[p] for p in body.positions], value=None,
                     client_response_id=body.id, **common)]


def record_response(session: Session, participant: Participant, experiment: Experiment,
                    body: ResponseIn, now: datetime | None = None) -> ResponseResult:
    """Store a comparison or rating trial's answer (the current trial, or `body.trial_index`)
    and, after the last trial, complete the participant."""
    now = now or utcnow()
    lock_participant(session, participant.id)
    session.refresh(participant)
    # A retry names the answer by its id, whichever trial is current now.
    earlier = session.scalar(select(Response.trial_id).where(
        Response.participant_id == participant.id,
        Response.client_response_id.in_([body.id, _rating_id(body.id, body.positions[0])])))
    if earlier is not None:
        rows = stored_responses(session, earlier)
        index = session.get_one(Trial, earlier).index
        if _same_answer(rows, body) and body.trial_index in (None, index):
            return ResponseResult(rows, newly_stored=False, trial_index=index)
        raise ChoiceConflictError(
            f"id: {body.id!r} already answered trial {index} differently; the first answer "
            "stands")
    current = current_index(session, participant)
    index = body.trial_index
    if index is not None and current is not None and index > current:
        raise InvalidInputError(
            f"trial_index: trial {index} comes after the current trial {current}")
    view = trial_view(session, participant, index)
    task = task_options(experiment, view)
    if task is None:
        raise InvalidInputError(
            f"trial {view.index} asks for one choice (pick_one): post it to "
            "/api/v1/participants/<token>/choice")
    stored = stored_responses(session, view.trial_id)
    if stored:
        if _same_answer(stored, body):
            return ResponseResult(stored, newly_stored=False, trial_index=view.index)
        raise ChoiceConflictError(
            f"an answer is already stored for trial {view.index}; the first answer stands")
    deadline = participant.deadline_at
    if deadline is not None and now > as_utc(deadline):
        raise TimeLimitError(TIME_UP)
    _check(view, task, body)
    rows = _rows(view, body, participant.id, now)
    session.add_all(rows)
    mark_answered(session, participant, view.trial_id, now)
    return ResponseResult(rows, newly_stored=True, trial_index=view.index)
