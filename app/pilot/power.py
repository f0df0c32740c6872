"""The analytic power of the paired t-test for the pilot's observer model, to check the
simulated power against.

Two sets a and b, each shown once to every participant: the answers are Y_s = clip(round(mean +
effect_s + u + e_s), 0, N-1) with u ~ N(0, between_sd^2) shared by the participant and e_s ~
N(0, within_sd^2) independent. The paired difference D = Y_b - Y_a has mean and variance computed
exactly here (the rounding and clipping included: given u the two answers are independent
discrete variables, integrated over u by Gauss-Hermite quadrature). The paired t-test on n
participants then has noncentrality sqrt(n) E[D] / SD[D] and n - 1 degrees of freedom; its
two-sided power is P(|T| > t_crit) under the noncentral t. Treating D as normal is the one
approximation (D is discrete); the simulated pilot has no such approximation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats as sps

QUADRATURE_NODES = 80


def level_moments(centre: float, within_sd: float, n_levels: int) -> tuple[float, float]:
    """E and Var of clip(round(centre + e), 0, N-1), e ~ N(0, within_sd^2)."""
    k = np.arange(n_levels, dtype=float)
    if within_sd == 0:
        value = min(max(round(centre), 0), n_levels - 1)
        return float(value), 0.0
    edges = (np.arange(n_levels + 1) - 0.5 - centre) / within_sd
    cdf = sps.norm.cdf(edges)
    cdf[0], cdf[-1] = 0.0, 1.0  # everything below 0.5 rounds to 0, above N-1.5 to N-1
    prob = np.diff(cdf)
    mean = float(prob @ k)
    return mean, float(prob @ (k - mean) ** 2)


@dataclass(frozen=True)
class PairedPower:
    n: int
    mean_difference: float
    sd_difference: float
    d_z: float
    power: float
    # The same without rounding and clipping: d_z = effect / (sqrt(2) within_sd).
    continuous_power: float


def t_power(d_z: float, n: int, alpha: float = 0.05) -> float:
    """Two-sided power of the one-sample (paired) t-test with standardised effect d_z."""
    df = n - 1
    crit = float(sps.t.ppf(1.0 - alpha / 2.0, df))
    ncp = d_z * math.sqrt(n)
    return float(sps.nct.sf(crit, df, ncp) + sps.nct.cdf(-crit, df, ncp))


def paired_power(*, mean: float, effect_a: float, effect_b: float, between_sd: float,
                 within_sd: float, n_levels: int, n: int, alpha: float = 0.05) -> PairedPower:
    """The paired t-test's power for sets a and b under the observer model."""
    if n < 2:
        raise ValueError("n: at least 2 participants")
    nodes, weights = np.polynomial.hermite_e.hermegauss(QUADRATURE_NODES)
    weights = weights / weights.sum()
    diffs = np.empty(nodes.size)
    variances = np.empty(nodes.size)
    for i, z in enumerate(nodes):
        u = between_sd * z
        ma, va = level_moments(mean + effect_a + u, within_sd, n_levels)
        mb, vb = level_moments(mean + effect_b + u, within_sd, n_levels)
        diffs[i] = mb - ma
        variances[i] = va + vb
    mean_d = float(weights @ diffs)
    var_d = float(weights @ variances + weights @ (diffs - mean_d) ** 2)
    sd_d = math.sqrt(var_d)
    d_z = mean_d / sd_d if sd_d > 0 else math.inf
    continuous = (effect_b - effect_a) / (math.sqrt(2.0) * within_sd) if within_sd > 0 \
        else math.inf
    return PairedPower(n, mean_d, sd_d, d_z, t_power(d_z, n, alpha),
                       t_power(continuous, n, alpha))


def binomial_interval(p: float, runs: int, confidence: float = 0.95) -> tuple[int, int]:
    """The central interval of the number of successes in `runs` trials of probability p."""
    lo, hi = sps.binom.interval(confidence, runs, p)
    return int(lo), int(hi)
