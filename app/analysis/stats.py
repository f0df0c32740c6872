"""The statistics of the paper's Table 2 and beyond, as pure functions on choice counts.

Every function takes `counts`: a 1-D sequence whose entry k is the number of participants who
picked level k (levels 0..N-1, the paper's labels). SQL returns exactly these counts per
(condition, level), so the analysis of 100,000 choices costs O(N) here, not O(n). Results are
plain frozen dataclasses; nothing here touches the database or the clock.

Conventions: SD is the sample SD (ddof = 1), as the paper's S_x; confidence intervals of the mean
use the t distribution with n - 1 degrees of freedom, as the paper's Section 5 says. All random
draws (bootstrap) come from a `numpy.random.Generator` the caller passes in.

About the paper's Table 2: its own means and SDs reproduce the pooled row's CI, [2.720, 3.920],
and a Student's t-test of experiments 1 and 2 (p about 0.27). The CIs it prints for experiments 1,
2 and 3 do not follow from the printed means and SDs with a t interval (e.g. experiment 3 prints
[1.169, 4.715], which is not even centred on 3.20); we compute the standard interval and do not
fit to those numbers. See tests/app/test_stats.py.

Just over 500 lines: one family of pure functions (descriptives, intervals, tests, planning) whose
conventions above hold for all of them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import special
from scipy import stats as sps

SHAPIRO_MIN_N = 3
# scipy's Shapiro-Wilk (Royston's AS R94) is documented as accurate up to n = 5000.
SHAPIRO_MAX_N = 5000
# Sarle's coefficient above this value (that of a uniform distribution) suggests bimodality.
SARLE_THRESHOLD = 5.0 / 9.0
MIN_EXPECTED = 5.0


class StatsError(ValueError):
    """Input that a statistic cannot use; the message names the parameter."""


def as_counts(counts: Sequence[int] | np.ndarray, name: str = "counts") -> np.ndarray:
    """Validate and return counts as a 1-D int64 array."""
    arr = np.asarray(counts)
    if arr.ndim != 1 or arr.size == 0:
        raise StatsError(f"{name} must be a non-empty 1-D sequence of counts per level")
    if not np.issubdtype(arr.dtype, np.integer) and (
        not np.all(np.isfinite(arr)) or not np.all(arr == np.round(arr))
    ):
        raise StatsError(f"{name} must hold whole numbers")
    arr = arr.astype(np.int64)
    if np.any(arr < 0):
        raise StatsError(f"{name} must not be negative")
    return arr


def counts_from_choices(levels: Sequence[int], n_levels: int) -> np.ndarray:
    """Counts per level from raw choices (levels 0..n_levels-1)."""
    if n_levels < 2:
        raise StatsError("n_levels must be at least 2")
    arr = np.asarray(levels, dtype=np.int64)
    if arr.size and (arr.min() < 0 or arr.max() >= n_levels):
        raise StatsError(f"levels must lie in 0..{n_levels - 1}")
    return np.bincount(arr, minlength=n_levels).astype(np.int64)


def _moments(counts: np.ndarray) -> tuple[int, float, float]:
    """(n, mean, sample variance with ddof 1; nan when n < 2)."""
    levels = np.arange(counts.size, dtype=float)
    n = int(counts.sum())
    if n == 0:
        return 0, math.nan, math.nan
    mean = float(counts @ levels) / n
    if n < 2:
        return n, mean, math.nan
    var = float(counts @ (levels - mean) ** 2) / (n - 1)
    return n, mean, var


def modes(counts: Sequence[int] | np.ndarray) -> tuple[int, ...]:
    """Every level with the highest count (ties all shown, as the paper's "2,3 (tie)")."""
    c = as_counts(counts)
    if c.sum() == 0:
        return ()
    return tuple(int(k) for k in np.flatnonzero(c == c.max()))


def median(counts: Sequence[int] | np.ndarray) -> float:
    """Sample median (mean of the two middle values when n is even), as numpy.median."""
    c = as_counts(counts)
    n = int(c.sum())
    if n == 0:
        return math.nan
    cum = np.cumsum(c)
    lo = int(np.searchsorted(cum, (n - 1) // 2 + 1))  # level of the ((n-1)//2)-th value, 0-based
    hi = int(np.searchsorted(cum, n // 2 + 1))
    return (lo + hi) / 2.0


def t_interval(mean: float, sd: float, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Confidence interval of the mean from the t distribution with n - 1 df (paper, Sec. 5)."""
    _check_confidence(confidence)
    if n < 2 or not math.isfinite(sd):
        return (math.nan, math.nan)
    half = float(sps.t.ppf(0.5 + confidence / 2.0, n - 1)) * sd / math.sqrt(n)
    return (mean - half, mean + half)


def _check_confidence(confidence: float) -> None:
    if not 0.0 < confidence < 1.0:
        raise StatsError("confidence must lie strictly between 0 and 1")


@dataclass(frozen=True)
class Summary:
    """One row of Table 2 (in levels)."""

    n: int
    mean: float
    sd: float
    modes: tuple[int, ...]
    median: float
    ci_low: float
    ci_high: float
    confidence: float = 0.95


def describe(counts: Sequence[int] | np.ndarray, confidence: float = 0.95) -> Summary:
    """n, mean x-hat, SD S_x (ddof 1), every tied mode, median and the t-based CI."""
    c = as_counts(counts)
    n, mean, var = _moments(c)
    sd = math.sqrt(var) if math.isfinite(var) else math.nan
    lo, hi = t_interval(mean, sd, n, confidence)
    return Summary(n, mean, sd, modes(c), median(c), lo, hi, confidence)


@dataclass(frozen=True)
class Interval:
    low: float
    high: float
    confidence: float
    method: str
    n_resamples: int = 0


def bootstrap_ci(
    counts: Sequence[int] | np.ndarray,
    rng: np.random.Generator,
    *,
    n_resamples: int = 10_000,
    confidence: float = 0.95,
) -> Interval:
    """Percentile bootstrap CI of the mean.

    Resampling n choices with replacement from the observed ones is a multinomial draw with the
    observed proportions, so we draw the counts directly: the same distribution as resampling the
    raw data, at O(N) per resample.
    """
    c = as_counts(counts)
    _check_confidence(confidence)
    if n_resamples < 100:
        raise StatsError("n_resamples must be at least 100")
    n = int(c.sum())
    if n < 2:
        return Interval(math.nan, math.nan, confidence, "percentile bootstrap", n_resamples)
    draws = rng.multinomial(n, c / n, size=n_resamples)
    means = draws @ np.arange(c.size, dtype=float) / n
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(means, [alpha, 1.0 - alpha])
    return Interval(float(lo), float(hi), confidence, "percentile bootstrap", n_resamples)


@dataclass(frozen=True)
class TTest:
    t: float
    df: float
    p: float
    equal_var: bool


def t_test_from_stats(
    mean1: float, sd1: float, n1: int, mean2: float, sd2: float, n2: int, *, equal_var: bool
) -> TTest:
    """Two-sided two-sample t-test from summary statistics: Student's (pooled variance) when
    equal_var, else Welch's with the Welch-Satterthwaite df."""
    if n1 < 2 or n2 < 2:
        raise StatsError("each sample needs n >= 2 for a t-test")
    v1, v2 = sd1**2, sd2**2
    if equal_var:
        df = float(n1 + n2 - 2)
        sp2 = ((n1 - 1) * v1 + (n2 - 1) * v2) / df
        se = math.sqrt(sp2 * (1.0 / n1 + 1.0 / n2))
    else:
        a, b = v1 / n1, v2 / n2
        se = math.sqrt(a + b)
        denom = a**2 / (n1 - 1) + b**2 / (n2 - 1)
        df = (a + b) ** 2 / denom if denom > 0 else math.nan
    if se == 0:
        return TTest(math.nan, df, math.nan, equal_var)
    t = (mean1 - mean2) / se
    p = float(2.0 * sps.t.sf(abs(t), df))
    return TTest(float(t), float(df), p, equal_var)


def t_test(
    counts1: Sequence[int] | np.ndarray, counts2: Sequence[int] | np.ndarray, *, equal_var: bool
) -> TTest:
    """Student's (equal_var=True) or Welch's two-sided t-test of two choice distributions."""
    n1, m1, v1 = _moments(as_counts(counts1, "counts1"))
    n2, m2, v2 = _moments(as_counts(counts2, "counts2"))
    if n1 < 2 or n2 < 2:
        raise StatsError("each sample needs n >= 2 for a t-test")
    return t_test_from_stats(m1, math.sqrt(v1), n1, m2, math.sqrt(v2), n2, equal_var=equal_var)


def hedges_g(counts1: Sequence[int] | np.ndarray, counts2: Sequence[int] | np.ndarray) -> float:
    """Hedges' g: Cohen's d on the pooled SD times the exact small-sample correction
    J(df) = Gamma(df/2) / (sqrt(df/2) Gamma((df-1)/2)), df = n1 + n2 - 2."""
    n1, m1, v1 = _moments(as_counts(counts1, "counts1"))
    n2, m2, v2 = _moments(as_counts(counts2, "counts2"))
    if n1 < 2 or n2 < 2:
        raise StatsError("each sample needs n >= 2 for Hedges' g")
    df = n1 + n2 - 2
    sp = math.sqrt(((n1 - 1) * v1 + (n2 - 1) * v2) / df)
    if sp == 0:
        return math.nan
    j = math.exp(special.gammaln(df / 2) - special.gammaln((df - 1) / 2)) / math.sqrt(df / 2)
    return float(j * (m1 - m2) / sp)


@dataclass(frozen=True)
class MannWhitney:
    u: float  # U of the first sample, as scipy.stats.mannwhitneyu returns
    z: float
    p: float
    method: str = "normal approximation, tie-corrected, continuity-corrected"


def mann_whitney(
    counts1: Sequence[int] | np.ndarray, counts2: Sequence[int] | np.ndarray
) -> MannWhitney:
    """Two-sided Mann-Whitney U on ordinal choices. Choices on N levels are full of ties, so the
    exact null distribution does not apply: the normal approximation with the tie-corrected
    variance and a continuity correction (scipy's `method="asymptotic"`)."""
    a = as_counts(counts1, "counts1")
    b = as_counts(counts2, "counts2")
    if a.size != b.size:
        raise StatsError("counts1 and counts2 must have the same number of levels")
    n1, n2 = int(a.sum()), int(b.sum())
    if n1 == 0 or n2 == 0:
        raise StatsError("each sample needs at least one choice for Mann-Whitney U")
    c = a + b
    n = n1 + n2
    midrank = np.cumsum(c) - c + (c + 1) / 2.0  # average rank of each tied level
    u1 = float(a @ midrank) - n1 * (n1 + 1) / 2.0
    mu = n1 * n2 / 2.0
    tie = float(np.sum(c.astype(float) ** 3 - c))
    var = n1 * n2 / 12.0 * ((n + 1) - tie / (n * (n - 1))) if n > 1 else 0.0
    if var <= 0:
        return MannWhitney(u1, math.nan, math.nan)
    u = max(u1, n1 * n2 - u1)
    z = (u - mu - 0.5) / math.sqrt(var)
    p = min(1.0, float(2.0 * sps.norm.sf(z)))
    return MannWhitney(u1, float(z), p)


@dataclass(frozen=True)
class ChiSquare:
    statistic: float
    df: int
    p: float
    expected: tuple[float, ...]
    warnings: tuple[str, ...] = ()
    bins: tuple[tuple[int, int], ...] = field(default=())  # (first level, last level) per bin


def chi_square_homogeneity(
    counts1: Sequence[int] | np.ndarray, counts2: Sequence[int] | np.ndarray
) -> ChiSquare:
    """Pearson's chi-square test that two choice distributions are the same (2 x K table,
    levels nobody chose dropped; no Yates correction)."""
    a = as_counts(counts1, "counts1")
    b = as_counts(counts2, "counts2")
    if a.size != b.size:
        raise StatsError("counts1 and counts2 must have the same number of levels")
    if a.sum() == 0 or b.sum() == 0:
        raise StatsError("each sample needs at least one choice for the chi-square test")
    keep = (a + b) > 0
    table = np.vstack([a[keep], b[keep]]).astype(float)
    if table.shape[1] < 2:
        return ChiSquare(0.0, 0, 1.0, tuple(table.ravel()), ("all choices on one level",))
    expected = table.sum(axis=1, keepdims=True) * table.sum(axis=0, keepdims=True) / table.sum()
    stat = float(np.sum((table - expected) ** 2 / expected))
    df = table.shape[1] - 1
    p = float(sps.chi2.sf(stat, df))
    return ChiSquare(
        stat,
        df,
        p,
        tuple(float(x) for x in expected.ravel()),
        _small_expected_warnings(expected.ravel()),
    )


def _small_expected_warnings(expected: np.ndarray) -> tuple[str, ...]:
    # Cochran's rule: the chi-square approximation wants no expected count below 1 and at
    # most 20% of them below 5.
    small = int(np.sum(expected < MIN_EXPECTED))
    if expected.min() < 1.0 or small > 0.2 * expected.size:
        return (
            f"{small} of {expected.size} expected counts are below {MIN_EXPECTED:g} "
            f"(smallest {expected.min():.2f}): the chi-square p-value is unreliable",
        )
    return ()


def chi_square_normal_fit(counts: Sequence[int] | np.ndarray) -> ChiSquare:
    """Chi-square goodness of fit of the choices to a normal with the sample mean and SD.

    Binning rule: one bin per level k covering [k - 1/2, k + 1/2), the two outermost bins open to
    -inf and +inf so the normal's whole mass is counted; then adjacent bins are merged, from each
    end inward, until every bin expects at least 5 choices. df = bins - 1 - 2 (two fitted
    parameters). With fewer than 4 bins left there is no test (df < 1): p is nan and a warning
    says so.
    """
    c = as_counts(counts)
    n, mean, var = _moments(c)
    if n < 3 or not var > 0:
        raise StatsError("the normal fit needs at least 3 choices that are not all equal")
    sd = math.sqrt(var)
    k = c.size
    edges = np.arange(k + 1) - 0.5
    cdf = sps.norm.cdf(edges, mean, sd)
    cdf[0], cdf[-1] = 0.0, 1.0
    probs = np.diff(cdf)
    bins = [[i, i] for i in range(k)]
    obs = [float(x) for x in c]
    exp = [float(x) * n for x in probs]
    # Merge from the low end, then from the high end, then (if the middle is still thin) the
    # smallest bin into its smaller neighbour.
    while len(exp) > 1 and exp[0] < MIN_EXPECTED:
        _merge(bins, obs, exp, 0)
    while len(exp) > 1 and exp[-1] < MIN_EXPECTED:
        _merge(bins, obs, exp, len(exp) - 2)
    while len(exp) > 1 and min(exp) < MIN_EXPECTED:
        i = int(np.argmin(exp))
        j = i - 1 if i == len(exp) - 1 or (i > 0 and exp[i - 1] < exp[i + 1]) else i
        _merge(bins, obs, exp, j)
    o, e = np.asarray(obs), np.asarray(exp)
    df = len(e) - 3
    stat = float(np.sum((o - e) ** 2 / e))
    warnings: list[str] = []
    if df < 1:
        warnings.append(
            f"only {len(e)} bins expect at least {MIN_EXPECTED:g} choices: too few for a test "
            "(need 4); collect more data"
        )
        p = math.nan
    else:
        p = float(sps.chi2.sf(stat, df))
    return ChiSquare(
        stat, max(df, 0), p, tuple(exp), tuple(warnings), tuple((b[0], b[1]) for b in bins)
    )


def _merge(bins: list[list[int]], obs: list[float], exp: list[float], i: int) -> None:
    """Merge bin i + 1 into bin i."""
    bins[i][1] = bins[i + 1][1]
    obs[i] += obs.pop(i + 1)
    exp[i] += exp.pop(i + 1)
    bins.pop(i + 1)


@dataclass(frozen=True)
class Shapiro:
    w: float
    p: float
    note: str = ""


def shapiro_wilk(counts: Sequence[int] | np.ndarray) -> Shapiro:
    """Shapiro-Wilk W and p for 3 <= n <= 5000 (scipy's algorithm's documented range); outside
    it, nan with a note saying why."""
    c = as_counts(counts)
    n = int(c.sum())
    if n < SHAPIRO_MIN_N:
        return Shapiro(math.nan, math.nan, f"needs n >= {SHAPIRO_MIN_N} (n = {n})")
    if n > SHAPIRO_MAX_N:
        return Shapiro(
            math.nan,
            math.nan,
            f"not computed for n > {SHAPIRO_MAX_N} (n = {n}): p is unreliable there",
        )
    if np.count_nonzero(c) < 2:
        return Shapiro(math.nan, math.nan, "all choices on one level")
    raw = np.repeat(np.arange(c.size, dtype=float), c)
    res = sps.shapiro(raw)
    return Shapiro(float(res.statistic), float(res.pvalue))


@dataclass(frozen=True)
class Bimodality:
    coefficient: float  # Sarle's bimodality coefficient
    skewness: float  # sample skewness G1 (bias-corrected)
    excess_kurtosis: float  # sample excess kurtosis G2 (bias-corrected)
    threshold: float = SARLE_THRESHOLD
    suggests_bimodal: bool = False


def sarle_bimodality(counts: Sequence[int] | np.ndarray) -> Bimodality:
    """Sarle's bimodality coefficient b = (G1^2 + 1) / (G2 + 3 (n-1)^2 / ((n-2)(n-3))) with the
    bias-corrected sample skewness G1 and excess kurtosis G2 (SAS's definition). b > 5/9 (the
    uniform distribution's value) suggests a bimodal or flat distribution."""
    c = as_counts(counts)
    n = int(c.sum())
    if n < 4:
        raise StatsError("Sarle's coefficient needs n >= 4")
    x = np.arange(c.size, dtype=float)
    mean = float(c @ x) / n
    d = x - mean
    m2 = float(c @ d**2) / n
    if m2 == 0:
        raise StatsError("Sarle's coefficient needs choices that are not all equal")
    m3 = float(c @ d**3) / n
    m4 = float(c @ d**4) / n
    g1 = m3 / m2**1.5
    g2 = m4 / m2**2 - 3.0
    skew = g1 * math.sqrt(n * (n - 1)) / (n - 2)
    kurt = (n - 1) / ((n - 2) * (n - 3)) * ((n + 1) * g2 + 6.0)
    b = (skew**2 + 1.0) / (kurt + 3.0 * (n - 1) ** 2 / ((n - 2) * (n - 3)))
    return Bimodality(b, skew, kurt, SARLE_THRESHOLD, b > SARLE_THRESHOLD)


def ci_half_width(sd: float, n: int, confidence: float = 0.95) -> float:
    """Half-width of the t interval of the mean for a sample of n with SD sd."""
    _check_confidence(confidence)
    if n < 2:
        return math.inf
    return float(sps.t.ppf(0.5 + confidence / 2.0, n - 1)) * sd / math.sqrt(n)


# The planner's smallest half-width (levels): below it no study is plannable (1e-2 levels at an SD
# of 2 already needs over 150,000 participants), and the arithmetic would overflow.
MIN_HALF_WIDTH_LEVELS = 0.01


def sample_size_for_half_width(
    sd: float, half_width: float, confidence: float = 0.95, max_n: int = 1_000_000
) -> int:
    """Smallest n whose t interval half-width, at this SD, is at most half_width (levels)."""
    if not sd > 0 or not math.isfinite(sd):
        raise StatsError("sd must be a positive number")
    if not (half_width >= MIN_HALF_WIDTH_LEVELS and math.isfinite(half_width)):
        raise StatsError(f"half_width must be at least {MIN_HALF_WIDTH_LEVELS} levels")
    _check_confidence(confidence)
    z = float(sps.norm.ppf(0.5 + confidence / 2.0))
    # The normal approximation is a lower bound on n; walk up from there.
    guess = (z * sd / half_width) ** 2
    if guess > max_n:
        raise StatsError(f"half_width needs more than {max_n} participants")
    n = max(2, int(guess))
    while ci_half_width(sd, n, confidence) > half_width:
        n += 1
        if n > max_n:
            raise StatsError(f"half_width needs more than {max_n} participants")
    while n > 2 and ci_half_width(sd, n - 1, confidence) <= half_width:
        n -= 1
    return n


@dataclass(frozen=True)
class Amplitude:
    """A level (or mean level) in the stimulus set's amplitude units."""

    fraction_of_maximum: float
    rad_p2p: float
    pct_of_nominal: float


def level_to_amplitude(
    level: float, n_levels: int, maximum_rad_p2p: float, nominal_rad_p2p: float
) -> Amplitude:
    """amplitude(level) = level / (N - 1) * maximum, through simulation.core.amplitude (the one
    place
    for this arithmetic). Linear in the level, so a mean level maps to the amplitude of the mean,
    as the paper's "the mean corresponds to 17%". A level outside 0..N-1 is a StatsError."""
    from simulation.core.amplitude import AmplitudeError, choice_to_amplitude

    try:
        a = choice_to_amplitude(level, n_levels, maximum_rad_p2p, nominal_rad_p2p)
    except AmplitudeError as exc:
        raise StatsError(str(exc)) from None
    return Amplitude(a.fraction_of_maximum, a.amplitude_rad, float(a.pct_of_nominal))


@dataclass(frozen=True)
class Comparison:
    n1: int
    n2: int
    student: TTest
    welch: TTest
    hedges_g: float
    mann_whitney: MannWhitney
    chi_square: ChiSquare


def compare(counts1: Sequence[int] | np.ndarray, counts2: Sequence[int] | np.ndarray) -> Comparison:
    """Every two-sample test the dashboard shows."""
    a = as_counts(counts1, "counts1")
    b = as_counts(counts2, "counts2")
    if a.size != b.size:
        width = max(a.size, b.size)
        a = np.pad(a, (0, width - a.size))
        b = np.pad(b, (0, width - b.size))
    return Comparison(
        int(a.sum()),
        int(b.sum()),
        t_test(a, b, equal_var=True),
        t_test(a, b, equal_var=False),
        hedges_g(a, b),
        mann_whitney(a, b),
        chi_square_homogeneity(a, b),
    )
