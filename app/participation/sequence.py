"""A study participant's trial sequence: per block the least-filled counterbalancing row (or a
seeded random order), main trials in that order, catch trials inserted after ordering, each trial
with its videos in a shown order of its own. Built once at enrolment and stored (trials,
trial_stimuli, participant_orders), so a reload, a resume and an export all see the same."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import func, or_, select
from sqlalchemy.orm import Session

from app.experiments.orders import random_order
from app.experiments.pair_schedules import screens
from app.models import Experiment, Participant, ParticipantOrder, Stimulus, Trial, TrialStimulus
from app.participation.detection import start_runs
from app.participation.draws import token_rng


def shown_positions(n: int, display_order: str, token: str, trial_index: int) -> list[int]:
    """Indices into a set's level-sorted stimuli in the order a trial shows them."""
    if display_order == "increasing":
        return list(range(n))
    return [int(i) for i in token_rng(token, "display", trial_index).permutation(n)]


@dataclass(frozen=True)
class PlannedTrial:
    block: str
    kind: str  # main | catch
    slot: int | None
    set_name: str
    set_id: str
    display_order: str
    catch_kind: str | None = None
    design: str = "pick_one"
    # A comparison or rating screen's levels (indices into the set's level-sorted stimuli) in
    # the order shown; None: every level, in the display order.
    levels: tuple[int, ...] | None = None


# (block plan, its slot, the slot's place in the participant's order) -> the slot's screens.
ScreensOf = Callable[[dict[str, Any], int, int], list[tuple[int, ...]]]


def block_screens(n_levels_of: Callable[[str], int], token: str, participant_number: int
                  ) -> ScreensOf:
    """The screens of a comparison or rating block's slot: its task's schedule over the slot's
    set, drawn from the participant's token (so it is recomputable, and stored)."""
    def of(block: dict[str, Any], slot: int, place: int) -> list[tuple[int, ...]]:
        return screens(
            block.get("task", "pick_one"), n_levels_of(block["set_ids"][slot]),
            schedule=block.get("schedule", "all_pairs"),
            pairs_per_participant=block.get("pairs_per_participant"),
            per_screen=int(block.get("per_screen", 1)), participant_number=participant_number,
            rng=token_rng(token, "screens", block["name"], place),
            trials_per_run=int(block.get("trials_per_run", 40)))
    return of


def row_loads(session: Session, experiment: Experiment, block: str, n_rows: int, now: datetime
              ) -> list[int]:
    """Participants per counterbalancing row of a block: completed plus active (assigned within
    the time limit), previews never counted, as for conditions."""
    active_since = now - timedelta(minutes=experiment.assignment_timeout_min)
    counts = dict(session.execute(
        select(ParticipantOrder.row, func.count(ParticipantOrder.id))
        .join(Participant, Participant.id == ParticipantOrder.participant_id)
        .where(
            ParticipantOrder.experiment_id == experiment.id,
            ParticipantOrder.block == block,
            Participant.is_preview.is_(False),
            or_(Participant.status == "completed", Participant.assigned_at >= active_since),
        )
        .group_by(ParticipantOrder.row)
    ).all())
    return [int(counts.get(r, 0)) for r in range(n_rows)]


def plan_trials(plan: dict[str, Any], orders: dict[str, list[int]],
                screens_of: ScreensOf | None = None) -> list[PlannedTrial]:
    """The whole sequence from the study plan and each block's slot order: a pick_one slot is
    one trial; a comparison or rating slot is one trial per screen of `screens_of`. After every
    `every`-th main trial (counted over the study) the catch trials due there. An instructed
    catch trial shows the set of the main trial just before it; a generated one shows its source
    set's levels with the set's catch clip among them (both pick_one)."""
    out: list[PlannedTrial] = []
    done = 0
    for block in plan["blocks"]:
        task = block.get("task", "pick_one")
        for place, slot in enumerate(orders[block["name"]]):
            if task == "pick_one" or screens_of is None:
                shown: list[tuple[int, ...] | None] = [None]
            else:
                shown = list(screens_of(block, slot, place))
            for levels in shown:
                main = PlannedTrial(block["name"], "main", slot, block["trials"][slot],
                                    block["set_ids"][slot], block["display_order"],
                                    design=task if levels is not None else "pick_one",
                                    levels=levels)
                out.append(main)
                done += 1
                out += _catch_due(plan, done, main)
    return out


def _catch_due(plan: dict[str, Any], done: int, main: PlannedTrial) -> list[PlannedTrial]:
    """The catch trials due after the `done`-th main trial (`main`)."""
    out: list[PlannedTrial] = []
    for c in plan["catch"]:
        if done % int(c["every"]) != 0:
            continue
        if c["kind"] == "generated":
            name = str(c["source"])
            out.append(PlannedTrial(main.block, "catch", None, name, plan["sets"][name],
                                    "shuffled", "generated"))
        else:
            # An instructed catch asks for one video among a whole set's levels.
            display = main.display_order
            out.append(PlannedTrial(main.block, "catch", None, main.set_name, main.set_id,
                                    display, c["kind"]))
    return out


def choose_orders(plan: dict[str, Any], token: str,
                  loads: Callable[[str, int], list[int]]) -> dict[str, tuple[int, list[int]]]:
    """Per block, (row, slot order): the least-filled row of its order table by `loads(block,
    n_rows)` (ties to the lowest row), or for `random` (no table) a permutation seeded by the
    token, row -1."""
    out: dict[str, tuple[int, list[int]]] = {}
    for block in plan["blocks"]:
        rows: list[list[int]] = block["rows"]
        if rows:
            counts = loads(block["name"], len(rows))
            row = min(range(len(rows)), key=lambda r: (counts[r], r))
            out[block["name"]] = (row, list(rows[row]))
        else:
            out[block["name"]] = (-1, random_order(len(block["trials"]),
                                                   token_rng(token, "order", block["name"])))
    return out


def catch_position_of(catch_kind: str | None, shown_is_catch: list[bool], token: str,
                      index: int) -> int | None:
    """The position a catch trial is about: an instructed one's asked video (drawn from the
    token), a generated one's catch clip."""
    if catch_kind == "instructed":
        return int(token_rng(token, "catch", index).integers(len(shown_is_catch)))
    if catch_kind == "generated":
        return shown_is_catch.index(True)
    return None


def enroll_sequence(session: Session, experiment: Experiment, participant: Participant,
                    now: datetime) -> int:
    """Store the participant's counterbalancing rows and every trial with its shown videos;
    returns the number of trials. The caller holds the experiment's lock (least-filled rows)."""
    plan = experiment.study or {}
    token = participant.token
    chosen = choose_orders(
        plan, token, lambda block, n_rows: row_loads(session, experiment, block, n_rows, now))
    orders: dict[str, list[int]] = {}
    for name, (row, sequence) in chosen.items():
        orders[name] = sequence
        session.add(ParticipantOrder(participant_id=participant.id, experiment_id=experiment.id,
                                     block=name, row=row, sequence=sequence))
    stimuli_of: dict[str, list[Stimulus]] = {}

    def levels_of(set_id: str) -> list[Stimulus]:
        if set_id not in stimuli_of:
            # The levels in order, then the set's catch clip if it has one.
            stimuli_of[set_id] = list(session.scalars(
                select(Stimulus).where(Stimulus.set_id == set_id)
                .order_by(Stimulus.is_catch, Stimulus.level)))
        return stimuli_of[set_id]

    base = experiment.label_base
    number = participant_number(session, experiment, participant)
    planned = plan_trials(plan, orders, block_screens(
        lambda set_id: sum(1 for s in levels_of(set_id) if not s.is_catch), token, number))
    trials: list[tuple[Trial, list[Stimulus]]] = []
    blocks = {b["name"]: b for b in plan.get("blocks", [])}
    for index, p in enumerate(planned):
        every = levels_of(p.set_id)
        stimuli = every if p.catch_kind == "generated" else [s for s in every if not s.is_catch]
        if p.levels is not None:
            shown_stimuli = [stimuli[k] for k in p.levels]
        else:
            shown_stimuli = [stimuli[k] for k in
                             shown_positions(len(stimuli), p.display_order, token, index)]
        catch_position = catch_position_of(p.catch_kind, [s.is_catch for s in shown_stimuli],
                                           token, index)
        trial = Trial(participant_id=participant.id, index=index, design=p.design,
                      created_at=now, block=p.block, kind=p.kind, slot=p.slot,
                      set_name=p.set_name, catch_kind=p.catch_kind,
                      catch_position=catch_position,
                      start_position=start_position(blocks[p.block], len(shown_stimuli), token,
                                                    index) if p.design == "adjust" else None)
        trials.append((trial, shown_stimuli))
    # One flush for the trials (their ids), one for what they show: a comparison block has
    # dozens of trials per participant.
    session.add_all([t for t, _ in trials])
    session.flush()
    session.add_all([
        TrialStimulus(trial_id=trial.id, position=position, stimulus_id=s.id,
                      label=str(position + base))
        for trial, shown in trials for position, s in enumerate(shown)])
    if any(t.design == "detect" for t, _ in trials):
        start_runs(session, participant, plan, [t for t, _ in trials], base, now)
    session.flush()
    return len(planned)


def start_position(block: dict[str, Any], n_levels: int, token: str, trial_index: int) -> int:
    """The level an adjustment trial starts at: drawn from the token (`random`), 0 (`low`) or
    the top level (`high`)."""
    start = block.get("start", "random")
    if start == "low":
        return 0
    if start == "high":
        return n_levels - 1
    return int(token_rng(token, "start", trial_index).integers(n_levels))


def participant_number(session: Session, experiment: Experiment, participant: Participant
                       ) -> int:
    """The participant's place in enrolment order (0 first; previews not counted): the
    comparison schedules alternate the sides of a pair by it."""
    return int(session.scalar(
        select(func.count(Participant.id)).where(
            Participant.experiment_id == experiment.id, Participant.is_preview.is_(False),
            Participant.id < participant.id)) or 0)


def study_taken(session: Session, experiment: Experiment, now: datetime) -> int:
    """Completed plus active participants of a study (previews never count)."""
    active_since = now - timedelta(minutes=experiment.assignment_timeout_min)
    return int(session.scalar(
        select(func.count(Participant.id)).where(
            Participant.experiment_id == experiment.id,
            Participant.is_preview.is_(False),
            or_(Participant.status == "completed", Participant.assigned_at >= active_since),
        )
    ) or 0)
