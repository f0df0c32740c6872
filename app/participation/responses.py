"""The answers of comparison, rating, adjustment and detection trials (`ab`, `abc`, `rate`,
`adjust`, `detect`): what a trial's task asks, and its answer stored as response rows (a pick, a
ranking, or one rating per video, in one request; an adjustment's moves one request each, then
its final level). Like a choice, a retry of the same answer is acknowledged again and any other
second answer is refused (the first stands); the last answered trial completes the participant.
A detection trial's answer updates its run and stores the run's next trial
(`app.participation.detection`)."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db import as_utc, utcnow
from app.experiments.study_file import DEFAULT_LABELS
from app.models import Experiment, Participant, Response, StimulusSet, Trial
from app.participation import detection
from app.participation.errors import ChoiceConflictError, InvalidInputError, TimeLimitError
from app.participation.schemas import ResponseIn
from app.participation.switching import switch_table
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
    name: str  # ab | abc | rate | adjust | detect
    rank: bool = False
    scale_points: int = 7
    labels: tuple[str, ...] = DEFAULT_LABELS
    confirm_after_s: float = 0.0

    @property
    def answer(self) -> str:
        """The response kind the trial takes (an adjustment's final level; moves before it)."""
        if self.name == "rate":
            return "rating"
        if self.name == "adjust":
            return "adjust"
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
        labels=tuple(block.get("labels", DEFAULT_LABELS)),
        confirm_after_s=float(block.get("confirm_after_s") or 0.0))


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
    kinds = ("move", "adjust") if task.name == "adjust" else (task.answer,)
    if body.kind not in kinds:
        raise InvalidInputError(
            f"kind: {where} takes {' or '.join(kinds)}, got {body.kind}")
    shown = sorted(o.position for o in view.offered)
    unknown = [p for p in body.positions if p not in shown]
    if unknown:
        raise InvalidInputError(
            f"positions: {unknown[0]} is not one of the {len(shown)} videos shown ({where})")
    if body.kind != "rating" and body.values is not None:
        raise InvalidInputError(f"values: only a rating has values ({where} takes a {body.kind})")
    if body.kind in ("pick", "move", "adjust"):
        if len(body.positions) != 1:
            raise InvalidInputError(
                f"positions: a {body.kind} names one video, got {len(body.positions)} ({where})")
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
    earlier_rows = list(session.scalars(select(Response).where(
        Response.participant_id == participant.id,
        Response.client_response_id.in_([body.id, _rating_id(body.id, body.positions[0])]))))
    if earlier_rows:
        earlier = earlier_rows[0].trial_id
        rows = (earlier_rows if earlier_rows[0].kind in ("move", "adjust")
                else [r for r in stored_responses(session, earlier) if r.kind != "move"])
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
    moves = [r for r in stored if r.kind == "move"]
    answer = [r for r in stored if r.kind != "move"]
    if answer:
        if _same_answer(answer, body):
            return ResponseResult(answer, newly_stored=False, trial_index=view.index)
        raise ChoiceConflictError(
            f"an answer is already stored for trial {view.index}; the first answer stands")
    deadline = participant.deadline_at
    if deadline is not None and now > as_utc(deadline):
        raise TimeLimitError(TIME_UP)
    _check(view, task, body)
    rows = _rows(view, body, participant.id, now)
    if body.kind == "move":
        # Moves are numbered in arrival order; they leave the trial open.
        rows[0].item = len(moves) + 1
        session.add_all(rows)
        session.flush()
        return ResponseResult(rows, newly_stored=True, trial_index=view.index)
    if body.kind == "adjust" and task.confirm_after_s > 0:
        started = trial_started_at(session, participant, view.index)
        if started is not None and (now - started).total_seconds() < task.confirm_after_s:
            raise InvalidInputError(
                f"confirm_after_s: trial {view.index} can be confirmed {task.confirm_after_s:g} s "
                "after it starts; keep watching and try again")
    session.add_all(rows)
    mark_answered(session, participant, view.trial_id, now)
    if task.name == "detect":
        trial = session.get_one(Trial, view.trial_id)
        shown = max(o.level for o in view.offered)
        detection.after_answer(session, participant, experiment.study or {}, trial, shown,
                               rows[0].levels[0], experiment.label_base, now)
    return ResponseResult(rows, newly_stored=True, trial_index=view.index)


def trial_started_at(session: Session, participant: Participant, index: int
                     ) -> datetime | None:
    """When trial `index` became the current one: the previous trial's answer, or for the first
    trial the participant's assignment."""
    if index == 0:
        return as_utc(participant.assigned_at) if participant.assigned_at else None
    before = session.scalar(select(Trial.answered_at).where(
        Trial.participant_id == participant.id, Trial.index == index - 1))
    return as_utc(before) if before is not None else None


@dataclass(frozen=True)
class AdjustSetup:
    start_position: int
    fps: float
    cycle_times_s: dict[int, list[float]]  # per shown position (= level)


def adjust_setup(session: Session, media_dir: Path, view: TrialView) -> AdjustSetup:
    """An adjust trial's start position, its videos' frame rate and, per shown level, its
    whole-cycle times (the switch rule, `app.participation.switching`)."""
    start = session.get_one(Trial, view.trial_id).start_position
    manifest = session.get_one(StimulusSet, view.offered[0].set_id).manifest or {}
    return AdjustSetup(
        start_position=int(start or 0), fps=float(manifest.get("video", {}).get("fps", 30)),
        cycle_times_s=dict(switch_table(media_dir, manifest, view.offered)))
