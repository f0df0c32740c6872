"""The study's planned model (its `[analysis]` keys), fitted to the long-format rows.

- **Linear mixed model** (statsmodels `MixedLM`, REML): outcome_ij = b0 + x_ij' b + u_i + e_ij,
  u_i ~ N(0, tau^2) one intercept per participant, e_ij ~ N(0, sigma^2). Fixed effects: `set`
  and `block` as treatment-coded factors (the reference is the first set, or block, of the study
  file), `trial_index` as a linear term. CIs and p-values are Wald's (normal), as statsmodels
  reports them.
- **Ordinal alternative** for the 0..N-1 scale (statsmodels `OrderedModel`, logit link): the
  same fixed effects on the cumulative log-odds of the chosen level, with no random intercept
  (statsmodels has no mixed ordinal model), so it treats a participant's rows as independent:
  its CIs are too narrow when participants differ, and it estimates population-averaged, not
  participant-level, effects.

Pure: rows in, frozen results out. A design that cannot be fitted (one participant, a factor
with one level, a singular design) is a StatsError naming why.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from app.analysis.stats import StatsError

OUTCOME_COLUMNS = {"chosen_level": "chosen_level", "amplitude_rad": "amplitude_rad_p2p",
                   "rating": "value"}
# `level` is the rating model's factor (a rating per level); study files name set and block.
FACTORS = ("set", "block", "level")
NUMERIC = ("trial_index", "start_level")  # start_level: the adjustment model's covariate
CONFIDENCE = 0.95


@dataclass(frozen=True)
class Coefficient:
    name: str  # "Intercept", "set[white]" (against the reference), "trial_index"
    estimate: float
    se: float
    ci: tuple[float, float]
    p: float


@dataclass(frozen=True)
class MixedFit:
    outcome: str
    fixed: tuple[str, ...]
    reference: dict[str, str]  # factor -> its reference level
    coefficients: tuple[Coefficient, ...]
    random_intercept_variance: float  # tau^2
    residual_variance: float  # sigma^2
    n_participants: int
    n_rows: int
    converged: bool
    warnings: tuple[str, ...]
    method: str


@dataclass(frozen=True)
class OrdinalFit:
    fixed: tuple[str, ...]
    reference: dict[str, str]
    coefficients: tuple[Coefficient, ...]  # cumulative log-odds; positive: higher levels
    thresholds: tuple[float, ...]  # the cut points between the observed levels, log-odds
    levels: tuple[int, ...]  # the levels observed, in order
    n_participants: int
    n_rows: int
    converged: bool
    warnings: tuple[str, ...]
    method: str


def design(rows: Sequence[Mapping[str, Any]], fixed: Sequence[str],
           order: Mapping[str, Sequence[str]]) -> tuple[pd.DataFrame, dict[str, str]]:
    """The fixed-effects columns (no intercept) and each factor's reference level. `order`
    gives each factor's levels in the study file's order; the first present one is the reference.
    A factor with a single level in the data contributes nothing and is left out."""
    frame = pd.DataFrame(list(rows))
    columns: dict[str, np.ndarray] = {}
    reference: dict[str, str] = {}
    for name in fixed:
        if name in FACTORS:
            values = frame[name].astype(str)
            present = [v for v in order.get(name, []) if v in set(values)]
            present += sorted(set(values) - set(present))
            if len(present) < 2:
                continue
            reference[name] = present[0]
            for level in present[1:]:
                columns[f"{name}[{level}]"] = (values == level).to_numpy(dtype=float)
        elif name in NUMERIC:
            columns[name] = frame[name].to_numpy(dtype=float)
        else:
            raise StatsError(f"fixed: unknown effect {name!r}; one of {FACTORS + NUMERIC}")
    return pd.DataFrame(columns, index=frame.index), reference


def _caught(ws: list[warnings.WarningMessage]) -> tuple[str, ...]:
    return tuple(dict.fromkeys(str(w.message).strip().splitlines()[0] for w in ws))


def _coefs(names: Sequence[str], params: np.ndarray, se: np.ndarray, ci: np.ndarray,
           p: np.ndarray) -> tuple[Coefficient, ...]:
    return tuple(Coefficient(str(n), float(b), float(s), (float(lo), float(hi)), float(pv))
                 for n, b, s, (lo, hi), pv in zip(names, params, se, ci, p, strict=True))


def _check(frame: pd.DataFrame, x: pd.DataFrame, y: np.ndarray) -> int:
    n_participants = int(frame["participant"].nunique())
    if n_participants < 2:
        raise StatsError("the planned model needs at least 2 participants")
    if not np.isfinite(y).all():
        raise StatsError("the outcome has missing values in the rows used")
    if x.shape[1] and np.linalg.matrix_rank(np.column_stack([np.ones(len(x)), x.to_numpy()])) \
            < x.shape[1] + 1:
        raise StatsError("the fixed effects are collinear in these data (a set only in one "
                         "block, or trial_index fixed per set): drop one of them")
    if len(y) <= x.shape[1] + 2:
        raise StatsError(f"too few rows ({len(y)}) for {x.shape[1] + 1} fixed effects and the "
                         "variances")
    return n_participants


def fit_mixed(rows: Sequence[Mapping[str, Any]], outcome: str, fixed: Sequence[str],
              order: Mapping[str, Sequence[str]], confidence: float = CONFIDENCE) -> MixedFit:
    """REML fit of the linear mixed model with a random intercept per participant."""
    import statsmodels.api as sm
    from statsmodels.regression.mixed_linear_model import MixedLM

    if outcome not in OUTCOME_COLUMNS:
        raise StatsError(f"outcome: {outcome!r}; one of {tuple(OUTCOME_COLUMNS)}")
    if not rows:
        raise StatsError("no rows to fit (no answered main trials after exclusions)")
    frame = pd.DataFrame(list(rows))
    y = frame[OUTCOME_COLUMNS[outcome]].to_numpy(dtype=float)
    x, reference = design(rows, fixed, order)
    n_participants = _check(frame, x, y)
    exog = sm.add_constant(x, has_constant="add").rename(columns={"const": "Intercept"})
    groups = frame["participant"].astype(str).to_numpy()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            # statsmodels' default optimisers in turn (bfgs, lbfgs, cg) until one converges.
            result = MixedLM(y, exog, groups=groups).fit(reml=True)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise StatsError(f"the mixed model could not be fitted to these data ({exc})"
                             ) from None
    k = exog.shape[1]
    params = np.asarray(result.fe_params)
    se = np.asarray(result.bse_fe)
    ci = np.asarray(result.conf_int(alpha=1.0 - confidence))[:k]
    p = np.asarray(result.pvalues)[:k]
    tau2 = float(np.asarray(result.cov_re)[0, 0])
    return MixedFit(
        outcome=outcome, fixed=tuple(fixed), reference=reference,
        coefficients=_coefs(list(exog.columns), params, se, ci, p),
        random_intercept_variance=tau2, residual_variance=float(result.scale),
        n_participants=n_participants, n_rows=len(y), converged=bool(result.converged),
        warnings=_caught(caught), method="statsmodels MixedLM, REML",
    )


def fit_ordinal(rows: Sequence[Mapping[str, Any]], fixed: Sequence[str],
                order: Mapping[str, Sequence[str]], confidence: float = CONFIDENCE
                ) -> OrdinalFit:
    """Proportional-odds logit model of the chosen level on the fixed effects."""
    from statsmodels.miscmodels.ordinal_model import OrderedModel

    if not rows:
        raise StatsError("no rows to fit (no answered main trials after exclusions)")
    frame = pd.DataFrame(list(rows))
    levels_y = frame["chosen_level"].to_numpy(dtype=float)
    x, reference = design(rows, fixed, order)
    n_participants = _check(frame, x, levels_y)
    if x.shape[1] == 0:
        raise StatsError("the ordinal model needs at least one fixed effect that varies")
    observed = sorted({int(v) for v in levels_y})
    if len(observed) < 2:
        raise StatsError("the ordinal model needs at least 2 distinct chosen levels")
    endog = pd.Series(pd.Categorical(levels_y.astype(int), categories=observed, ordered=True))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = OrderedModel(endog, x, distr="logit").fit(method="bfgs", disp=False,
                                                             maxiter=2000)
    k = x.shape[1]
    params = np.asarray(result.params)
    se = np.asarray(result.bse)
    ci = np.asarray(result.conf_int(alpha=1.0 - confidence))
    p = np.asarray(result.pvalues)
    # statsmodels parametrises the cut points as the first one, then log increments.
    raw = params[k:]
    cuts = np.concatenate([raw[:1], raw[:1] + np.cumsum(np.exp(raw[1:]))]) if raw.size else raw
    converged = bool(result.mle_retvals.get("converged", True))
    return OrdinalFit(
        fixed=tuple(fixed), reference=reference,
        coefficients=_coefs(list(x.columns), params[:k], se[:k], ci[:k], p[:k]),
        thresholds=tuple(float(c) for c in cuts), levels=tuple(observed),
        n_participants=n_participants, n_rows=len(levels_y), converged=converged,
        warnings=_caught(caught), method="statsmodels OrderedModel, logit, maximum likelihood",
    )


def coefficient(fit: MixedFit | OrdinalFit, name: str) -> Coefficient:
    for c in fit.coefficients:
        if c.name == name:
            return c
    raise StatsError(f"no coefficient {name!r}; the model has "
                     f"{', '.join(c.name for c in fit.coefficients)}")


def finite_or_none(x: float) -> float | None:
    return x if math.isfinite(x) else None
