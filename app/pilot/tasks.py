"""The pilot of comparison and rating studies: latent-curve observers (`app.pilot.latent`) answer
every task of a study, pick_one included, and the scale analysis (`app.analysis.task_scales`)
is scored against the observers' true mean curve.

`answer` is the one rule by which an observer answers a trial, for the direct runs and the HTTP
flow alike. `simulate_task_run` replays a study's enrolment without a server (the same plan,
schedules and shown orders as `app.participation.sequence`, participant number i for the i-th)
and returns rows in the long formats of responses.csv and trials.csv, so that many runs cost
seconds. All draws come from per-participant Generators seeded from (seed, run, participant).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.analysis.choice_models import spearman
from app.analysis.task_scales import analyse_answers, collect
from app.participation.sequence import (
    block_screens,
    catch_position_of,
    choose_orders,
    plan_trials,
    shown_positions,
)
from app.pilot.direct import participant_rng
from app.pilot.latent import LatentObserver, LatentSpec, draw_latent


@dataclass(frozen=True)
class TaskAnswer:
    """What an observer answers: a choice's position (pick_one), or a response body's kind,
    positions and values."""
    kind: str  # choice | pick | rank | rating
    positions: list[int]
    values: list[int] | None = None


def answer(observer: LatentObserver, *, design: str, answer_kind: str, kind: str,
           catch_kind: str | None, catch_position: int | None, levels: Sequence[int],
           is_catch: Sequence[bool], n_levels: int, scale_points: int,
           rng: np.random.Generator) -> TaskAnswer:
    """A trial's answer from the levels at its shown positions. Catch trials are answered
    correctly (the asked video; a pick among the levels, never the catch clip)."""
    if kind == "catch" and catch_kind == "instructed" and catch_position is not None:
        return TaskAnswer("choice", [catch_position])
    if design == "pick_one":
        real = [p for p, c in enumerate(is_catch) if not c]
        i = observer.pick([levels[p] for p in real], rng)
        return TaskAnswer("choice", [real[i]])
    if answer_kind == "pick":
        return TaskAnswer("pick", [observer.pick(list(levels), rng)])
    if answer_kind == "rank":
        return TaskAnswer("rank", observer.rank(list(levels), rng))
    return TaskAnswer("rating", list(range(len(levels))),
                      [observer.rate(k, n_levels, scale_points, rng) for k in levels])


def block_of(plan: Mapping[str, Any], name: str) -> Mapping[str, Any]:
    return next(b for b in plan["blocks"] if b["name"] == name)


def answer_kind_of(block: Mapping[str, Any]) -> str:
    task = block.get("task", "pick_one")
    if task == "rate":
        return "rating"
    if task == "abc" and block.get("rank"):
        return "rank"
    return "choice" if task == "pick_one" else "pick"


def simulate_task_run(plan: Mapping[str, Any], n_levels: Mapping[str, int], spec: LatentSpec,
                      n_participants: int, *, seed: int, run: int
                      ) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """One simulated study: (response rows, trial rows) in the columns the scale analysis
    reads. `n_levels` is per set id."""
    from collections import Counter

    loads: dict[str, Counter[int]] = {b["name"]: Counter() for b in plan["blocks"]}
    responses: list[dict[str, Any]] = []
    trials: list[dict[str, Any]] = []
    for i in range(n_participants):
        token = f"pilot-{seed}-{run}-{i}"
        rng = participant_rng(seed, run, i)
        observer = draw_latent(spec, rng)
        chosen = choose_orders(dict(plan), token,
                               lambda block, rows: [loads[block][r] for r in range(rows)])
        for block, (row, _seq) in chosen.items():
            loads[block][row] += 1
        planned = plan_trials(dict(plan), {b: seq for b, (_r, seq) in chosen.items()},
                              block_screens(lambda sid: n_levels[sid], token, i))
        who = f"P{i + 1:04d}"
        for index, p in enumerate(planned):
            n = n_levels[p.set_id]
            if p.levels is not None:
                shown = list(p.levels)
            else:
                # A generated catch trial shows the set's catch clip as level N.
                every = list(range(n + (p.catch_kind == "generated")))
                shown = [every[k] for k in shown_positions(len(every), p.display_order, token,
                                                           index)]
            is_catch = [k == n for k in shown]
            about = catch_position_of(p.catch_kind, is_catch, token, index)
            block = block_of(plan, p.block)
            given = answer(observer, design=p.design, answer_kind=answer_kind_of(block),
                           kind=p.kind, catch_kind=p.catch_kind, catch_position=about,
                           levels=shown, is_catch=is_catch, n_levels=n,
                           scale_points=int(block.get("scale_points", 7)), rng=rng)
            offered = " ".join(map(str, shown))
            if given.kind == "choice":
                trials.append({"participant": who, "kind": p.kind, "task": "pick_one",
                               "set": p.set_name, "offered_levels": offered,
                               "chosen_level": shown[given.positions[0]], "excluded": False})
                continue
            common = {"participant": who, "set": p.set_name, "task": p.design,
                      "offered_levels": offered, "excluded": False, "drift_flagged": False}
            if given.kind == "rating":
                for pos, value in zip(given.positions, given.values or [], strict=True):
                    responses.append({**common, "kind": "rating", "levels": str(shown[pos]),
                                      "value": float(value)})
            else:
                responses.append({**common, "kind": given.kind, "value": None,
                                  "levels": " ".join(str(shown[q]) for q in given.positions)})
    return responses, trials


def score_run(report: Mapping[str, Any], spec: LatentSpec) -> list[dict[str, Any]]:
    """Per set and design: Spearman of the scores with the true mean curve, and whether the
    best level's CI covers the true best level (the curve's peak, `mean`, within the set)."""
    out = []
    for s in report["sets"]:
        truth = spec.mean_curve(s["n_levels"])
        best = min(max(spec.mean, 0.0), s["n_levels"] - 1.0)
        for sc in s["scales"]:
            if "scores" not in sc:
                continue
            lo, hi = sc["best_level_ci"]
            out.append({"set": s["set"], "design": sc["design"],
                        "spearman_truth": spearman(sc["scores"], truth),
                        "best_level": sc["best_level"], "best_level_ci": [lo, hi],
                        "covers": bool(lo <= best <= hi)})
    return out


def task_pilot(plan: Mapping[str, Any], n_levels: Mapping[str, int], spec: LatentSpec,
               n_participants: int, *, runs: int, seed: int, resamples: int,
               sets: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """`runs` direct runs: per set and design the Spearman with the truth (median, min) and the
    best level's CI coverage, and the designs' agreement."""
    per: dict[tuple[str, str], list[dict[str, Any]]] = {}
    agreement: dict[tuple[str, str, str], list[float]] = {}
    for run in range(runs):
        responses, trials = simulate_task_run(plan, n_levels, spec, n_participants, seed=seed,
                                              run=run)
        answers, ratings = collect(responses, trials)
        report = analyse_answers(answers, ratings, sets, seed=seed + run, resamples=resamples)
        for row in score_run(report, spec):
            per.setdefault((row["set"], row["design"]), []).append(row)
        for s in report["sets"]:
            for a in s["agreement"]:
                agreement.setdefault((s["set"], a["a"], a["b"]), []).append(a["spearman"])
    return {
        "runs": runs, "participants": n_participants, "spec": vars(spec),
        "scales": [{"set": k[0], "design": k[1],
                    "spearman_truth_median": float(np.median([r["spearman_truth"] for r in v])),
                    "spearman_truth_min": float(min(r["spearman_truth"] for r in v)),
                    "spearman_truth_p10": float(np.quantile([r["spearman_truth"] for r in v],
                                                            0.1)),
                    "share_spearman_095": float(np.mean([r["spearman_truth"] >= 0.95
                                                         for r in v])),
                    "covered": sum(r["covers"] for r in v), "of": len(v)}
                   for k, v in sorted(per.items())],
        "agreement": [{"set": k[0], "a": k[1], "b": k[2],
                       "spearman_median": float(np.median(v)), "spearman_min": float(min(v))}
                      for k, v in sorted(agreement.items())],
    }
