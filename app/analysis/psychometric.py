"""Psychometric functions of a 2AFC detection task ("which of the two has noise added?") over a
ladder of noise amplitudes, and their maximum-likelihood fit.

psi(x) = guess + (1 - guess - lapse) F(x), guess = 0.5 in 2AFC, with the core F:

- `weibull`: F(x) = 1 - exp(-(x / threshold)^slope) (x >= 0 rad; F(threshold) = 1 - 1/e);
- `logistic`: F(x) = 1 / (1 + exp(-slope (x - threshold))) (F(threshold) = 1/2);
- `norm_cdf`: F(x) = Phi(slope (x - threshold)) (F(threshold) = 1/2).

These are the families QUEST+ runs with (`questplus`' `weibull` and `norm_cdf`, linear scale,
norm_cdf's sd 1 / slope; the logistic on the same grid, `app.experiments.adaptive`), so the
adaptive run and the fit share one model. The fit maximises the Bernoulli log-likelihood with
scipy (L-BFGS-B, threshold and slope free, the lapse free in [0, lapse_max] or fixed); the
threshold's 95% CI is the profile-likelihood interval, {t : 2 (l_max - l_profile(t)) <=
chi2_1(0.95)}, on a grid. Pure: answers in, a frozen result out.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import optimize
from scipy import stats as sps

FAMILIES = ("weibull", "logistic", "norm_cdf")
GUESS_2AFC = 0.5
CONFIDENCE = 0.95


class PsychometricError(ValueError):
    """Answers a psychometric function cannot be fitted to; the message says why."""


def core(x: np.ndarray, threshold: float, slope: float, family: str) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if family == "weibull":
        return 1.0 - np.exp(-np.power(np.clip(x, 0.0, None) / threshold, slope))
    if family == "logistic":
        return sps.logistic.cdf(slope * (x - threshold))
    if family == "norm_cdf":
        return sps.norm.cdf(slope * (x - threshold))
    raise PsychometricError(f"family: one of {', '.join(FAMILIES)}, got {family!r}")


def psi(x: Sequence[float] | np.ndarray, threshold: float, slope: float, *,
        guess: float = GUESS_2AFC, lapse: float = 0.02, family: str = "weibull") -> np.ndarray:
    """P(correct) at amplitude(s) x (rad p2p on the reference DOF)."""
    return guess + (1.0 - guess - lapse) * core(np.asarray(x, dtype=float), threshold, slope,
                                                family)


@dataclass(frozen=True)
class PsychometricFit:
    family: str
    threshold: float  # rad
    threshold_ci: tuple[float, float]  # profile likelihood; an end at the grid's edge is open
    slope: float
    lapse: float
    guess: float
    log_likelihood: float
    n_trials: int
    converged: bool


def _nll(params: np.ndarray, x: np.ndarray, k: np.ndarray, family: str, guess: float,
         lapse: float | None) -> float:
    t, s = params[0], params[1]
    lam = params[2] if lapse is None else lapse
    p = np.clip(psi(x, t, s, guess=guess, lapse=lam, family=family), 1e-9, 1.0 - 1e-9)
    return float(-(k * np.log(p) + (1.0 - k) * np.log(1.0 - p)).sum())


def fit_psychometric(amplitudes_rad: Sequence[float], correct: Sequence[bool], *,
                     family: str = "weibull", guess: float = GUESS_2AFC,
                     lapse: float | None = None, lapse_max: float = 0.1,
                     confidence: float = CONFIDENCE, grid_points: int = 121
                     ) -> PsychometricFit:
    """The ML fit of one participant's (or a pool's) answers: one amplitude and one correct
    flag per trial."""
    if family not in FAMILIES:
        raise PsychometricError(f"family: one of {', '.join(FAMILIES)}, got {family!r}")
    x = np.asarray(amplitudes_rad, dtype=float)
    k = np.asarray(correct, dtype=float)
    if x.size != k.size or x.size < 5:
        raise PsychometricError(f"a fit needs at least 5 trials with one answer each, got "
                                f"{x.size} amplitudes and {k.size} answers")
    if not np.isfinite(x).all() or (x < 0).any():
        raise PsychometricError("amplitudes must be finite and >= 0 rad")
    top = float(x.max())
    if top <= 0:
        raise PsychometricError("every trial was at amplitude 0: nothing to detect")
    t_lo, t_hi = top * 1e-3, top * 3.0
    s_bounds = (0.3, 20.0) if family == "weibull" else (0.3 / top, 200.0 / top)  # 1/rad
    bounds = [(t_lo, t_hi), s_bounds] + ([] if lapse is not None else [(0.0, lapse_max)])
    best = None
    # A few starts: the likelihood of a 2AFC psychometric function has flat regions.
    for t0 in (0.25 * top, 0.5 * top, top):
        for s0 in (s_bounds[0] * 3, math.sqrt(s_bounds[0] * s_bounds[1])):
            start = [t0, s0] + ([] if lapse is not None else [0.02])
            res = optimize.minimize(_nll, start, args=(x, k, family, guess, lapse),
                                    method="L-BFGS-B", bounds=bounds)
            if best is None or res.fun < best.fun:
                best = res
    assert best is not None
    t_hat, s_hat = float(best.x[0]), float(best.x[1])
    lam = float(best.x[2]) if lapse is None else float(lapse)
    l_max = -float(best.fun)
    cut = float(sps.chi2.ppf(confidence, 1)) / 2.0
    grid = np.geomspace(t_lo, t_hi, grid_points)
    inside = []
    for t in grid:
        rest = [(s_bounds)] + ([] if lapse is not None else [(0.0, lapse_max)])
        start = [s_hat] + ([] if lapse is not None else [lam])
        res = optimize.minimize(
            lambda p, t=t: _nll(np.concatenate([[t], p]), x, k, family, guess, lapse),
            start, method="L-BFGS-B", bounds=rest)
        inside.append(l_max - (-float(res.fun)) <= cut)
    chosen = grid[np.asarray(inside)]
    ci = ((float(chosen.min()), float(chosen.max())) if chosen.size
          else (t_hat, t_hat))
    return PsychometricFit(family=family, threshold=t_hat, threshold_ci=ci, slope=s_hat,
                           lapse=lam, guess=guess, log_likelihood=l_max, n_trials=int(x.size),
                           converged=bool(best.success))
