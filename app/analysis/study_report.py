"""The numbers of a study's analysis page, its API and `stridelab analyze --study FILE`: one
function builds them from the long-format rows, so the three agree exactly.

Rows used: the main trials with an answer, of participants the study's exclusion rules keep
(catch trials, unanswered trials and excluded participants are counted, not used). Per set: n,
mean, SD and the 95% t CI of the outcome. Within-subject: every pair of sets on each participant's
first presentation of each (paired t, Wilcoxon, d_z; Holm-adjusted p over the pairs), Friedman's
test across the sets of each block with three or more, test-retest consistency of each set shown
twice to a participant, and the planned model of the study's `[analysis]` keys with its ordinal
alternative.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from typing import Any

import numpy as np
from sqlalchemy.orm import Session
from statsmodels.stats.multitest import multipletests

from app.analysis import planned_model, stats, within
from app.analysis.report import AnalysisError
from app.analysis.stats import StatsError
from app.analysis.trials import trial_rows
from app.models import Experiment

DEFAULT_ANALYSIS = {"outcome": "chosen_level", "fixed": ["set"], "random_intercept": "participant"}


def clean(value: Any) -> Any:
    """JSON-safe: NaN and infinities become None, tuples lists, dataclasses dicts."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if hasattr(value, "__dataclass_fields__"):
        return clean(asdict(value))
    if isinstance(value, np.generic):
        return clean(value.item())
    return value


def factor_order(plan: Mapping[str, Any]) -> dict[str, list[str]]:
    """Each factor's levels in the study file's order (the first is the models' reference)."""
    sets: list[str] = []
    for block in plan.get("blocks", []):
        for name in block["trials"]:
            if name not in sets:
                sets.append(name)
    return {"set": sets, "block": [b["name"] for b in plan.get("blocks", [])]}


def usable_rows(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The rows the analysis uses: answered main trials of participants not excluded."""
    return [dict(r) for r in rows
            if r["kind"] == "main" and r["chosen_level"] is not None and not r["excluded"]]


def _outcome_column(outcome: str) -> str:
    return planned_model.OUTCOME_COLUMNS[outcome]


def presentations(rows: Sequence[Mapping[str, Any]], column: str,
                  block: str | None = None) -> dict[str, dict[str, list[float]]]:
    """set -> participant -> the outcome of each presentation, in trial order."""
    out: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for r in sorted(rows, key=lambda r: (r["participant"], r["trial_index"])):
        if block is None or r["block"] == block:
            out[r["set"]][r["participant"]].append(float(r[column]))
    return out


def set_summaries(rows: Sequence[Mapping[str, Any]], order: Sequence[str], column: str
                  ) -> list[dict[str, Any]]:
    shown = presentations(rows, column)
    out = []
    for name in order:
        values = np.array([v for per in shown.get(name, {}).values() for v in per])
        n = int(values.size)
        mean = float(values.mean()) if n else math.nan
        sd = float(values.std(ddof=1)) if n > 1 else math.nan
        ci = stats.t_interval(mean, sd, n) if n > 1 else (math.nan, math.nan)
        out.append({"set": name, "participants": len(shown.get(name, {})), "rows": n,
                    "mean": mean, "sd": sd, "ci95": list(ci)})
    return out


def paired_rows(rows: Sequence[Mapping[str, Any]], order: Sequence[str], column: str
                ) -> list[dict[str, Any]]:
    """Every pair of sets (in the file's order) on the participants who answered both, the first
    presentation of each; Holm's adjustment over the pairs."""
    shown = presentations(rows, column)
    out: list[dict[str, Any]] = []
    for i, a in enumerate(order):
        for b in order[i + 1:]:
            both = sorted(set(shown.get(a, {})) & set(shown.get(b, {})))
            entry: dict[str, Any] = {"a": a, "b": b, "n": len(both)}
            try:
                res = within.paired_comparison([shown[a][p][0] for p in both],
                                               [shown[b][p][0] for p in both])
                entry.update(asdict(res))
            except StatsError as exc:
                entry["error"] = str(exc)
            out.append(entry)
    for key in ("p_t", "p_wilcoxon"):
        idx = [k for k, e in enumerate(out) if e.get(key) is not None and math.isfinite(e[key])]
        if idx:
            adjusted = multipletests([out[k][key] for k in idx], method="holm")[1]
            for k, p in zip(idx, adjusted, strict=True):
                out[k][f"{key}_holm"] = float(p)
    return out


def friedman_rows(rows: Sequence[Mapping[str, Any]], plan: Mapping[str, Any], column: str
                  ) -> list[dict[str, Any]]:
    """Per block with at least 3 distinct sets: Friedman's test on the participants who
    answered every one of them (first presentation within the block)."""
    out = []
    for block in plan.get("blocks", []):
        names = list(dict.fromkeys(block["trials"]))
        if len(names) < 3 or block.get("between"):
            continue
        shown = presentations(rows, column, block["name"])
        people = sorted(set.intersection(*(set(shown.get(n, {})) for n in names)))
        entry: dict[str, Any] = {"block": block["name"], "sets": names}
        try:
            table = np.array([[shown[n][p][0] for n in names] for p in people], dtype=float)
            entry.update(asdict(within.friedman(table.reshape(len(people), len(names)))))
        except StatsError as exc:
            entry.update({"n": len(people), "error": str(exc)})
        out.append(entry)
    return out


def consistency_rows(rows: Sequence[Mapping[str, Any]], order: Sequence[str]
                     ) -> list[dict[str, Any]]:
    """Each set shown at least twice to some participant: its first against its second choice
    (levels, whatever the planned outcome: identical choices are identical levels)."""
    shown = presentations(rows, "chosen_level")
    out = []
    for name in order:
        twice = sorted(p for p, v in shown.get(name, {}).items() if len(v) >= 2)
        if not twice:
            continue
        entry: dict[str, Any] = {"set": name}
        try:
            entry.update(asdict(within.consistency([shown[name][p][0] for p in twice],
                                                   [shown[name][p][1] for p in twice])))
        except StatsError as exc:
            entry.update({"n": len(twice), "error": str(exc)})
        out.append(entry)
    return out


def _fit(fn: Any, *args: Any) -> dict[str, Any]:
    try:
        return asdict(fn(*args))
    except StatsError as exc:
        return {"error": str(exc)}


def analyse_rows(rows: Sequence[Mapping[str, Any]], plan: Mapping[str, Any]) -> dict[str, Any]:
    """The study analysis of the long-format rows (every trial row; the unusable ones are
    counted and left out) under the plan's `[analysis]` keys. Pure."""
    analysis = {**DEFAULT_ANALYSIS, **dict(plan.get("analysis") or {})}
    outcome = str(analysis["outcome"])
    fixed = list(analysis["fixed"])
    order = factor_order(plan)
    used = usable_rows(rows)
    column = _outcome_column(outcome)
    everyone = {r["participant"] for r in rows}
    excluded = {r["participant"] for r in rows if r["excluded"]}
    return clean({
        "analysis": {"outcome": outcome, "fixed": fixed,
                     "random_intercept": analysis["random_intercept"]},
        "participants": {"with_trials": len(everyone), "excluded": len(excluded),
                         "used": len({r["participant"] for r in used})},
        "rows": {"trials": len(rows), "main": sum(r["kind"] == "main" for r in rows),
                 "used": len(used)},
        "sets": set_summaries(used, order["set"], column),
        "paired": paired_rows(used, order["set"], column),
        "friedman": friedman_rows(used, plan, column),
        "consistency": consistency_rows(used, order["set"]),
        "mixed_model": _fit(planned_model.fit_mixed, used, outcome, fixed, order),
        "ordinal_model": _fit(planned_model.fit_ordinal, used, fixed, order),
        "confidence": 0.95,
    })


def study_report(session: Session, experiment: Experiment) -> dict[str, Any]:
    """The study analysis of an experiment opened from a study file."""
    if not experiment.study:
        raise AnalysisError(f"experiment {experiment.slug!r} is not a study (it was not opened "
                            "from a study file); its analysis is the results page")
    report = analyse_rows(list(trial_rows(session, experiment)), experiment.study)
    return {"experiment": {"slug": experiment.slug, "title": experiment.title,
                           "status": experiment.status, "version": experiment.current_version},
            **report}
