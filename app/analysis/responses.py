"""A study's responses in long format: one row per pick, ranking or rating of its comparison and
rating trials, with the stimuli offered beside it, and each trial's clock drift (the largest gap
between its videos' clocks while they played together, from the page's `sync` events). The
bundle's responses.csv, the API's responses export and the scale analysis read the same rows.
Participants carry the pseudonymous ids of trials.csv."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterator
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.analysis import queries
from app.db import as_utc
from app.models import Experiment, Participant, Response, Stimulus, Trial, TrialStimulus, ViewEvent

# (column, frictionless type, meaning)
RESPONSE_FIELDS: tuple[tuple[str, str, str], ...] = (
    ("participant", "string", "pseudonymous participant id, as in trials.csv"),
    ("experiment_version", "integer", "the version of the study the participant saw"),
    ("block", "string", "the block's name in the study file"),
    ("trial_index", "integer", "the trial's position in the participant's sequence, from 0"),
    ("set", "string", "the set's name in the study file"),
    ("set_id", "string", "the stimulus set's id"),
    ("task", "string", "ab, abc, rate, adjust or detect"),
    ("kind", "string", "pick, rank (every offered video, most natural first), rating, move (an "
     "adjustment's step to a level; numbered in arrival order) or adjust (its final level)"),
    ("offered_positions", "string", "the screen positions offered, from 0, separated by spaces"),
    ("offered_levels", "string", "the levels at those positions"),
    ("offered_amplitudes_rad_p2p", "string", "the offered levels' noise amplitudes, rad "
     "peak-to-peak on the reference DOF"),
    ("positions", "string", "the answer's positions: a pick's one, a ranking's all (most "
     "natural first), a rating's rated one"),
    ("levels", "string", "the levels at the answer's positions"),
    ("value", "number", "a rating, 1 to scale_points (empty for picks and rankings)"),
    ("scale_points", "integer", "the rating scale's points (rate only)"),
    ("sync_drift_s", "number", "the trial's largest gap between its videos' clocks while they "
     "played together (empty: never played together)"),
    ("drift_flagged", "boolean", "sync_drift_s above the study's exclusions.max_sync_drift_s "
     "(such trials are left out of the scale analysis)"),
    ("client_ts_ms", "number", "the browser's clock at the answer, ms since the epoch"),
    ("answered_at", "datetime", "UTC time the answer was stored"),
    ("excluded", "boolean", "whether the study's exclusion rules exclude the participant"),
)
RESPONSE_COLUMNS = tuple(name for name, _type, _meaning in RESPONSE_FIELDS)


def sync_drift(session: Session, participant_ids: list[int]) -> dict[int, float]:
    """Per trial, the largest clock drift (s) its page reported."""
    out: dict[int, float] = {}
    for trial_id, details in session.execute(
        select(ViewEvent.trial_id, ViewEvent.details)
        .where(ViewEvent.participant_id.in_(participant_ids), ViewEvent.type == "sync",
               ViewEvent.trial_id.is_not(None))
    ):
        drift = (details or {}).get("drift_s")
        if isinstance(drift, int | float) and drift >= 0:
            out[int(trial_id)] = max(out.get(int(trial_id), 0.0), float(drift))
    return out


def drift_flagged(drift_s: float | None, max_drift_s: float | None) -> bool:
    return drift_s is not None and max_drift_s is not None and drift_s > max_drift_s


def _joined(values: list[Any]) -> str:
    return " ".join("" if v is None else f"{v:g}" if isinstance(v, float) else str(v)
                    for v in values)


def response_rows(session: Session, experiment: Experiment) -> Iterator[dict[str, Any]]:
    """One dict per response of every non-preview participant (RESPONSE_COLUMNS), in
    participant, trial and arrival order (a rating screen's rows by position)."""
    participants = list(session.scalars(
        select(Participant)
        .where(Participant.experiment_id == experiment.id, Participant.is_preview.is_(False))
        .order_by(Participant.id)))
    if not participants:
        return
    ids = [p.id for p in participants]
    number = {p.id: n for n, p in enumerate(participants, start=1)}
    by_id = {p.id: p for p in participants}
    plan = experiment.study or {}
    points = {b["name"]: int(b.get("scale_points", 7)) for b in plan.get("blocks", [])}
    max_drift = plan.get("max_sync_drift_s")
    excluded = queries.exclusions(session, experiment)
    drift = sync_drift(session, ids)
    offered: dict[int, list[tuple[int, Stimulus]]] = defaultdict(list)
    for ts, stim in session.execute(
        select(TrialStimulus, Stimulus)
        .join(Stimulus, Stimulus.id == TrialStimulus.stimulus_id)
        .join(Trial, Trial.id == TrialStimulus.trial_id)
        .where(Trial.participant_id.in_(ids), Trial.design != "pick_one")
        .order_by(TrialStimulus.trial_id, TrialStimulus.position)
    ):
        offered[ts.trial_id].append((ts.position, stim))
    for response, trial in session.execute(
        select(Response, Trial).join(Trial, Trial.id == Response.trial_id)
        .where(Response.participant_id.in_(ids))
        .order_by(Response.participant_id, Trial.index, Response.server_ts, Response.item)
    ):
        shown = offered[trial.id]
        participant = by_id[response.participant_id]
        trial_drift = drift.get(trial.id)
        yield {
            "participant": f"P{number[participant.id]:04d}",
            "experiment_version": participant.experiment_version,
            "block": trial.block,
            "trial_index": trial.index,
            "set": trial.set_name,
            "set_id": shown[0][1].set_id if shown else None,
            "task": trial.design,
            "kind": response.kind,
            "offered_positions": _joined([p for p, _s in shown]),
            "offered_levels": _joined([s.level for _p, s in shown]),
            "offered_amplitudes_rad_p2p": _joined([s.amplitude_rad_p2p for _p, s in shown]),
            "positions": _joined(list(response.positions)),
            "levels": _joined(list(response.levels)),
            "value": response.value,
            "scale_points": points.get(trial.block) if trial.design == "rate" else None,
            "sync_drift_s": trial_drift,
            "drift_flagged": drift_flagged(trial_drift, max_drift),
            "client_ts_ms": response.client_ts_ms,
            "answered_at": as_utc(response.server_ts).isoformat(),
            "excluded": participant.id in excluded,
        }
