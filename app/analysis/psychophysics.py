"""The method of adjustment and the detection thresholds of a study (docs/tasks.md).

**Adjustment** (`adjust`): per set, the final levels' distribution (histogram, mean, SD, mode,
95% t interval of the mean), the same as noise amplitude (rad peak to peak on the reference DOF
and % of its peak-to-peak range), the number of moves, and the linear mixed model
final_level ~ start_level (+ set) + (1 | participant), whose start_level slope is the start's
pull on the answer (0: none).

**Detection** (`detect`): per participant and run, the ML psychometric fit of its 2AFC answers
(`app.analysis.psychometric`; the lapse fixed at the block's stated one, since 40 trials do not
identify it) with its profile-likelihood 95% CI, beside the adaptive method's own estimate stored
during the run (QUEST+'s posterior mean and 95% credible interval, or the staircase's reversal
mean); and the fit pooled over every participant's answers (lapse free up to 0.1). Thresholds are
given in rad and as % of the reference DOF's peak-to-peak range.

Excluded participants (the study's rules) are left out of the summaries and listed. `analyse_*`
are pure (rows in, a report out); `psychophysics` reads a study's rows from the database.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.analysis import queries
from app.analysis.planned_model import fit_mixed
from app.analysis.psychometric import PsychometricError, fit_psychometric
from app.analysis.stats import StatsError, describe
from app.analysis.task_scales import NotAStudyError  # one error for every study-only report
from app.models import DetectionRun, Experiment, Participant, Response, Stimulus, Trial

ADJUST_FIELDS: tuple[tuple[str, str, str], ...] = (
    ("participant", "string", "pseudonymous participant id, as in trials.csv"),
    ("block", "string", "the block's name in the study file"),
    ("trial_index", "integer", "the trial's position in the participant's sequence, from 0"),
    ("set", "string", "the set's name in the study file"),
    ("start_level", "integer", "the level the trial started at"),
    ("final_level", "integer", "the level confirmed as the most natural"),
    ("amplitude_rad_p2p", "number", "the final level's noise amplitude, rad peak to peak"),
    ("amplitude_pct_p2p", "number", "the same, % of the reference DOF's peak-to-peak range"),
    ("moves", "integer", "the moves made before confirming"),
    ("excluded", "boolean", "whether the study's exclusion rules exclude the participant"),
)
DETECT_FIELDS: tuple[tuple[str, str, str], ...] = (
    ("participant", "string", "pseudonymous participant id, as in trials.csv"),
    ("block", "string", "the block's name in the study file"),
    ("run_slot", "integer", "the run's slot in its block"),
    ("trial_index", "integer", "the trial's position in the participant's sequence, from 0"),
    ("set", "string", "the set's name in the study file"),
    ("level", "integer", "the noisy video's level (the other is level 0)"),
    ("amplitude_rad_p2p", "number", "its noise amplitude, rad peak to peak"),
    ("amplitude_pct_p2p", "number", "the same, % of the reference DOF's peak-to-peak range"),
    ("correct", "boolean", "the noisy video was picked"),
    ("excluded", "boolean", "whether the study's exclusion rules exclude the participant"),
)


def _pct_per_rad(levels: Sequence[Stimulus]) -> float | None:
    """% of the reference range per rad: the ratio the set's amplitudes share."""
    top = max(levels, key=lambda s: s.amplitude_rad_p2p, default=None)
    if top is None or top.amplitude_rad_p2p <= 0:
        return None
    return float(top.amplitude_pct_p2p / top.amplitude_rad_p2p)


def _participants(session: Session, experiment: Experiment) -> tuple[list[Participant],
                                                                      dict[int, str]]:
    participants = list(session.scalars(
        select(Participant)
        .where(Participant.experiment_id == experiment.id, Participant.is_preview.is_(False))
        .order_by(Participant.id)))
    return participants, {p.id: f"P{n:04d}" for n, p in enumerate(participants, start=1)}


def adjust_rows(session: Session, experiment: Experiment) -> list[dict[str, Any]]:
    """One row per answered adjust trial (ADJUST_FIELDS)."""
    participants, names = _participants(session, experiment)
    if not participants:
        return []
    excluded = queries.exclusions(session, experiment)
    responses: dict[int, list[Response]] = defaultdict(list)
    trials: dict[int, Trial] = {}
    for response, trial in session.execute(
        select(Response, Trial).join(Trial, Trial.id == Response.trial_id)
        .where(Response.participant_id.in_(names), Trial.design == "adjust")
        .order_by(Trial.participant_id, Trial.index, Response.id)
    ):
        responses[trial.id].append(response)
        trials[trial.id] = trial
    stimuli = _set_stimuli(session, experiment)
    out = []
    for trial_id, rows in responses.items():
        final = next((r for r in rows if r.kind == "adjust"), None)
        if final is None:
            continue
        trial = trials[trial_id]
        levels = stimuli.get(trial.set_name, [])
        level = int(final.levels[0])
        stim = levels[level] if level < len(levels) else None
        out.append({
            "participant": names[trial.participant_id], "block": trial.block,
            "trial_index": trial.index, "set": trial.set_name,
            "start_level": trial.start_position, "final_level": level,
            "amplitude_rad_p2p": stim.amplitude_rad_p2p if stim else None,
            "amplitude_pct_p2p": stim.amplitude_pct_p2p if stim else None,
            "moves": sum(1 for r in rows if r.kind == "move"),
            "excluded": trial.participant_id in excluded,
        })
    return out


def _set_stimuli(session: Session, experiment: Experiment) -> dict[str, list[Stimulus]]:
    out = {}
    for name, set_id in (experiment.study or {}).get("sets", {}).items():
        out[name] = list(session.scalars(
            select(Stimulus).where(Stimulus.set_id == set_id, Stimulus.is_catch.is_(False))
            .order_by(Stimulus.level)))
    return out


def detect_rows(session: Session, experiment: Experiment) -> list[dict[str, Any]]:
    """One row per answered detect trial (DETECT_FIELDS)."""
    participants, names = _participants(session, experiment)
    if not participants:
        return []
    excluded = queries.exclusions(session, experiment)
    stimuli = _set_stimuli(session, experiment)
    out = []
    for response, trial in session.execute(
        select(Response, Trial).join(Trial, Trial.id == Response.trial_id)
        .where(Response.participant_id.in_(names), Trial.design == "detect")
        .order_by(Trial.participant_id, Trial.index)
    ):
        levels = stimuli.get(trial.set_name, [])
        picked = int(response.levels[0])
        shown = _noisy_level(session, trial)
        stim = levels[shown] if shown < len(levels) else None
        out.append({
            "participant": names[trial.participant_id], "block": trial.block,
            "run_slot": trial.slot, "trial_index": trial.index, "set": trial.set_name,
            "level": shown,
            "amplitude_rad_p2p": stim.amplitude_rad_p2p if stim else None,
            "amplitude_pct_p2p": stim.amplitude_pct_p2p if stim else None,
            "correct": picked > 0, "excluded": trial.participant_id in excluded,
        })
    return out


def _noisy_level(session: Session, trial: Trial) -> int:
    from app.models import TrialStimulus

    return int(session.scalar(
        select(Stimulus.level).join(TrialStimulus, TrialStimulus.stimulus_id == Stimulus.id)
        .where(TrialStimulus.trial_id == trial.id).order_by(Stimulus.level.desc()).limit(1))
        or 0)


def analyse_adjust(rows: Sequence[Mapping[str, Any]],
                   sets: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per set (name -> {"n_levels", "amplitudes_rad_p2p", "pct_per_rad"}): the final levels'
    summary and the mixed model with the start level as a covariate."""
    kept = [r for r in rows if not r["excluded"]]
    out = []
    for name in sorted({r["set"] for r in kept}):
        info = sets.get(name, {})
        n_levels = int(info.get("n_levels", 0))
        mine = [r for r in kept if r["set"] == name]
        counts = np.bincount([int(r["final_level"]) for r in mine], minlength=n_levels)
        summary = describe(counts)
        rad = describe_values([r["amplitude_rad_p2p"] for r in mine
                               if r["amplitude_rad_p2p"] is not None])
        pct = describe_values([r["amplitude_pct_p2p"] for r in mine
                               if r["amplitude_pct_p2p"] is not None])
        out.append({
            "set": name, "n_levels": n_levels, "n_trials": len(mine),
            "n_participants": len({r["participant"] for r in mine}),
            "histogram": [int(c) for c in counts],
            "mean_level": summary.mean, "sd_level": summary.sd,
            "mean_level_ci": [summary.ci_low, summary.ci_high], "modes": list(summary.modes),
            "amplitude_rad_p2p": rad, "amplitude_pct_p2p": pct,
            "mean_moves": float(np.mean([r["moves"] for r in mine])) if mine else None,
            "start_model": _start_model(mine),
        })
    return out


def _start_model(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    data = [{"participant": r["participant"], "chosen_level": float(r["final_level"]),
             "start_level": float(r["start_level"] or 0), "set": r["set"]} for r in rows]
    try:
        fit = fit_mixed(data, "chosen_level", ["start_level"], {})
    except StatsError as exc:
        return {"error": str(exc)}
    return {"method": fit.method, "formula": "final_level ~ start_level + (1 | participant)",
            "coefficients": [{"name": c.name, "estimate": c.estimate, "se": c.se,
                              "ci": list(c.ci), "p": c.p} for c in fit.coefficients],
            "random_intercept_variance": fit.random_intercept_variance,
            "residual_variance": fit.residual_variance, "n_participants": fit.n_participants,
            "n_rows": fit.n_rows, "converged": fit.converged, "warnings": list(fit.warnings)}


def _fit(amplitudes: Sequence[float], correct: Sequence[bool], family: str,
         lapse: float | None, pct: float | None) -> dict[str, Any]:
    try:
        fit = fit_psychometric(amplitudes, correct, family=family, lapse=lapse)
    except PsychometricError as exc:
        return {"error": str(exc), "n_trials": len(amplitudes)}
    return {"threshold_rad_p2p": fit.threshold, "threshold_ci_rad_p2p": list(fit.threshold_ci),
            "threshold_pct_p2p": None if pct is None else fit.threshold * pct,
            "threshold_ci_pct_p2p": None if pct is None
            else [x * pct for x in fit.threshold_ci],
            "slope": fit.slope, "lapse": fit.lapse, "n_trials": fit.n_trials,
            "log_likelihood": fit.log_likelihood, "converged": fit.converged}


def analyse_detect(rows: Sequence[Mapping[str, Any]], runs: Sequence[Mapping[str, Any]],
                   blocks: Mapping[str, Mapping[str, Any]],
                   sets: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per block and set: each participant's fit beside the run's own estimate, and the pool's."""
    kept = [r for r in rows if not r["excluded"]]
    out = []
    for block_name, set_name in sorted({(r["block"], r["set"]) for r in kept}):
        block = blocks.get(block_name, {})
        family = str(block.get("family", "weibull"))
        lapse = float(block.get("lapse", 0.02))
        pct = sets.get(set_name, {}).get("pct_per_rad")
        mine = [r for r in kept if r["block"] == block_name and r["set"] == set_name]
        participants = []
        for who in sorted({r["participant"] for r in mine}):
            theirs = [r for r in mine if r["participant"] == who]
            run = next((u for u in runs if u["participant"] == who and u["block"] == block_name
                        and u["set"] == set_name), None)
            participants.append({
                "participant": who,
                "fit": _fit([r["amplitude_rad_p2p"] for r in theirs],
                            [r["correct"] for r in theirs], family, lapse, pct),
                "run": run, "proportion_correct": float(np.mean([r["correct"] for r in theirs])),
            })
        pooled = _fit([r["amplitude_rad_p2p"] for r in mine], [r["correct"] for r in mine],
                      family, None, pct)
        fitted = [p["fit"]["threshold_rad_p2p"] for p in participants
                  if "threshold_rad_p2p" in p["fit"]]
        spread = describe_values(fitted)
        by_level: dict[int, list[Mapping[str, Any]]] = defaultdict(list)
        for r in mine:
            by_level[int(r["level"])].append(r)
        per_level = [{"level": k, "amplitude_rad_p2p": v[0]["amplitude_rad_p2p"], "n": len(v),
                      "proportion_correct": float(np.mean([r["correct"] for r in v]))}
                     for k, v in sorted(by_level.items())]
        out.append({"block": block_name, "set": set_name, "family": family, "lapse": lapse,
                    "per_level": per_level,
                    "method": block.get("method", "quest_plus"),
                    "n_participants": len(participants), "n_trials": len(mine),
                    "participants": participants, "pooled": pooled,
                    "participant_thresholds_rad_p2p": spread})
    return out


def describe_values(values: Sequence[float]) -> dict[str, Any] | None:
    """Mean, SD and t interval of per-participant thresholds (rad)."""
    from app.analysis.stats import t_interval

    x = np.asarray(values, dtype=float)
    if x.size < 2:
        return None
    mean, sd = float(x.mean()), float(x.std(ddof=1))
    lo, hi = t_interval(mean, sd, int(x.size))
    return {"n": int(x.size), "mean": mean, "sd": sd, "ci": [lo, hi]}


def pooled_curve(detect: Mapping[str, Any], points: int = 60) -> list[tuple[float, float]]:
    """The pooled fit's psychometric function over the tested amplitudes, for the plot."""
    from app.analysis.psychometric import psi

    fit = detect["pooled"]
    if "threshold_rad_p2p" not in fit or not detect["per_level"]:
        return []
    top = max(p["amplitude_rad_p2p"] for p in detect["per_level"])
    x = np.linspace(0.0, top, points)
    y = psi(x, fit["threshold_rad_p2p"], fit["slope"], lapse=fit["lapse"],
            family=detect["family"])
    return [(float(a), float(b)) for a, b in zip(x, y, strict=True)]


def run_rows(session: Session, experiment: Experiment) -> list[dict[str, Any]]:
    """The detection runs' stored estimates, per participant."""
    _participants_, names = _participants(session, experiment)
    runs = session.scalars(select(DetectionRun).where(
        DetectionRun.participant_id.in_(names)).order_by(DetectionRun.participant_id))
    return [{"participant": names[r.participant_id], "block": r.block, "slot": r.slot,
             "set": r.set_name, "method": r.method, "trials": r.trials,
             "threshold_rad_p2p": r.threshold_rad,
             "threshold_ci_rad_p2p": None if r.ci_low_rad is None
             else [r.ci_low_rad, r.ci_high_rad]} for r in runs]


def psychophysics(session: Session, experiment: Experiment) -> dict[str, Any]:
    """A study's adjustment and detection report."""
    if experiment.study is None:
        raise NotAStudyError(f"experiment {experiment.slug} was not opened from a study file")
    stimuli = _set_stimuli(session, experiment)
    sets = {name: {"n_levels": len(levels),
                   "amplitudes_rad_p2p": [s.amplitude_rad_p2p for s in levels],
                   "pct_per_rad": _pct_per_rad(levels)} for name, levels in stimuli.items()}
    blocks = {b["name"]: b for b in experiment.study.get("blocks", [])}
    adjust = adjust_rows(session, experiment)
    detect = detect_rows(session, experiment)
    return {
        "experiment": experiment.slug,
        "adjust": analyse_adjust(adjust, sets),
        "detect": analyse_detect(detect, run_rows(session, experiment), blocks, sets),
        "excluded_participants": sorted({r["participant"] for r in adjust + detect
                                         if r["excluded"]}),
    }
