"""Within-subject statistics of a study, as pure functions on per-participant values.

A study shows several sets to each participant, so two sets are compared on the same people:
the paired t-test and the Wilcoxon signed-rank test on the per-participant differences, with the
standardised mean difference d_z = mean(d) / sd(d) and its exact CI (inverting the noncentral t
distribution of the t statistic, sqrt(n) d_z); Friedman's test across the k sets of a block with
Kendall's W; and, where a set is shown twice, the test-retest agreement of the two choices.

Inputs are arrays of equal length, one entry per participant (the caller pairs them: the first
presentation of each set, participants who answered both). Nothing here touches the database.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import optimize
from scipy import stats as sps
from statsmodels.stats.proportion import proportion_confint

from app.analysis.stats import StatsError

CONFIDENCE = 0.95


def _paired(x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(x, dtype=float)
    b = np.asarray(y, dtype=float)
    if a.ndim != 1 or a.shape != b.shape:
        raise StatsError("paired samples must be 1-D and of equal length")
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise StatsError("paired samples must be finite")
    return a, b


def noncentral_t_ci(t: float, df: float, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The CI of the noncentrality parameter given an observed t (Steiger and Fouladi's
    inversion): the ncp for which t is the upper and the lower (1 - confidence)/2 quantile."""
    if not (math.isfinite(t) and df > 0):
        return (math.nan, math.nan)
    alpha = (1.0 - confidence) / 2.0

    def solve(target: float) -> float:
        # nct.cdf(t; ncp) falls monotonically in ncp; bracket the root around t.
        f = lambda ncp: float(sps.nct.cdf(t, df, ncp)) - target  # noqa: E731
        span = 10.0 + 2.0 * abs(t)
        lo, hi = t - span, t + span
        while f(lo) < 0:
            lo -= span
        while f(hi) > 0:
            hi += span
        return float(optimize.brentq(f, lo, hi, xtol=1e-10))

    return (solve(1.0 - alpha), solve(alpha))


@dataclass(frozen=True)
class PairedComparison:
    n: int  # participants with both values
    mean_a: float
    mean_b: float
    mean_difference: float  # b - a
    sd_difference: float
    difference_ci: tuple[float, float]  # t interval of the mean difference
    t: float
    df: float
    p_t: float
    wilcoxon_w: float
    p_wilcoxon: float
    wilcoxon_method: str
    d_z: float
    d_z_ci: tuple[float, float]


def paired_comparison(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray,
                      confidence: float = CONFIDENCE) -> PairedComparison:
    """Paired t-test (scipy.stats.ttest_rel) and Wilcoxon signed-rank test
    (scipy.stats.wilcoxon, zero differences dropped as in Wilcoxon's original test) of b - a."""
    x, y = _paired(a, b)
    n = int(x.size)
    if n < 2:
        raise StatsError("a paired comparison needs at least 2 participants with both values")
    d = y - x
    mean_d = float(d.mean())
    sd_d = float(d.std(ddof=1))
    df = float(n - 1)
    if sd_d == 0.0:
        # Every participant moved by the same amount: no test is defined.
        nan2 = (math.nan, math.nan)
        return PairedComparison(n, float(x.mean()), float(y.mean()), mean_d, 0.0,
                                (mean_d, mean_d), math.nan, df, math.nan, math.nan, math.nan,
                                "undefined (no variation)", math.nan, nan2)
    tt = sps.ttest_rel(y, x)
    half = float(sps.t.ppf(0.5 + confidence / 2.0, df)) * sd_d / math.sqrt(n)
    if np.count_nonzero(d) == 0:
        w, p_w, method = math.nan, math.nan, "undefined (every difference is 0)"
    else:
        wr = sps.wilcoxon(y, x, zero_method="wilcox")
        w, p_w = float(wr.statistic), float(wr.pvalue)
        method = _wilcoxon_method(d)
    nct_lo, nct_hi = noncentral_t_ci(float(tt.statistic), df, confidence)
    root_n = math.sqrt(n)
    return PairedComparison(
        n=n, mean_a=float(x.mean()), mean_b=float(y.mean()), mean_difference=mean_d,
        sd_difference=sd_d, difference_ci=(mean_d - half, mean_d + half),
        t=float(tt.statistic), df=df, p_t=float(tt.pvalue), wilcoxon_w=w, p_wilcoxon=p_w,
        wilcoxon_method=method, d_z=mean_d / sd_d, d_z_ci=(nct_lo / root_n, nct_hi / root_n),
    )


def _wilcoxon_method(d: np.ndarray) -> str:
    """The null distribution scipy's `method="auto"` uses for these differences."""
    nonzero = np.abs(d[d != 0])
    ties = len(np.unique(nonzero)) < nonzero.size
    if d.size <= 50 and not ties and nonzero.size == d.size:
        return "exact"
    if d.size <= 13:
        return "permutation (every sign flip)"
    return "normal approximation (tie-corrected)"


@dataclass(frozen=True)
class Friedman:
    n: int  # participants with a value for every set
    k: int  # sets
    chi2: float
    df: int
    p: float
    kendall_w: float  # chi2 / (n (k - 1)): 0 no agreement on the sets' order, 1 complete


def friedman(values: np.ndarray | Sequence[Sequence[float]]) -> Friedman:
    """Friedman's test of k related samples (scipy.stats.friedmanchisquare, tie-corrected):
    `values` is (participants, sets)."""
    m = np.asarray(values, dtype=float)
    if m.ndim != 2:
        raise StatsError("Friedman's test takes a (participants, sets) table")
    n, k = m.shape
    if k < 3:
        raise StatsError("Friedman's test needs at least 3 sets (for 2, use the paired tests)")
    if n < 2:
        raise StatsError("Friedman's test needs at least 2 participants with every set")
    if not np.isfinite(m).all():
        raise StatsError("Friedman's test: every value must be finite")
    if np.all(m == m[:, :1]):
        return Friedman(n, k, math.nan, k - 1, math.nan, math.nan)
    res = sps.friedmanchisquare(*m.T)
    chi2 = float(res.statistic)
    return Friedman(n, k, chi2, k - 1, float(res.pvalue), chi2 / (n * (k - 1)))


@dataclass(frozen=True)
class Consistency:
    n: int  # participants with both presentations answered
    spearman: float
    spearman_ci: tuple[float, float]
    p_spearman: float
    identical: int  # participants whose two choices are the same level
    identical_share: float
    identical_ci: tuple[float, float]  # Wilson score interval


def spearman_ci(rho: float, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Fisher-z interval of Spearman's rho with Bonett and Wright's (2000) standard error,
    sqrt((1 + rho^2 / 2) / (n - 3))."""
    if n < 4 or not math.isfinite(rho):
        return (math.nan, math.nan)
    r = min(max(rho, -0.999999), 0.999999)
    z = math.atanh(r)
    se = math.sqrt((1.0 + r * r / 2.0) / (n - 3))
    q = float(sps.norm.ppf(0.5 + confidence / 2.0))
    return (math.tanh(z - q * se), math.tanh(z + q * se))


def consistency(first: Sequence[float] | np.ndarray, second: Sequence[float] | np.ndarray,
                confidence: float = CONFIDENCE) -> Consistency:
    """Test-retest agreement of a set shown twice: Spearman's rho over participants between the
    first and the second choice, and the share of participants who chose the same level."""
    x, y = _paired(first, second)
    n = int(x.size)
    if n < 2:
        raise StatsError("consistency needs at least 2 participants who answered both")
    same = int(np.count_nonzero(x == y))
    lo, hi = proportion_confint(same, n, alpha=1.0 - confidence, method="wilson")
    if np.all(x == x[0]) or np.all(y == y[0]):
        rho, p = math.nan, math.nan  # a constant column has no rank correlation
    else:
        res = sps.spearmanr(x, y)
        rho, p = float(res.statistic), float(res.pvalue)
    return Consistency(n, rho, spearman_ci(rho, n, confidence), p, same, same / n,
                       (float(lo), float(hi)))
