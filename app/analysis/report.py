"""The numbers of the results page, the analysis API and `stridelab analyze`: one function builds
them, so every surface shows the same figures (exclusions applied identically)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from app.analysis import queries, stats
from app.experiments.exclusions import ExclusionRules
from app.models import Experiment

# Bootstrap configuration (recorded in every report): fixed so a page reload shows the same CI.
DEFAULT_BOOTSTRAP_SEED = 20_040_607
BOOTSTRAP_RESAMPLES = 10_000


class AnalysisError(ValueError):
    """An analysis that cannot be made from this input; the message names the parameter."""


def _num(x: float | None) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return float(x)


def _bootstrap_rng(seed: int, counts: np.ndarray) -> np.random.Generator:
    # One stream per histogram, keyed by the data itself: the same choices get the same
    # interval on every page (results, compare, pooled, the API), and adding a condition does
    # not change the others' intervals.
    return np.random.default_rng(np.random.SeedSequence([seed, *(int(c) for c in counts)]))


def summary_row(
    key: str,
    label: str,
    counts: np.ndarray,
    amplitude: dict[str, float] | None,
    bootstrap_seed: int,
) -> dict[str, Any]:
    """One Table 2 row in levels, plus its amplitude translation when the row has one set."""
    s = stats.describe(counts)
    boot = stats.bootstrap_ci(
        counts, _bootstrap_rng(bootstrap_seed, counts), n_resamples=BOOTSTRAP_RESAMPLES
    )
    row: dict[str, Any] = {
        "key": key,
        "label": label,
        "n": s.n,
        "mean": _num(s.mean),
        "sd": _num(s.sd),
        "modes": list(s.modes),
        "median": _num(s.median),
        "ci_t": [_num(s.ci_low), _num(s.ci_high)],
        "ci_bootstrap": [_num(boot.low), _num(boot.high)],
        "counts": [int(x) for x in counts],
        "amplitude": None,
    }
    if amplitude is not None and s.n > 0:
        n_levels = counts.size

        def amp(level: float | None) -> dict[str, float] | None:
            # A CI end beyond 0..N-1 (small n) has no amplitude: the set holds none there.
            if level is None or not -1e-9 <= level <= n_levels - 1 + 1e-9:
                return None
            a = stats.level_to_amplitude(
                min(max(level, 0.0), n_levels - 1.0),
                n_levels,
                amplitude["maximum_rad_p2p"],
                amplitude["nominal_rad_p2p"],
            )
            return asdict(a)

        row["amplitude"] = {
            "mean": amp(row["mean"]),
            "ci_t": [amp(row["ci_t"][0]), amp(row["ci_t"][1])],
            "ci_bootstrap": [amp(row["ci_bootstrap"][0]), amp(row["ci_bootstrap"][1])],
            "modes": [amp(float(m)) for m in s.modes],
            "reference_dof": amplitude.get("reference_dof"),
        }
    return row


def distribution_checks(counts: np.ndarray) -> dict[str, Any]:
    out: dict[str, Any] = {}
    try:
        fit = stats.chi_square_normal_fit(counts)
        out["chi_square_normal"] = {
            "statistic": _num(fit.statistic),
            "df": fit.df,
            "p": _num(fit.p),
            "bins": [list(b) for b in fit.bins],
            "expected": [float(e) for e in fit.expected],
            "warnings": list(fit.warnings),
            "rule": "one bin per level, outer bins open; adjacent bins merged until each "
            "expects >= 5; df = bins - 3",
        }
    except stats.StatsError as exc:
        out["chi_square_normal"] = {"error": str(exc)}
    sw = stats.shapiro_wilk(counts)
    out["shapiro_wilk"] = {
        "w": _num(sw.w),
        "p": _num(sw.p),
        "note": sw.note,
        "n_range": [stats.SHAPIRO_MIN_N, stats.SHAPIRO_MAX_N],
    }
    try:
        b = stats.sarle_bimodality(counts)
        out["bimodality"] = {
            "sarle_coefficient": _num(b.coefficient),
            "threshold": b.threshold,
            "suggests_bimodal": b.suggests_bimodal,
            "skewness": _num(b.skewness),
            "excess_kurtosis": _num(b.excess_kurtosis),
        }
    except stats.StatsError as exc:
        out["bimodality"] = {"error": str(exc)}
    return out


def planner(
    sd: float | None, n: int, half_widths: tuple[float, ...] = (1.0, 0.75, 0.5, 0.25)
) -> dict[str, Any] | None:
    """Sample sizes for chosen 95% CI half-widths (levels), from the observed SD."""
    if sd is None or not sd > 0:
        return None
    return {
        "sd": sd,
        "current_n": n,
        "current_half_width": _num(stats.ci_half_width(sd, n)),
        "rows": [
            {"half_width": hw, "n": stats.sample_size_for_half_width(sd, hw)} for hw in half_widths
        ],
    }


def comparison_dict(counts1: np.ndarray, counts2: np.ndarray) -> dict[str, Any]:
    try:
        c = stats.compare(counts1, counts2)
    except stats.StatsError as exc:
        return {"error": str(exc)}

    def tt(t: stats.TTest) -> dict[str, Any]:
        return {"t": _num(t.t), "df": _num(t.df), "p": _num(t.p)}

    return {
        "n1": c.n1,
        "n2": c.n2,
        "student": tt(c.student),
        "welch": tt(c.welch),
        "hedges_g": _num(c.hedges_g),
        "mann_whitney": {
            "u": _num(c.mann_whitney.u),
            "z": _num(c.mann_whitney.z),
            "p": _num(c.mann_whitney.p),
            "method": c.mann_whitney.method,
        },
        "chi_square_homogeneity": {
            "statistic": _num(c.chi_square.statistic),
            "df": c.chi_square.df,
            "p": _num(c.chi_square.p),
            "warnings": list(c.chi_square.warnings),
        },
    }


@dataclass
class ExperimentData:
    """Counts and exclusions of one experiment, read once per request."""

    experiment: Experiment
    conditions: list[queries.ConditionInfo]
    counts: dict[int, np.ndarray]
    excluded: dict[int, list[str]]
    tally: queries.Tally


def load(session: Session, experiment: Experiment) -> ExperimentData:
    conds = queries.condition_infos(session, experiment.id)
    excluded = queries.exclusion_details(session, experiment)
    t = queries.tally(session, experiment.id, {c.id: c.n_levels for c in conds}, excluded.per_level)
    return ExperimentData(experiment, conds, t.counts, excluded.reasons, t)


def _amp_info(c: queries.ConditionInfo) -> dict[str, Any]:
    return {
        "maximum_rad_p2p": c.maximum_rad_p2p,
        "maximum_pct_p2p": c.maximum_pct_p2p,
        "nominal_rad_p2p": c.reference_nominal_p2p_rad,
        "reference_dof": c.reference_dof,
    }


def pooled_counts(
    parts: list[tuple[queries.ConditionInfo, np.ndarray]],
) -> tuple[np.ndarray, dict[str, Any] | None]:
    """Sum of counts over conditions with the same number of levels; the amplitude translation
    only when every pooled set has the same maximum (else a level means different amplitudes)."""
    sizes = {c.n_levels for c, _ in parts}
    if len(sizes) != 1:
        raise AnalysisError(
            f"pool: conditions with different numbers of levels cannot be pooled ({sorted(sizes)})"
        )
    total = np.sum([cnt for _, cnt in parts], axis=0)
    maxima = {
        (round(c.maximum_rad_p2p, 9), round(c.reference_nominal_p2p_rad, 9)) for c, _ in parts
    }
    amp = _amp_info(parts[0][0]) if len(maxima) == 1 else None
    return total, amp


def rules_changed_after_data(session: Session, experiment: Experiment) -> list[int]:
    """The versions seen by (non-preview) participants whose exclusion rules differ from the
    current ones: rules are to be stated before data arrive, so the results page says when
    they were not."""
    from sqlalchemy import select

    from app.models import ExperimentVersion, Participant

    seen = set(
        session.scalars(
            select(Participant.experiment_version)
            .where(Participant.experiment_id == experiment.id, Participant.is_preview.is_(False))
            .distinct()
        )
    )
    current = ExclusionRules.model_validate(experiment.exclusion_rules or {}).model_dump()
    changed = []
    for v in session.scalars(
        select(ExperimentVersion).where(ExperimentVersion.experiment_id == experiment.id)
    ):
        rules = (v.snapshot or {}).get("exclusion_rules") or {}
        if v.version in seen and ExclusionRules.model_validate(rules).model_dump() != current:
            changed.append(v.version)
    return sorted(changed)


def experiment_report(
    session: Session,
    experiment: Experiment,
    bootstrap_seed: int = DEFAULT_BOOTSTRAP_SEED,
    data: ExperimentData | None = None,
    planner_half_width: float | None = None,
) -> dict[str, Any]:
    data = data or load(session, experiment)
    rows = []
    for c in data.conditions:
        rows.append(
            summary_row(
                f"condition-{c.id}", c.label, data.counts[c.id], _amp_info(c), bootstrap_seed
            )
        )
        rows[-1]["condition_id"] = c.id
        rows[-1]["set_id"] = c.set_id
        rows[-1]["target_n"] = c.target_n
    pooled = None
    if len(data.conditions) > 1:
        try:
            total, amp = pooled_counts([(c, data.counts[c.id]) for c in data.conditions])
            pooled = summary_row("all", "All", total, amp, bootstrap_seed)
        except AnalysisError as exc:
            pooled = {"error": str(exc)}
    views = queries.views_per_level(session, experiment.id)
    main_counts = (
        np.asarray(pooled["counts"])
        if pooled and "counts" in pooled
        else (data.counts[data.conditions[0].id] if data.conditions else None)
    )
    rules = ExclusionRules.model_validate(experiment.exclusion_rules or {})
    comparisons = []
    for i, a in enumerate(data.conditions):
        for b in data.conditions[i + 1 :]:
            if a.n_levels == b.n_levels:
                comparisons.append(
                    {
                        "a": f"condition-{a.id}",
                        "b": f"condition-{b.id}",
                        **comparison_dict(data.counts[a.id], data.counts[b.id]),
                    }
                )
    report: dict[str, Any] = {
        "experiment": {
            "slug": experiment.slug,
            "title": experiment.title,
            "status": experiment.status,
            "version": experiment.current_version,
        },
        "conditions": rows,
        "pooled": pooled,
        "comparisons": comparisons,
        "distribution": {
            r["key"]: distribution_checks(np.asarray(r["counts"]))
            for r in rows + ([pooled] if pooled and "counts" in pooled else [])
        },
        "planner": None,
        "funnel": asdict(queries.funnel(session, experiment.id, data.tally)),
        "median_time_to_choose_s": queries.median_time_to_choose_s(
            session, experiment.id, data.tally
        ),
        "views_per_level": [
            {"condition_id": cid, "level": lv, "plays": n} for (cid, lv), n in sorted(views.items())
        ],
        "exclusions": {
            "rules": rules.model_dump(),
            "stated": rules.describe(),
            "n_excluded": len(data.excluded),
            "participants": [
                {"participant_id": pid, "reasons": reasons}
                for pid, reasons in sorted(data.excluded.items())
            ],
            "changed_after_data": rules_changed_after_data(session, experiment),
        },
        "bootstrap": {
            "method": "percentile",
            "resamples": BOOTSTRAP_RESAMPLES,
            "seed": bootstrap_seed,
        },
        "confidence": 0.95,
    }
    if main_counts is not None:
        s = stats.describe(main_counts)
        report["planner"] = planner(_num(s.sd), s.n)
        if report["planner"] is not None and planner_half_width is not None:
            if not planner_half_width > 0:
                raise AnalysisError("half_width: must be a positive number of levels")
            report["planner"]["requested"] = {
                "half_width": planner_half_width,
                "n": stats.sample_size_for_half_width(s.sd, planner_half_width),
            }
    return report
