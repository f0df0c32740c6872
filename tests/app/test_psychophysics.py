"""The ladder tasks' science: the psychometric functions and their ML fit (parameters recovered,
the profile-likelihood CI covering the truth), QUEST+ runs replayed from stored answers (the same
next level every time) whose credible intervals cover simulated observers' thresholds, the
transformed up-down staircases, and the adjustment observers' study mean. The 50-observer and
100-study checks are `make validate`."""

from __future__ import annotations

import numpy as np
import pytest

from app.analysis.psychometric import PsychometricError, fit_psychometric, psi
from app.experiments.adaptive import AdaptiveError, QuestSpec, quest_state, staircase_state
from app.pilot.psychophysics import adjust_study, coverage, draw_detector, quest_run

LADDER = tuple(float(a) for a in np.linspace(0.02, 0.8, 40))


@pytest.mark.parametrize("family", ["weibull", "logistic", "norm_cdf"])
def test_the_fit_recovers_a_known_function(family: str) -> None:
    rng = np.random.default_rng(3)
    slope = 3.0 if family == "weibull" else 12.0
    x = rng.choice(np.asarray(LADDER), size=600)
    p = psi(x, 0.3, slope, lapse=0.02, family=family)
    k = rng.random(x.size) < p
    fit = fit_psychometric(x, k, family=family, lapse=0.02)
    assert fit.converged and fit.threshold_ci[0] <= 0.3 <= fit.threshold_ci[1]
    assert abs(fit.threshold - 0.3) < 0.05 and 0.5 * slope < fit.slope < 2 * slope
    assert psi([0.0], 0.3, slope, family="weibull")[0] == pytest.approx(0.5)
    with pytest.raises(PsychometricError, match="at least 5"):
        fit_psychometric([0.1, 0.2], [True, False])
    with pytest.raises(PsychometricError, match="family"):
        fit_psychometric(x, k, family="logit")


def test_quest_replays_the_same_next_level_and_covers_thresholds() -> None:
    spec = QuestSpec(LADDER, slope=3.0, lapse=0.02)
    rng = np.random.default_rng(8)
    observer = draw_detector(0.3, 3.0, 0.02, 0.3, rng)
    history: list[tuple[int, bool]] = []
    for _ in range(12):
        state = quest_state(spec, history)
        assert quest_state(spec, history) == state  # a reload picks the same level
        history.append((state.next_index, observer.correct(LADDER[state.next_index], rng)))
    outcomes = [quest_run(spec, draw_detector(0.3, 3.0, 0.02, 0.3, rng), 40, rng)
                for _ in range(12)]
    assert coverage(outcomes) >= 10 / 12
    assert np.median([o.ci_rad[1] - o.ci_rad[0] for o in outcomes]) < 0.4
    with pytest.raises(AdaptiveError, match="ladder"):
        quest_state(QuestSpec((0.3, 0.1, 0.2)), [])
    with pytest.raises(AdaptiveError, match="index"):
        quest_state(spec, [(99, True)])


@pytest.mark.parametrize(("rule", "target"), [("2down1up", 0.707), ("3down1up", 0.794)])
def test_staircases_converge_on_their_target(rule: str, target: float) -> None:
    rng = np.random.default_rng(5)
    slope = 3.0
    history: list[tuple[int, bool]] = []
    for _ in range(400):
        index = staircase_state(rule, LADDER, history).next_index
        p = psi([LADDER[index]], 0.3, slope, lapse=0.0)[0]
        history.append((index, bool(rng.random() < p)))
    state = staircase_state(rule, LADDER, history)
    # The amplitude where psi = target, from the Weibull's inverse.
    expected = 0.3 * (-np.log(1 - (target - 0.5) / 0.5)) ** (1 / slope)
    assert len(state.reversals) > 20 and abs(state.threshold_rad - expected) < 0.06
    with pytest.raises(AdaptiveError, match="was at"):
        staircase_state(rule, LADDER, [(0, True)])
    with pytest.raises(AdaptiveError, match="rule"):
        staircase_state("1down1up", LADDER, [])


def test_the_adjustment_mean_covers_the_observers_mean() -> None:
    rng = np.random.default_rng(2)
    covered = 0
    for _ in range(20):
        _m, (lo, hi) = adjust_study(30, 41, 17.3, 4.0, 2.0, rng)
        covered += lo <= 17.3 <= hi
    assert covered >= 17


def test_the_fit_agrees_with_psignifit() -> None:
    """psignifit 4.3 (Bayesian, its own priors) as an outside check of the ML fit: the same
    2AFC data, cumulative-normal family, threshold at the core's midpoint."""
    import psignifit

    rng = np.random.default_rng(3)
    levels = np.linspace(0.02, 0.8, 12)
    x = np.repeat(levels, 50)
    k = rng.random(x.size) < psi(x, 0.3, 12.0, lapse=0.02, family="norm_cdf")
    data = np.array([[lv, int(k[x == lv].sum()), int((x == lv).sum())] for lv in levels])
    res = psignifit.psignifit(data, sigmoid="norm", experiment_type="2AFC", thresh_PC=0.5,
                              verbose=False)
    ours = fit_psychometric(x, k, family="norm_cdf")
    theirs = float(res.parameter_estimate["threshold"])
    assert abs(ours.threshold - theirs) < 0.01
    lo, hi = res.confidence_intervals["threshold"]["0.95"]
    assert lo <= ours.threshold <= hi and ours.threshold_ci[0] <= theirs <= ours.threshold_ci[1]


@pytest.mark.parametrize("family", ["weibull", "logistic", "norm_cdf"])
def test_quest_likelihoods_are_the_fits_psychometric_function(family: str) -> None:
    from app.experiments.adaptive import _quest

    slope = 3.0 if family == "weibull" else 12.0
    qp = _quest(QuestSpec(LADDER, family=family, slope=slope, lapse=0.02))
    name, scale = ("threshold", "slope") if family == "weibull" else ("mean", "sd")
    lik = qp.likelihoods.sel(response="Correct")
    rng = np.random.default_rng(2)
    for _ in range(20):
        x = float(rng.choice(lik.coords["intensity"].values))
        t = float(rng.choice(lik.coords[name].values))
        s = float(rng.choice(lik.coords[scale].values))
        lam = float(rng.choice(lik.coords["lapse_rate"].values))
        got = float(lik.sel(intensity=x, lapse_rate=lam, lower_asymptote=0.5,
                            **{name: t, scale: s}))
        want = psi([x], t, s if family == "weibull" else 1.0 / s, lapse=lam, family=family)[0]
        assert got == pytest.approx(want, rel=1e-9), (x, t, s, lam)
