"""app.analysis.stats against scipy on raw data, and against the paper's own numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats as sps

from app.analysis import stats

N_LEVELS = 10


def _raw(counts: np.ndarray) -> np.ndarray:
    return np.repeat(np.arange(counts.size, dtype=float), counts)


def _random_counts(rng: np.random.Generator, n: int) -> np.ndarray:
    raw = rng.integers(0, N_LEVELS, size=n)
    return stats.counts_from_choices(raw, N_LEVELS)


CASES = [(seed, n) for seed in range(6) for n in (5, 12, 30, 200)]


@pytest.mark.parametrize(("seed", "n"), CASES)
def test_describe_matches_numpy_and_scipy(seed: int, n: int) -> None:
    c = _random_counts(np.random.default_rng(seed), n)
    raw = _raw(c)
    s = stats.describe(c)
    assert s.n == n
    assert s.mean == pytest.approx(raw.mean(), abs=1e-12)
    assert s.sd == pytest.approx(raw.std(ddof=1), abs=1e-12)
    assert s.median == pytest.approx(float(np.median(raw)))
    lo, hi = sps.t.interval(0.95, n - 1, loc=raw.mean(), scale=sps.sem(raw))
    assert (s.ci_low, s.ci_high) == pytest.approx((lo, hi), abs=1e-10)
    mode_res = sps.mode(raw)
    assert float(mode_res.mode) == s.modes[0]  # scipy returns the smallest tied mode


def test_modes_lists_every_tie() -> None:
    assert stats.modes([0, 0, 3, 3, 1, 0, 0, 0, 0, 0]) == (2, 3)
    assert stats.modes([0] * 10) == ()


@pytest.mark.parametrize(("seed", "n"), CASES)
def test_two_sample_tests_match_scipy(seed: int, n: int) -> None:
    rng = np.random.default_rng(100 + seed)
    a = _random_counts(rng, n)
    # A shifted second sample so that p-values are not all near 1.
    b = stats.counts_from_choices(np.clip(rng.integers(0, N_LEVELS, size=n + 3) + 1, 0, 9), 10)
    ra, rb = _raw(a), _raw(b)
    for equal_var in (True, False):
        mine = stats.t_test(a, b, equal_var=equal_var)
        ref = sps.ttest_ind(ra, rb, equal_var=equal_var)
        assert mine.t == pytest.approx(ref.statistic, rel=1e-10)
        assert mine.p == pytest.approx(ref.pvalue, rel=1e-8)
        assert mine.df == pytest.approx(ref.df, rel=1e-10)
    mw = stats.mann_whitney(a, b)
    ref_mw = sps.mannwhitneyu(ra, rb, alternative="two-sided", method="asymptotic")
    assert mw.u == pytest.approx(ref_mw.statistic)
    assert mw.p == pytest.approx(ref_mw.pvalue, rel=1e-9)
    chi = stats.chi_square_homogeneity(a, b)
    keep = (a + b) > 0
    ref_chi = sps.chi2_contingency(np.vstack([a[keep], b[keep]]), correction=False)
    assert chi.statistic == pytest.approx(ref_chi.statistic, rel=1e-10)
    assert chi.df == ref_chi.dof
    assert chi.p == pytest.approx(ref_chi.pvalue, rel=1e-8)


def test_hedges_g_against_its_definition() -> None:
    rng = np.random.default_rng(7)
    a, b = _random_counts(rng, 25), _random_counts(rng, 14)
    ra, rb = _raw(a), _raw(b)
    df = ra.size + rb.size - 2
    sp = math.sqrt(((ra.size - 1) * ra.var(ddof=1) + (rb.size - 1) * rb.var(ddof=1)) / df)
    d = (ra.mean() - rb.mean()) / sp
    j = math.gamma(df / 2) / (math.sqrt(df / 2) * math.gamma((df - 1) / 2))
    assert stats.hedges_g(a, b) == pytest.approx(j * d, rel=1e-10)
    # The usual approximation J ~ 1 - 3 / (4 df - 1) agrees to a few parts in 10^4.
    assert stats.hedges_g(a, b) == pytest.approx((1 - 3 / (4 * df - 1)) * d, rel=1e-3)


@pytest.mark.parametrize("seed", range(4))
def test_shape_statistics_match_scipy(seed: int) -> None:
    c = _random_counts(np.random.default_rng(200 + seed), 40)
    raw = _raw(c)
    sw = stats.shapiro_wilk(c)
    ref = sps.shapiro(raw)
    assert sw.w == pytest.approx(ref.statistic)
    assert sw.p == pytest.approx(ref.pvalue)
    bim = stats.sarle_bimodality(c)
    g1 = sps.skew(raw, bias=False)
    g2 = sps.kurtosis(raw, bias=False)
    n = raw.size
    assert bim.skewness == pytest.approx(g1, rel=1e-10)
    assert bim.excess_kurtosis == pytest.approx(g2, rel=1e-10)
    assert bim.coefficient == pytest.approx(
        (g1**2 + 1) / (g2 + 3 * (n - 1) ** 2 / ((n - 2) * (n - 3))), rel=1e-12
    )


def test_shapiro_limits_are_stated() -> None:
    assert "n >= 3" in stats.shapiro_wilk([1, 1, 0]).note
    big = np.zeros(10, dtype=int)
    big[[2, 3, 4]] = [2000, 2000, 1001]
    res = stats.shapiro_wilk(big)
    assert math.isnan(res.p) and "5000" in res.note


def test_bimodality_separates_two_peaks_from_one() -> None:
    one_peak = [1, 3, 8, 12, 8, 3, 1, 0, 0, 0]
    two_peaks = [2, 9, 3, 1, 0, 0, 1, 3, 9, 2]
    assert not stats.sarle_bimodality(one_peak).suggests_bimodal
    assert stats.sarle_bimodality(two_peaks).suggests_bimodal


def test_normal_fit_matches_scipy_chisquare_on_its_bins() -> None:
    rng = np.random.default_rng(11)
    raw = np.clip(np.round(rng.normal(4.5, 1.8, size=400)), 0, 9).astype(int)
    c = stats.counts_from_choices(raw, 10)
    res = stats.chi_square_normal_fit(c)
    assert all(e >= stats.MIN_EXPECTED for e in res.expected)
    assert sum(res.expected) == pytest.approx(400)
    # The bins cover every level exactly once, in order.
    assert res.bins[0][0] == 0 and res.bins[-1][1] == 9
    assert all(b[0] == a[1] + 1 for a, b in zip(res.bins, res.bins[1:], strict=False))
    obs = [int(c[lo : hi + 1].sum()) for lo, hi in res.bins]
    ref = sps.chisquare(obs, res.expected, ddof=2)
    assert res.statistic == pytest.approx(ref.statistic)
    assert res.p == pytest.approx(ref.pvalue)
    assert res.df == len(res.bins) - 3
    # Data drawn from a (discretised) normal should not be rejected at 1%.
    assert res.p > 0.01


def test_normal_fit_warns_when_too_few_bins() -> None:
    res = stats.chi_square_normal_fit([1, 2, 3, 2, 1, 0, 0, 0, 0, 0])
    assert math.isnan(res.p)
    assert res.warnings and "too few" in res.warnings[0]


def test_small_expected_counts_warn() -> None:
    res = stats.chi_square_homogeneity([1, 2, 0, 0], [0, 1, 2, 1])
    assert res.warnings


def test_bootstrap_close_to_scipy_and_reproducible() -> None:
    c = _random_counts(np.random.default_rng(3), 60)
    a = stats.bootstrap_ci(c, np.random.default_rng(42), n_resamples=20_000)
    b = stats.bootstrap_ci(c, np.random.default_rng(42), n_resamples=20_000)
    assert a == b
    ref = sps.bootstrap(
        (_raw(c),),
        np.mean,
        n_resamples=20_000,
        method="percentile",
        rng=np.random.default_rng(5),
    ).confidence_interval
    # Two Monte Carlo estimates of the same quantiles: SE about 0.01 level each at this size.
    assert a.low == pytest.approx(ref.low, abs=0.06)
    assert a.high == pytest.approx(ref.high, abs=0.06)
    t = stats.describe(c)
    assert a.low == pytest.approx(t.ci_low, abs=0.15)


# The paper's Table 2 (Bodenheimer, Shleyfman, Hodgins): rounded summary statistics only.
PAPER = {
    "1": (30, 3.13, 2.06, (2.376, 3.890)),
    "2": (10, 4.00, 2.31, (2.372, 5.627)),
    "3": (10, 3.20, 2.15, (1.169, 4.715)),
    "All": (50, 3.32, 2.11, (2.720, 3.920)),
}


def test_paper_pooled_ci_reproduced_exactly() -> None:
    n, mean, sd, (lo, hi) = PAPER["All"]
    mine = stats.t_interval(mean, sd, n)
    assert round(mine[0], 3) == lo
    assert round(mine[1], 3) == hi


def test_paper_experiments_1_and_2_do_not_differ() -> None:
    n1, m1, s1, _ = PAPER["1"]
    n2, m2, s2, _ = PAPER["2"]
    res = stats.t_test_from_stats(m1, s1, n1, m2, s2, n2, equal_var=True)
    assert res.df == 38
    assert res.p == pytest.approx(0.27, abs=0.01)
    assert res.p > 0.05  # "not a significant difference of the means at a 95% confidence level"


@pytest.mark.parametrize("exp", ["1", "2", "3"])
def test_paper_other_cis_do_not_follow_from_its_means(exp: str) -> None:
    """Documented, not fitted: the printed CIs of experiments 1-3 are not the t interval of the
    printed mean and SD (not even centred on the mean for experiment 3)."""
    n, mean, sd, (lo, hi) = PAPER[exp]
    mine = stats.t_interval(mean, sd, n)
    assert max(abs(mine[0] - lo), abs(mine[1] - hi)) > 0.005


def test_sample_size_planner_matches_paper_n10() -> None:
    # The paper's n = 10 with its SDs of about 2.1 to 2.3 gives a half-width of about 1.6 levels.
    hw = stats.ci_half_width(2.20, 10)
    assert hw == pytest.approx(1.57, abs=0.02)
    n = stats.sample_size_for_half_width(2.20, hw)
    assert n == 10
    n_half = stats.sample_size_for_half_width(2.11, 0.5)
    assert stats.ci_half_width(2.11, n_half) <= 0.5 < stats.ci_half_width(2.11, n_half - 1)


def test_amplitude_of_mean_level() -> None:
    # The paper: 10 levels, maximum 0.65 rad (45 % of 1.5 rad); answer 3 is ~0.23 rad and ~15 %.
    amp = stats.level_to_amplitude(3, 10, 0.65, 1.5)
    assert amp.fraction_of_maximum == pytest.approx(1 / 3)
    assert amp.rad_p2p == pytest.approx(0.2167, abs=1e-3)
    assert amp.pct_of_nominal == pytest.approx(14.4, abs=0.1)
    # The pooled mean 3.32: about 0.24 rad and 16 % ("about 17 %" in the paper's text).
    mean = stats.level_to_amplitude(3.32, 10, 0.65, 1.5)
    assert mean.rad_p2p == pytest.approx(0.240, abs=1e-3)
    assert mean.pct_of_nominal == pytest.approx(16.0, abs=0.1)
    with pytest.raises(ValueError, match="level"):
        stats.level_to_amplitude(9.5, 10, 0.65, 1.5)


@pytest.mark.parametrize(
    "bad",
    [[], [[1, 2]], [1, -1, 2], [1.5, 2.0]],
)
def test_bad_counts_raise_value_errors_naming_the_parameter(bad: object) -> None:
    with pytest.raises(ValueError, match="counts"):
        stats.describe(bad)  # type: ignore[arg-type]


def test_bad_parameters() -> None:
    with pytest.raises(ValueError, match="confidence"):
        stats.describe([1, 2, 3], confidence=1.5)
    with pytest.raises(ValueError, match="half_width"):
        stats.sample_size_for_half_width(2.0, 0)
    with pytest.raises(ValueError, match="n >= 2"):
        stats.t_test([1, 0], [3, 3], equal_var=True)


# Property checks over arbitrary count vectors (zeros, single levels, ties).

counts_st = st.lists(st.integers(0, 12), min_size=2, max_size=10).filter(lambda c: sum(c) >= 2)


@settings(max_examples=60, deadline=None)
@given(counts_st, counts_st)
def test_properties_against_scipy(a: list[int], b: list[int]) -> None:
    width = max(len(a), len(b))
    ca = np.pad(np.asarray(a), (0, width - len(a)))
    cb = np.pad(np.asarray(b), (0, width - len(b)))
    ra, rb = _raw(ca), _raw(cb)
    s = stats.describe(ca)
    assert s.mean == pytest.approx(ra.mean())
    assert s.median == pytest.approx(float(np.median(ra)))
    assert set(s.modes) == {k for k in range(width) if ca[k] == ca.max()}
    mw = stats.mann_whitney(ca, cb)
    if np.unique(np.concatenate([ra, rb])).size > 1:
        ref = sps.mannwhitneyu(ra, rb, method="asymptotic")
        assert mw.u == pytest.approx(ref.statistic)
        assert mw.p == pytest.approx(ref.pvalue, rel=1e-7, abs=1e-12)
    if ra.var() > 0 and rb.var() > 0:
        for equal_var in (True, False):
            ref_t = sps.ttest_ind(ra, rb, equal_var=equal_var)
            mine = stats.t_test(ca, cb, equal_var=equal_var)
            assert mine.p == pytest.approx(ref_t.pvalue, rel=1e-7, abs=1e-12)
