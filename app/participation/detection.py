"""Detection runs on the server: "which of the two has noise added?", a ladder level against level
0, the level of each trial chosen from the run's stored answers (`app.experiments.adaptive`).

A `detect` block's slot is one run of `trials_per_run` trials. The first trial's two videos are
stored at enrolment; each answer updates the run's `DetectionRun` row (QUEST+'s posterior, or
the staircase's answers, and the threshold estimate with its 95% interval) and stores the next
trial's videos in the same transaction, so a reload, a retry or another server process always
shows the same next trial. The noisy video's side is drawn per trial from the participant's
token."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.experiments.adaptive import QuestRun, QuestSpec, staircase_state
from app.models import DetectionRun, Participant, Stimulus, Trial, TrialStimulus
from app.participation.draws import token_rng


def _block(plan: dict[str, Any], name: str) -> dict[str, Any]:
    return next(b for b in plan.get("blocks", []) if b["name"] == name)


def ladder(session: Session, set_id: str) -> list[Stimulus]:
    """A set's levels in order (level 0 first), its catch clip left out."""
    return list(session.scalars(
        select(Stimulus).where(Stimulus.set_id == set_id, Stimulus.is_catch.is_(False))
        .order_by(Stimulus.level)))


def quest_spec(block: dict[str, Any], levels: list[Stimulus]) -> QuestSpec:
    """QUEST+ over the ladder's levels above 0 (amplitudes in rad peak to peak)."""
    return QuestSpec(
        ladder_rad=tuple(float(s.amplitude_rad_p2p) for s in levels[1:]),
        family=str(block.get("family", "weibull")), slope=float(block.get("slope", 3.0)),
        lapse=float(block.get("lapse", 0.02))).validated()


def _estimate(block: dict[str, Any], levels: list[Stimulus], state: dict[str, Any]
              ) -> tuple[int, float | None, float | None, float | None, dict[str, Any]]:
    """(next ladder index, threshold, CI low, CI high, the state to store) from the stored
    state; indices are into the ladder above level 0."""
    amplitudes = [float(s.amplitude_rad_p2p) for s in levels[1:]]
    if block.get("method", "quest_plus") == "staircase":
        st = staircase_state(str(block.get("rule", "2down1up")), amplitudes,
                             [(int(i), bool(c)) for i, c in state.get("history", [])])
        return st.next_index, st.threshold_rad, None, None, state
    spec = quest_spec(block, levels)
    run = (QuestRun.resumed(spec, state["posterior"], int(state["trials"]))
           if "posterior" in state else QuestRun(spec))
    for i, c in state.pop("pending", []):
        run.update(int(i), bool(c))
    q = run.state()
    stored = {"posterior": run.posterior_values(), "trials": run.trials}
    return q.next_index, q.threshold_rad, q.threshold_ci_rad[0], q.threshold_ci_rad[1], stored


def _show(session: Session, participant: Participant, trial: Trial, levels: list[Stimulus],
          level: int, label_base: int) -> None:
    """Store the trial's two videos: level 0 and `level`, the noisy one on a side drawn from
    the token."""
    noisy_left = bool(token_rng(participant.token, "detect", trial.index).integers(2))
    shown = [levels[level], levels[0]] if noisy_left else [levels[0], levels[level]]
    session.add_all([
        TrialStimulus(trial_id=trial.id, position=p, stimulus_id=s.id, label=str(p + label_base))
        for p, s in enumerate(shown)])


def start_runs(session: Session, participant: Participant, plan: dict[str, Any],
               trials: list[Trial], label_base: int, now: datetime) -> None:
    """At enrolment: one run per detect slot, its first trial's videos stored."""
    first: dict[tuple[str, int], Trial] = {}
    for t in trials:
        if t.design == "detect" and t.slot is not None:
            first.setdefault((t.block, t.slot), t)
    for (block_name, slot), trial in first.items():
        block = _block(plan, block_name)
        levels = ladder(session, block["set_ids"][slot])
        nxt, thr, lo, hi, state = _estimate(block, levels, {})
        session.add(DetectionRun(
            participant_id=participant.id, block=block_name, slot=slot,
            set_name=trial.set_name, method=str(block.get("method", "quest_plus")), trials=0,
            next_level=nxt + 1, threshold_rad=thr, ci_low_rad=lo, ci_high_rad=hi, state=state,
            updated_at=now))
        _show(session, participant, trial, levels, nxt + 1, label_base)


def after_answer(session: Session, participant: Participant, plan: dict[str, Any],
                 trial: Trial, level_shown: int, picked_level: int, label_base: int,
                 now: datetime) -> DetectionRun:
    """Update the trial's run with its answer (correct: the noisy video picked) and store the
    run's next trial's videos, if any remain."""
    run = session.scalars(select(DetectionRun).where(
        DetectionRun.participant_id == participant.id, DetectionRun.block == trial.block,
        DetectionRun.slot == trial.slot)).one()
    block = _block(plan, trial.block)
    levels = ladder(session, block["set_ids"][int(trial.slot or 0)])
    answer = [level_shown - 1, picked_level > 0]
    state = dict(run.state)
    if run.method == "staircase":
        state["history"] = [*state.get("history", []), answer]
    else:
        state["pending"] = [answer]
    nxt, thr, lo, hi, stored = _estimate(block, levels, state)
    run.state = stored
    run.trials += 1
    run.next_level = nxt + 1
    run.threshold_rad, run.ci_low_rad, run.ci_high_rad = thr, lo, hi
    run.updated_at = now
    following = session.scalar(
        select(Trial).where(Trial.participant_id == participant.id, Trial.block == trial.block,
                            Trial.slot == trial.slot, Trial.design == "detect",
                            Trial.index > trial.index)
        .order_by(Trial.index).limit(1))
    if following is not None:
        _show(session, participant, following, levels, nxt + 1, label_base)
    return run


def runs_of(session: Session, participant_ids: list[int]) -> list[DetectionRun]:
    if not participant_ids:
        return []
    return list(session.scalars(
        select(DetectionRun).where(DetectionRun.participant_id.in_(participant_ids))
        .order_by(DetectionRun.participant_id, DetectionRun.block, DetectionRun.slot)))
