"""A study's trials in long format: one row per trial (main and catch) of every participant, with
the offered levels in display order, the answer, its amplitude, the response time, plays per
video and the catch outcome. Participants appear under a pseudonymous id (`P` and a number within
the experiment, in enrolment order); Prolific ids stay in the database. The export's trials.csv
and the study analysis read the same rows."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterator
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.analysis import queries
from app.analysis.responses import drift_flagged, sync_drift
from app.db import as_utc
from app.models import (
    Choice,
    Experiment,
    Participant,
    Response,
    Stimulus,
    Trial,
    TrialStimulus,
    ViewEvent,
)

# (column, frictionless type, meaning)
TRIAL_FIELDS: tuple[tuple[str, str, str], ...] = (
    ("participant", "string", "pseudonymous participant id within this export (P0001, ...)"),
    ("experiment_version", "integer", "the version of the study the participant saw"),
    ("block", "string", "the block's name in the study file"),
    ("trial_index", "integer", "the trial's position in the participant's sequence, from 0"),
    ("kind", "string", "main, or catch (left out of the analysis rows)"),
    ("slot", "integer", "a main trial's slot in its block (a repeated set has its own slot)"),
    ("set", "string", "the set's name in the study file"),
    ("set_id", "string", "the stimulus set's id (its manifest is in manifests/)"),
    ("task", "string", "what the trial asked: pick_one, ab, abc or rate (a catch trial is "
     "pick_one)"),
    ("offered_levels", "string", "the levels offered, in display order, separated by spaces"),
    ("chosen_level", "integer", "pick_one: the level picked (empty when not answered, and for "
     "the other tasks, whose answers are in `answer` and responses.csv; a set's catch clip "
     "counts as level N)"),
    ("chosen_position", "integer", "the screen position picked, from 0"),
    ("chosen_label", "string", "the label the participant saw on the picked video"),
    ("amplitude_rad_p2p", "number", "the picked level's noise amplitude, rad peak-to-peak on "
     "the reference DOF"),
    ("amplitude_pct_p2p", "number", "the same as % of the reference DOF's nominal range"),
    ("response_time_s", "number", "seconds from the trial's first page event (or the previous "
     "answer) to the answer"),
    ("plays_per_video", "string", "play events per offered video, in display order"),
    ("catch_kind", "string", "a catch trial: instructed or generated; else empty"),
    ("catch_target_level", "integer", "an instructed catch trial: the level it asked for"),
    ("catch_passed", "boolean", "a catch trial: instructed, whether the asked video was picked; "
     "generated, whether the catch clip (level N) was not"),
    ("answer", "string", "the answer in levels: pick_one and picks the level picked; a "
     "ranking its levels, most natural first; ratings level:rating per video"),
    ("sync_drift_s", "number", "videos played together: the largest gap between their clocks "
     "(s); empty when they never played together"),
    ("drift_flagged", "boolean", "sync_drift_s above the study's exclusions.max_sync_drift_s"),
    ("answered_at", "datetime", "UTC time the answer was stored"),
    ("excluded", "boolean", "whether the study's exclusion rules exclude the participant"),
)
TRIAL_COLUMNS = tuple(name for name, _type, _meaning in TRIAL_FIELDS)


def _first_events(session: Session, participant_ids: list[int]) -> dict[int, Any]:
    """The first event's server time of each trial."""
    rows = session.execute(
        select(ViewEvent.trial_id, func.min(ViewEvent.server_ts))
        .where(ViewEvent.participant_id.in_(participant_ids), ViewEvent.trial_id.is_not(None))
        .group_by(ViewEvent.trial_id)
    ).all()
    return {int(t): ts for t, ts in rows}


def _plays(session: Session, participant_ids: list[int]) -> dict[tuple[int, int], int]:
    rows = session.execute(
        select(ViewEvent.trial_id, ViewEvent.stimulus_id, func.count(ViewEvent.id))
        .where(ViewEvent.participant_id.in_(participant_ids), ViewEvent.type == "play",
               ViewEvent.trial_id.is_not(None), ViewEvent.stimulus_id.is_not(None))
        .group_by(ViewEvent.trial_id, ViewEvent.stimulus_id)
    ).all()
    return {(int(t), int(s)): int(n) for t, s, n in rows}


def trial_rows(session: Session, experiment: Experiment) -> Iterator[dict[str, Any]]:
    """One dict per trial of every non-preview participant (TRIAL_COLUMNS), in participant then
    trial order."""
    participants = list(session.scalars(
        select(Participant)
        .where(Participant.experiment_id == experiment.id, Participant.is_preview.is_(False))
        .order_by(Participant.id)
    ))
    if not participants:
        return
    ids = [p.id for p in participants]
    excluded = queries.exclusions(session, experiment)
    first_event = _first_events(session, ids)
    plays = _plays(session, ids)
    offered: dict[int, list[tuple[TrialStimulus, Stimulus]]] = defaultdict(list)
    for ts, stim in session.execute(
        select(TrialStimulus, Stimulus)
        .join(Stimulus, Stimulus.id == TrialStimulus.stimulus_id)
        .join(Trial, Trial.id == TrialStimulus.trial_id)
        .where(Trial.participant_id.in_(ids))
        .order_by(TrialStimulus.trial_id, TrialStimulus.position)
    ):
        offered[ts.trial_id].append((ts, stim))
    choices = {c.trial_id: c for c in session.scalars(
        select(Choice).where(Choice.participant_id.in_(ids)))}
    answers: dict[int, list[Response]] = defaultdict(list)
    for r in session.scalars(select(Response).where(Response.participant_id.in_(ids))
                             .order_by(Response.trial_id, Response.item)):
        answers[r.trial_id].append(r)
    drift = sync_drift(session, ids)
    max_drift = (experiment.study or {}).get("max_sync_drift_s")
    trials_of: dict[int, list[Trial]] = defaultdict(list)
    for trial in session.scalars(select(Trial).where(Trial.participant_id.in_(ids))
                                 .order_by(Trial.participant_id, Trial.index)):
        trials_of[trial.participant_id].append(trial)
    for number, participant in enumerate(participants, start=1):
        previous = participant.consented_at
        for trial in trials_of[participant.id]:
            shown = offered[trial.id]
            by_position = {ts.position: stim for ts, stim in shown}
            choice = choices.get(trial.id)
            start = first_event.get(trial.id) or previous
            answered = choice.chosen_at if choice is not None else trial.answered_at
            rt = None
            if answered is not None and start is not None:
                rt = round((as_utc(answered) - as_utc(start)).total_seconds(), 3)
            target = None
            if trial.catch_kind == "instructed" and trial.catch_position is not None:
                target = by_position.get(trial.catch_position)
            passed = None
            if trial.kind == "catch" and choice is not None:
                # Instructed: the asked video; generated: anything but the catch clip.
                picked = choice.position == trial.catch_position
                passed = picked if trial.catch_kind == "instructed" else not picked
            chosen = by_position.get(choice.position) if choice is not None else None
            yield {
                "participant": f"P{number:04d}",
                "experiment_version": participant.experiment_version,
                "block": trial.block,
                "trial_index": trial.index,
                "kind": trial.kind,
                "slot": trial.slot,
                "set": trial.set_name,
                "set_id": shown[0][1].set_id if shown else None,
                "task": trial.design,
                "offered_levels": " ".join(str(stim.level) for _ts, stim in shown),
                "chosen_level": choice.level if choice else None,
                "chosen_position": choice.position if choice else None,
                "chosen_label": choice.shown_label if choice else None,
                "amplitude_rad_p2p": chosen.amplitude_rad_p2p if chosen else None,
                "amplitude_pct_p2p": chosen.amplitude_pct_p2p if chosen else None,
                "response_time_s": rt,
                "plays_per_video": " ".join(str(plays.get((trial.id, stim.id), 0))
                                            for _ts, stim in shown),
                "catch_kind": trial.catch_kind,
                "catch_target_level": target.level if target is not None else None,
                "catch_passed": passed,
                "answer": _answer(choice, answers.get(trial.id, [])),
                "sync_drift_s": drift.get(trial.id),
                "drift_flagged": drift_flagged(drift.get(trial.id), max_drift),
                "answered_at": as_utc(answered).isoformat() if answered else None,
                "excluded": participant.id in excluded,
            }
            if answered is not None:
                previous = answered


def _answer(choice: Choice | None, responses: list[Response]) -> str | None:
    if choice is not None:
        return str(choice.level)
    if not responses:
        return None
    if responses[0].kind == "rating":
        return " ".join(f"{r.levels[0]}:{r.value:g}" for r in responses if r.value is not None)
    return " ".join(str(k) for k in responses[0].levels)
