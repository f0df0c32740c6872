"""The within-subject statistics and the planned model as pure functions: the paired tests equal
scipy's, d_z's CI inverts the noncentral t, Friedman and the consistency measures, and the mixed
model's CI covers a known set effect in 90 to 99 of 100 seeded simulations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats as sps

from app.analysis import planned_model, within
from app.analysis.stats import StatsError


def _pairs(seed: int, n: int = 30) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    u = rng.normal(0, 1.5, n)
    a = np.clip(np.round(3 + u + rng.normal(0, 2, n)), 0, 9)
    b = np.clip(np.round(4 + u + rng.normal(0, 2, n)), 0, 9)
    return a, b


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_paired_t_and_wilcoxon_equal_scipy(seed: int) -> None:
    a, b = _pairs(seed)
    res = within.paired_comparison(a, b)
    t = sps.ttest_rel(b, a)
    w = sps.wilcoxon(b, a)
    assert (res.t, res.p_t, res.df) == (pytest.approx(t.statistic), pytest.approx(t.pvalue), 29)
    assert res.wilcoxon_w == pytest.approx(w.statistic)
    assert res.p_wilcoxon == pytest.approx(w.pvalue)
    d = b - a
    assert res.d_z == pytest.approx(d.mean() / d.std(ddof=1))
    assert res.mean_difference == pytest.approx(d.mean())
    half = sps.t.ppf(0.975, 29) * d.std(ddof=1) / math.sqrt(30)
    assert res.difference_ci == pytest.approx((d.mean() - half, d.mean() + half))
    # Integer answers tie: scipy falls back to the tie-corrected normal approximation.
    assert res.wilcoxon_method.startswith("normal approximation")


def test_the_d_z_interval_inverts_the_noncentral_t() -> None:
    a, b = _pairs(4, n=40)
    res = within.paired_comparison(a, b)
    lo, hi = res.d_z_ci
    root = math.sqrt(40)
    assert sps.nct.cdf(res.t, 39, lo * root) == pytest.approx(0.975, abs=1e-7)
    assert sps.nct.cdf(res.t, 39, hi * root) == pytest.approx(0.025, abs=1e-7)
    assert lo < res.d_z < hi
    # For a large sample it approaches d_z +- 1.96 / sqrt(n) (Hedges and Olkin's variance).
    lo2, hi2 = within.noncentral_t_ci(0.3 * math.sqrt(5000), 4999)
    assert (lo2 / math.sqrt(5000), hi2 / math.sqrt(5000)) == pytest.approx(
        (0.3 - 1.96 * math.sqrt(1 / 5000 + 0.09 / 10000), 0.3 + 1.96 * math.sqrt(
            1 / 5000 + 0.09 / 10000)), abs=2e-3)


def test_wilcoxon_method_follows_scipy_for_small_untied_samples() -> None:
    a = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    b = np.array([1.5, -2.0, 3.5, 4.0, 5.25, 6.0])
    res = within.paired_comparison(a, b)
    assert res.wilcoxon_method == "exact"
    assert res.p_wilcoxon == pytest.approx(sps.wilcoxon(b, a).pvalue)


def test_paired_comparison_refuses_or_reports_degenerate_input() -> None:
    with pytest.raises(StatsError, match="at least 2"):
        within.paired_comparison([1.0], [2.0])
    with pytest.raises(StatsError, match="equal length"):
        within.paired_comparison([1.0, 2.0], [2.0])
    same = within.paired_comparison([1, 2, 3], [2, 3, 4])  # every difference is 1
    assert same.mean_difference == 1 and math.isnan(same.t)
    assert "no variation" in same.wilcoxon_method


def test_friedman_equals_scipy_and_kendalls_w() -> None:
    rng = np.random.default_rng(7)
    table = np.clip(np.round(rng.normal([2, 3, 5], 2, size=(25, 3))), 0, 9)
    res = within.friedman(table)
    ref = sps.friedmanchisquare(*table.T)
    assert (res.chi2, res.p) == (pytest.approx(ref.statistic), pytest.approx(ref.pvalue))
    assert (res.n, res.k, res.df) == (25, 3, 2)
    assert res.kendall_w == pytest.approx(ref.statistic / (25 * 2))
    assert 0 <= res.kendall_w <= 1
    with pytest.raises(StatsError, match="at least 3 sets"):
        within.friedman(table[:, :2])


def test_consistency_spearman_and_identical_share() -> None:
    first = np.array([1, 2, 3, 4, 5, 6, 7, 8, 2, 3])
    second = np.array([1, 2, 4, 4, 5, 5, 7, 8, 1, 3])
    res = within.consistency(first, second)
    assert res.spearman == pytest.approx(sps.spearmanr(first, second).statistic)
    assert (res.identical, res.n, res.identical_share) == (7, 10, 0.7)
    # Wilson's interval for 7 of 10: (p + z^2/2n +- z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n).
    assert res.identical_ci == pytest.approx((0.3968, 0.8922), abs=1e-4)
    lo, hi = res.spearman_ci
    assert lo < res.spearman < hi <= 1


def _mixed_data(seed: int, n: int = 40, effect: float = 1.0, tau: float = 1.5,
                sigma: float = 2.0) -> list[dict]:
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        u = rng.normal(0, tau)
        for j, s in enumerate(("a", "b", "a", "b")):
            rows.append({"participant": f"P{i}", "set": s, "block": "main", "trial_index": j,
                         "chosen_level": 3 + (effect if s == "b" else 0) + u + rng.normal(0, sigma),
                         "amplitude_rad_p2p": 0.0})
    return rows


def test_mixed_model_ci_covers_the_set_effect_in_90_to_99_of_100_seeds() -> None:
    covered, taus = 0, []
    for seed in range(100):
        fit = planned_model.fit_mixed(_mixed_data(seed), "chosen_level", ["set"],
                                      {"set": ["a", "b"]})
        c = planned_model.coefficient(fit, "set[b]")
        covered += c.ci[0] <= 1.0 <= c.ci[1]
        taus.append(fit.random_intercept_variance)
    assert 90 <= covered <= 99, covered
    # The random-intercept variance is recovered too (truth 2.25).
    assert np.mean(taus) == pytest.approx(2.25, rel=0.15)


def test_mixed_model_reports_its_design() -> None:
    fit = planned_model.fit_mixed(_mixed_data(0), "chosen_level", ["set", "trial_index"],
                                  {"set": ["b", "a"]})
    assert fit.reference == {"set": "b"}
    assert [c.name for c in fit.coefficients] == ["Intercept", "set[a]", "trial_index"]
    assert (fit.n_participants, fit.n_rows, fit.converged) == (40, 160, True)


def test_planned_model_refuses_what_it_cannot_fit() -> None:
    one = [r for r in _mixed_data(0) if r["participant"] == "P0"]
    with pytest.raises(StatsError, match="at least 2 participants"):
        planned_model.fit_mixed(one, "chosen_level", ["set"], {"set": ["a", "b"]})
    with pytest.raises(StatsError, match="no rows"):
        planned_model.fit_mixed([], "chosen_level", ["set"], {})
    rows = _mixed_data(0)
    for r in rows:  # trial_index is a function of the set here: collinear
        r["trial_index"] = 0 if r["set"] == "a" else 1
    with pytest.raises(StatsError, match="collinear"):
        planned_model.fit_mixed(rows, "chosen_level", ["set", "trial_index"], {"set": ["a", "b"]})


def test_ordinal_model_finds_a_shift_and_orders_its_thresholds() -> None:
    rows = _mixed_data(3, n=60)
    for r in rows:
        r["chosen_level"] = int(np.clip(round(r["chosen_level"]), 0, 9))
    fit = planned_model.fit_ordinal(rows, ["set"], {"set": ["a", "b"]})
    c = planned_model.coefficient(fit, "set[b]")
    assert c.estimate > 0 and c.p < 0.05
    assert list(fit.thresholds) == sorted(fit.thresholds)
    assert len(fit.thresholds) == len(fit.levels) - 1
