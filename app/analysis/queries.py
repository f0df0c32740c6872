"""SQL for the analysis: counts per (condition, level), per-participant facts for the exclusion
rules, the funnel, times to choose and views per video. Everything filters out preview
participants. Counting is done by the database (GROUP BY), so the cost of an analysis grows with
the number of conditions and levels, not of choices, except where exclusion rules need the events.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sqlalchemy import and_, case, distinct, func, literal, or_, select
from sqlalchemy.orm import Session

from app.experiments.exclusions import ExclusionRules, ParticipantFacts, evaluate
from app.models import (
    Arrival,
    Choice,
    Condition,
    Experiment,
    Participant,
    Stimulus,
    StimulusSet,
    Trial,
    ViewEvent,
)


@dataclass(frozen=True)
class ConditionInfo:
    id: int
    label: str
    set_id: str
    n_levels: int
    maximum_rad_p2p: float
    maximum_pct_p2p: float
    reference_dof: str
    reference_nominal_p2p_rad: float
    target_n: int
    active: bool


def condition_infos(session: Session, experiment_id: int) -> list[ConditionInfo]:
    rows = session.execute(
        select(Condition, StimulusSet)
        .join(StimulusSet, StimulusSet.id == Condition.stimulus_set_id)
        .where(Condition.experiment_id == experiment_id)
        .order_by(Condition.id)
    ).all()
    return [
        ConditionInfo(
            c.id,
            c.label or s.title or s.id,
            s.id,
            s.n_levels,
            s.maximum_rad_p2p,
            s.maximum_pct_p2p,
            s.reference_dof,
            s.reference_nominal_p2p_rad,
            c.target_n,
            c.active,
        )
        for c, s in rows
    ]


def _real(experiment_id: int):  # noqa: ANN202 - a SQL expression
    return and_(Participant.experiment_id == experiment_id, Participant.is_preview.is_(False))


@dataclass(frozen=True)
class Tally:
    """Counts per (condition, level), the participant totals and the histogram of times to
    choose (seconds rounded to MEDIAN_RESOLUTION_S), from one GROUP BY."""

    counts: dict[int, np.ndarray]
    consented: int
    chose: int
    time_hist: dict[float, int]


MEDIAN_RESOLUTION_S = 1.0


def _seconds_between(session: Session, start, end):  # noqa: ANN001, ANN202 - SQL expressions
    if session.get_bind().dialect.name == "sqlite":
        return (func.julianday(end) - func.julianday(start)) * literal(86400.0)
    return func.extract("epoch", end - start)


def tally(
    session: Session,
    experiment_id: int,
    n_levels_by_condition: dict[int, int],
    excluded_per_level: dict[tuple[int, int], int] | None = None,
) -> Tally:
    """counts[condition_id][level] over non-preview participants with a choice, minus the
    excluded ones (`excluded_per_level`, from exclusion_details); how many consented and
    chose (before exclusions); and the times from assignment
    to choice, binned. One scan of the experiment's participants (LEFT JOIN choices) serves all
    of it: at 100,000 choices each extra scan costs as much as the whole analysis is allowed."""
    out = {cid: np.zeros(n, dtype=np.int64) for cid, n in n_levels_by_condition.items()}
    bucket = func.round(
        _seconds_between(session, Participant.assigned_at, Choice.chosen_at) / MEDIAN_RESOLUTION_S
    ).label("b")
    rows = session.execute(
        select(
            Participant.condition_id,
            Choice.level,
            bucket,
            func.count(),
            func.count(Participant.consented_at),
        )
        .select_from(Participant)
        .outerjoin(Choice, Choice.participant_id == Participant.id)
        .where(_real(experiment_id))
        .group_by(Participant.condition_id, Choice.level, bucket)
    ).all()
    consented = chose = 0
    hist: dict[float, int] = {}
    for cid, level, b, n, n_consented in rows:
        consented += int(n_consented)
        if level is None:
            continue
        chose += int(n)
        if b is not None:
            key = float(b) * MEDIAN_RESOLUTION_S
            hist[key] = hist.get(key, 0) + int(n)
        if cid in out and 0 <= level < out[cid].size:
            out[cid][level] += int(n)
    for (cid, level), n in (excluded_per_level or {}).items():
        if cid in out and 0 <= level < out[cid].size:
            out[cid][level] -= n
    return Tally(out, consented, chose, hist)


def participant_facts(session: Session, experiment_id: int) -> dict[int, ParticipantFacts]:
    """Facts for the exclusion rules, for every non-preview participant with a choice.

    Offered videos: a `pick_one` trial offers every stimulus of the condition's set (the
    participant flow builds it so), so the count is the set's number of levels; this spares a
    scan of trial_stimuli (N rows per participant)."""
    chose = (
        select(Participant.id, Participant.condition_id, Choice.level)
        .join(Choice, Choice.participant_id == Participant.id)
        .where(_real(experiment_id))
    )
    n_levels = dict(
        session.execute(
            select(Condition.id, StimulusSet.n_levels)
            .join(StimulusSet, StimulusSet.id == Condition.stimulus_set_id)
            .where(Condition.experiment_id == experiment_id)
        ).all()
    )
    details = ViewEvent.details
    rate = details["rate"].as_float()
    dropped = details["dropped_frames"].as_float()
    total = details["total_frames"].as_float()
    shown_w = details["displayed_w"].as_float()
    # The size the page meant to show the video at: the experiment's display size where the page
    # reports it, else (pages before the display size existed) the file's own width.
    native_w = func.coalesce(details["intended_w"].as_float(), details["native_w"].as_float())
    is_ended = ViewEvent.type == "ended"
    rate_changed = and_(ViewEvent.type == "ratechange", or_(rate.is_(None), rate != 1.0))
    playing = details["playing"].as_boolean()
    hidden_playing = and_(
        ViewEvent.type == "visibilitychange",
        details["state"].as_string() == "hidden",
        or_(playing.is_(None), playing.is_(True)),
    )
    frac = case((total > 0, dropped / total), else_=None)
    ratio = case((native_w > 0, shown_w / native_w), else_=None)
    member = (
        select(literal(1))
        .where(Participant.id == ViewEvent.participant_id, _real(experiment_id))
        .exists()
    )
    rows = session.execute(
        select(
            ViewEvent.participant_id,
            func.count(distinct(case((is_ended, ViewEvent.stimulus_id), else_=None))),
            func.max(frac),
            func.sum(case((rate_changed, 1), else_=0)),
            func.sum(case((hidden_playing, 1), else_=0)),
            func.min(ratio),
        )
        .where(member)
        .group_by(ViewEvent.participant_id)
    ).all()
    by_pid = {r[0]: r for r in rows}
    out: dict[int, ParticipantFacts] = {}
    for pid, cid, level in session.execute(chose).all():
        r = by_pid.get(pid)
        out[pid] = ParticipantFacts(
            participant_id=pid,
            n_offered=int(n_levels.get(cid, 0)),
            n_ended=int(r[1]) if r else 0,
            max_dropped_fraction=float(r[2]) if r and r[2] is not None else None,
            rate_changes=int(r[3] or 0) if r else 0,
            hidden_while_playing=int(r[4] or 0) if r else 0,
            min_display_ratio=float(r[5]) if r and r[5] is not None else None,
            condition_id=cid,
            level=level,
        )
    return out


@dataclass(frozen=True)
class Excluded:
    reasons: dict[int, list[str]]  # participant id -> reasons
    per_level: dict[tuple[int, int], int]  # (condition id, level) -> excluded participants


def failed_catch_counts(session: Session, experiment_id: int) -> dict[int, int]:
    """Per study participant, the answered catch trials failed: an instructed one answered with
    another video than asked, a generated one answered with the catch clip."""
    picked = Choice.position == Trial.catch_position
    failed = or_(and_(Trial.catch_kind == "instructed", ~picked),
                 and_(Trial.catch_kind == "generated", picked))
    rows = session.execute(
        select(Trial.participant_id, func.count(Trial.id))
        .join(Choice, Choice.trial_id == Trial.id)
        .join(Participant, Participant.id == Trial.participant_id)
        .where(_real(experiment_id), Trial.kind == "catch", failed)
        .group_by(Trial.participant_id)
    ).all()
    return {int(pid): int(n) for pid, n in rows}


def exclusion_details(session: Session, experiment: Experiment) -> Excluded:
    rules = ExclusionRules.model_validate(experiment.exclusion_rules or {})
    max_failed = (experiment.study or {}).get("max_failed_catch")
    if not rules.any_active and max_failed is None:
        return Excluded({}, {})
    reasons: dict[int, list[str]] = {}
    per_level: dict[tuple[int, int], int] = {}
    if max_failed is not None:
        for pid, n in failed_catch_counts(session, experiment.id).items():
            if n > int(max_failed):
                reasons[pid] = [f"failed {n} catch trial(s), more than the {max_failed} allowed"]
    if not rules.any_active:
        return Excluded(reasons, per_level)
    for pid, facts in participant_facts(session, experiment.id).items():
        found = evaluate(facts, rules)
        if found:
            reasons[pid] = reasons.get(pid, []) + found
            if facts.condition_id is not None and facts.level is not None:
                key = (facts.condition_id, facts.level)
                per_level[key] = per_level.get(key, 0) + 1
    return Excluded(reasons, per_level)


def exclusions(session: Session, experiment: Experiment) -> dict[int, list[str]]:
    """participant id -> reasons, for the excluded participants only."""
    return exclusion_details(session, experiment).reasons


@dataclass(frozen=True)
class Funnel:
    arrived: int  # distinct browsers that saw the consent page (Arrival rows)
    consented: int
    watched: int  # played at least one video
    chose: int


def _experiment_events(experiment_id: int, event_type: str):  # noqa: ANN202 - a SQL query
    """The experiment's non-preview `event_type` events, driven from the events side (a
    correlated EXISTS per event), so an experiment without events costs nothing however many
    participants it has."""
    member = (
        select(literal(1))
        .where(Participant.id == ViewEvent.participant_id, _real(experiment_id))
        .exists()
    )
    return ViewEvent.type == event_type, member


def funnel(session: Session, experiment_id: int, t: Tally | None = None) -> Funnel:
    if t is None:
        t = tally(session, experiment_id, {})
    watched = session.scalar(
        select(func.count(distinct(ViewEvent.participant_id))).where(
            *_experiment_events(experiment_id, "play")
        )
    )
    arrived = session.scalar(
        select(func.count()).select_from(Arrival).where(Arrival.experiment_id == experiment_id)
    )
    return Funnel(int(arrived or 0), t.consented, int(watched or 0), t.chose)


def median_time_to_choose_s(
    session: Session, experiment_id: int, t: Tally | None = None
) -> float | None:
    """Median seconds from assignment to the choice over non-preview participants who chose
    (exclusions not applied: it describes the study, not the analysed sample), to the second:
    the median of the times rounded to MEDIAN_RESOLUTION_S, within half of it of the exact one.
    """
    if t is None:
        t = tally(session, experiment_id, {})
    if not t.time_hist:
        return None
    values = np.array(sorted(t.time_hist))
    counts = np.array([t.time_hist[v] for v in values], dtype=np.int64)
    n = int(counts.sum())
    cum = np.cumsum(counts)
    lo = values[int(np.searchsorted(cum, (n - 1) // 2 + 1))]
    hi = values[int(np.searchsorted(cum, n // 2 + 1))]
    return float((lo + hi) / 2.0)


def views_per_level(session: Session, experiment_id: int) -> dict[tuple[int, int], int]:
    """(condition id, level) -> number of `play` events."""
    rows = session.execute(
        select(ViewEvent.stimulus_id, func.count())
        .where(*_experiment_events(experiment_id, "play"), ViewEvent.stimulus_id.is_not(None))
        .group_by(ViewEvent.stimulus_id)
    ).all()
    if not rows:
        return {}
    level_of = dict(
        session.execute(
            select(Stimulus.id, Stimulus.level).where(Stimulus.id.in_([r[0] for r in rows]))
        ).all()
    )
    set_of = dict(
        session.execute(
            select(Stimulus.id, Stimulus.set_id).where(Stimulus.id.in_([r[0] for r in rows]))
        ).all()
    )
    condition_of = dict(
        session.execute(
            select(Condition.stimulus_set_id, Condition.id).where(
                Condition.experiment_id == experiment_id
            )
        ).all()
    )
    out: dict[tuple[int, int], int] = {}
    for stimulus_id, n in rows:
        cid = condition_of.get(set_of.get(stimulus_id))
        if cid is not None:
            key = (int(cid), int(level_of[stimulus_id]))
            out[key] = out.get(key, 0) + int(n)
    return out
