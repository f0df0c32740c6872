"""One naturalness scale per set across a study's tasks (docs/tasks.md): the answers of each
design turned into the choice models of `app.analysis.choice_models` and fitted per set, the
ratings summarised per level with the planned mixed model, and the scales of different designs
compared (Spearman).

| design | answers | model |
|---|---|---|
| `ab` | (picked, other) per pair | Bradley-Terry |
| `abc` picks | (picked, the two others) | Luce top-1 |
| `abc` ranks | the three levels, most natural first | Plackett-Luce |
| `pick_one` | (picked, the other N - 1) | Luce top-1 |
| `rate` | a rating per level | means with t CIs; MixedLM rating ~ level + (1 \\| participant) |

Excluded participants (the study's rules) and trials whose videos drifted apart beyond
`exclusions.max_sync_drift_s` are left out. `analyse_answers` is pure (rows in, a report out);
`task_scales` reads the rows of a study from the database.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.analysis.choice_models import (
    BOOTSTRAP_RESAMPLES,
    SMOOTHING,
    ChoiceModelError,
    fit_scale,
    spearman,
)
from app.analysis.planned_model import fit_mixed
from app.analysis.responses import response_rows
from app.analysis.stats import StatsError, t_interval
from app.analysis.trials import trial_rows
from app.models import Experiment, Stimulus

DESIGN_MODELS = {"ab": "bradley_terry", "abc_pick": "luce_top1", "abc_rank": "plackett_luce",
                 "pick_one": "luce_top1"}
DEFAULT_SEED = 20240601


def _levels(text: str) -> list[int]:
    return [int(x) for x in str(text).split()] if text not in (None, "") else []


def collect(responses: Sequence[Mapping[str, Any]], trials: Sequence[Mapping[str, Any]]
            ) -> tuple[dict[str, dict[str, dict[str, list[Any]]]],
                       dict[str, list[dict[str, Any]]]]:
    """(set -> design -> participant -> answers, set -> rating rows) from the long-format rows,
    exclusions and drift-flagged trials left out."""
    answers: dict[str, dict[str, dict[str, list[Any]]]] = defaultdict(
        lambda: defaultdict(lambda: defaultdict(list)))
    ratings: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in responses:
        if r["excluded"] or r["drift_flagged"]:
            continue
        offered, levels = _levels(r["offered_levels"]), _levels(r["levels"])
        who = str(r["participant"])
        if r["kind"] == "rating":
            ratings[r["set"]].append({"participant": who, "level": str(levels[0]),
                                      "value": float(r["value"]), "set": r["set"]})
        elif r["kind"] == "rank":
            answers[r["set"]]["abc_rank"][who].append(tuple(levels))
        elif r["task"] == "ab":
            answers[r["set"]]["ab"][who].append(
                (levels[0], next(k for k in offered if k != levels[0])))
        else:
            answers[r["set"]]["abc_pick"][who].append(
                (levels[0], tuple(k for k in offered if k != levels[0])))
    for t in trials:
        if (t["kind"] != "main" or t["task"] != "pick_one" or t["chosen_level"] is None
                or t["excluded"]):
            continue
        offered = _levels(t["offered_levels"])
        chosen = int(t["chosen_level"])
        answers[t["set"]]["pick_one"][str(t["participant"])].append(
            (chosen, tuple(k for k in offered if k != chosen)))
    return answers, ratings


def _amplitude(level: float, amplitudes: Sequence[float]) -> float | None:
    if not amplitudes:
        return None
    return float(np.interp(level, np.arange(len(amplitudes)), amplitudes))


def _rating_summary(rows: Sequence[Mapping[str, Any]], n_levels: int) -> dict[str, Any]:
    per_level = []
    for k in range(n_levels):
        values = np.array([r["value"] for r in rows if int(r["level"]) == k], dtype=float)
        n = int(values.size)
        mean = float(values.mean()) if n else None
        sd = float(values.std(ddof=1)) if n > 1 else None
        ci = t_interval(mean, sd, n) if (n > 1 and mean is not None and sd is not None) else None
        per_level.append({"level": k, "n": n, "mean": mean, "sd": sd,
                          "ci": list(ci) if ci is not None else None})
    sets = {r["set"] for r in rows}
    fixed = ["level"] + (["set"] if len(sets) > 1 else [])
    try:
        fit = fit_mixed(rows, "rating", fixed, {"level": [str(k) for k in range(n_levels)]})
        model: dict[str, Any] = {
            "method": fit.method, "fixed": list(fit.fixed), "reference": fit.reference,
            "coefficients": [{"name": c.name, "estimate": c.estimate, "se": c.se,
                              "ci": list(c.ci), "p": c.p} for c in fit.coefficients],
            "random_intercept_variance": fit.random_intercept_variance,
            "residual_variance": fit.residual_variance, "n_participants": fit.n_participants,
            "n_rows": fit.n_rows, "converged": fit.converged, "warnings": list(fit.warnings)}
    except StatsError as exc:
        model = {"error": str(exc)}
    means = [p["mean"] for p in per_level]
    best = (int(np.nanargmax([m if m is not None else np.nan for m in means]))
            if any(m is not None for m in means) else None)
    return {"n_participants": len({r["participant"] for r in rows}), "n_ratings": len(rows),
            "per_level": per_level, "highest_mean_level": best, "model": model}


def analyse_answers(answers: Mapping[str, Mapping[str, Mapping[str, Sequence[Any]]]],
                    ratings: Mapping[str, Sequence[Mapping[str, Any]]],
                    sets: Mapping[str, Mapping[str, Any]], *, seed: int = DEFAULT_SEED,
                    resamples: int = BOOTSTRAP_RESAMPLES, smoothing: float = SMOOTHING
                    ) -> dict[str, Any]:
    """Per set (name -> {"set_id", "n_levels", "amplitudes_rad_p2p"}): a scale per design with
    bootstrap CIs, the best level and its amplitude, the designs' agreement, the ratings."""
    out = []
    for name in sorted(set(answers) | set(ratings)):
        info = sets.get(name, {})
        n_levels = int(info.get("n_levels", 0))
        amplitudes = list(info.get("amplitudes_rad_p2p", []))
        scales = []
        for design, model in DESIGN_MODELS.items():
            by_participant = answers.get(name, {}).get(design)
            if not by_participant:
                continue
            rng = np.random.default_rng(np.random.SeedSequence([seed, len(out), len(scales)]))
            try:
                fit = fit_scale(model, n_levels, by_participant, rng, resamples=resamples,
                                smoothing=smoothing)
            except ChoiceModelError as exc:
                scales.append({"design": design, "model": model, "error": str(exc),
                               "n_participants": len(by_participant)})
                continue
            scales.append({
                "design": design, "model": model, "n_participants": fit.n_participants,
                "n_answers": fit.n_answers, "scores": list(fit.scores),
                "scores_ci": [list(c) for c in fit.scores_ci], "best_level": fit.best_level,
                "best_level_ci": list(fit.best_level_ci), "argmax_level": fit.argmax_level,
                "best_amplitude_rad_p2p": _amplitude(fit.best_level, amplitudes),
                "best_amplitude_ci_rad_p2p": [_amplitude(x, amplitudes)
                                              for x in fit.best_level_ci],
                "resamples": fit.resamples, "alpha": fit.alpha,
            })
        fitted = [s for s in scales if "scores" in s]
        agreement = [{"a": a["design"], "b": b["design"],
                      "spearman": spearman(a["scores"], b["scores"])}
                     for i, a in enumerate(fitted) for b in fitted[i + 1:]]
        pick_one = answers.get(name, {}).get("pick_one", {})
        counts = [0] * n_levels
        for items in pick_one.values():
            for winner, _others in items:
                if 0 <= int(winner) < n_levels:
                    counts[int(winner)] += 1
        out.append({
            "set": name, "set_id": info.get("set_id"), "n_levels": n_levels,
            "amplitudes_rad_p2p": amplitudes, "scales": scales, "agreement": agreement,
            "pick_one_counts": counts if pick_one else None,
            "ratings": _rating_summary(ratings[name], n_levels) if ratings.get(name) else None,
        })
    method = (f"penalised maximum likelihood with a smoothness prior over the levels "
              f"(smoothing {smoothing:g}, alpha 0.01)" if smoothing > 0
              else "choix ilsr (alpha 0.01)")
    return {"sets": out, "seed": seed, "resamples": resamples, "smoothing": smoothing,
            "method": f"{method}, percentile bootstrap over participants"}


def set_levels(session: Session, set_ids: Mapping[str, str]) -> dict[str, dict[str, Any]]:
    """Per set name: its id, levels and their amplitudes (the catch clip left out)."""
    out = {}
    for name, set_id in set_ids.items():
        stimuli = list(session.scalars(
            select(Stimulus).where(Stimulus.set_id == set_id, Stimulus.is_catch.is_(False))
            .order_by(Stimulus.level)))
        out[name] = {"set_id": set_id, "n_levels": len(stimuli),
                     "amplitudes_rad_p2p": [s.amplitude_rad_p2p for s in stimuli]}
    return out


class NotAStudyError(ValueError):
    """The experiment was not opened from a study file."""


def task_scales(session: Session, experiment: Experiment, *, seed: int = DEFAULT_SEED,
                resamples: int = BOOTSTRAP_RESAMPLES, smoothing: float = SMOOTHING
                ) -> dict[str, Any]:
    if experiment.study is None:
        raise NotAStudyError(f"experiment {experiment.slug} was not opened from a study file: "
                             "its analysis is the results page's")
    answers, ratings = collect(list(response_rows(session, experiment)),
                               list(trial_rows(session, experiment)))
    report = analyse_answers(answers, ratings, set_levels(session, experiment.study["sets"]),
                             seed=seed, resamples=resamples, smoothing=smoothing)
    return {"experiment": experiment.slug, **report}
