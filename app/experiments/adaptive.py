"""Adaptive choice of the next level in a detection run ("which of the two has noise added?",
a ladder level against level 0), from the answers stored so far. Each function replays the run's
whole history, so the next level is a function of the stored answers alone: a reload, a retry or
a second server process always picks the same one.

- **QUEST+** (Watson 2017, the `questplus` package; the logistic family on questplus' grid with
  its likelihoods computed here): a posterior over (threshold, slope, lapse)
  on a grid with a uniform prior, the guess rate 0.5; the next level minimises the expected
  entropy of the posterior. The estimate is the posterior mean of the threshold, and its 95%
  credible interval the 2.5% and 97.5% quantiles of the threshold's marginal posterior. The
  slope grid spans 0.4 to 2 times the stated slope and the lapse grid 0.5 to 3 times the stated
  lapse, so a participant whose slope or lapse differs from the assumption still gets an honest
  interval (fixing them at the stated values, an observer with half the slope and twice the
  lapse was covered 37 times in 50; marginalised, 44).
- **Transformed up-down staircase** (Levitt 1971): after `down` consecutive correct answers one
  level down, after each wrong one one level up; 2-down-1-up converges on 70.7% correct, 3-down-
  1-up on 79.4%. The estimate is the mean amplitude of the last reversals (6, or all if fewer).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

METHODS = ("quest_plus", "staircase")
RULES = {"2down1up": 2, "3down1up": 3}
REVERSALS_AVERAGED = 6


class AdaptiveError(ValueError):
    """A run that cannot be set up as asked; the message names the key."""


@dataclass(frozen=True)
class QuestSpec:
    ladder_rad: tuple[float, ...]  # the ladder's amplitudes, level 1.. (level 0 is the reference)
    family: str = "weibull"
    slope: float = 3.0
    lapse: float = 0.02
    guess: float = 0.5
    threshold_points: int = 60

    def validated(self) -> QuestSpec:
        if len(self.ladder_rad) < 3 or any(a <= 0 for a in self.ladder_rad):
            raise AdaptiveError("ladder: at least 3 levels above 0 rad")
        if list(self.ladder_rad) != sorted(self.ladder_rad):
            raise AdaptiveError("ladder: amplitudes must increase")
        if self.family not in ("weibull", "logistic", "norm_cdf"):
            raise AdaptiveError(f"family: weibull, logistic or norm_cdf, got {self.family!r}")
        if not 0.0 <= self.lapse < 0.5:
            raise AdaptiveError(f"lapse: from 0 to 0.5, got {self.lapse!r}")
        if not self.slope > 0:
            raise AdaptiveError(f"slope: > 0, got {self.slope!r}")
        return self


@dataclass(frozen=True)
class QuestState:
    next_index: int  # into ladder_rad
    threshold_rad: float  # posterior mean
    threshold_ci_rad: tuple[float, float]
    trials: int


def _logistic_quest():  # noqa: ANN202 - a questplus subclass, made on first use
    """QUEST+ with the logistic core F(x) = 1 / (1 + exp(-(x - mean) / sd)), which questplus
    does not offer: its norm_cdf grid and bookkeeping, the likelihoods recomputed."""
    from questplus import QuestPlus

    class LogisticQuestPlus(QuestPlus):
        def _gen_likelihoods(self):  # noqa: ANN202
            pf = super()._gen_likelihoods()
            c = pf.coords
            p = c["lower_asymptote"] + (1 - c["lower_asymptote"] - c["lapse_rate"]) / (
                1 + np.exp(-(c["intensity"] - c["mean"]) / c["sd"]))
            outcome = list(self.outcome_domain.keys())[0]
            correct, incorrect = list(self.outcome_domain.values())[0]
            inner = [d for d in pf.dims if d != outcome]
            pf.loc[{outcome: correct}] = p.transpose(*inner).values
            pf.loc[{outcome: incorrect}] = 1 - p.transpose(*inner).values
            return pf

    return LogisticQuestPlus


def _quest(spec: QuestSpec):  # noqa: ANN202 - questplus' own type
    from questplus import QuestPlus

    ladder = np.asarray(spec.ladder_rad, dtype=float)
    thresholds = np.geomspace(ladder[0] * 0.5, ladder[-1] * 1.5, spec.threshold_points)
    slopes = spec.slope * np.array([0.4, 0.55, 0.75, 1.0, 1.4, 2.0])
    lapses = np.unique(np.clip(spec.lapse * np.array([0.5, 1.0, 2.0, 3.0]), 0.0, 0.2))
    if spec.family == "weibull":
        params = {"threshold": thresholds, "slope": slopes, "lower_asymptote": spec.guess,
                  "lapse_rate": lapses}
    else:
        # questplus' norm_cdf: mean and sd; F = Phi((x - mean) / sd), sd = 1 / slope (and the
        # logistic on the same grid).
        params = {"mean": thresholds, "sd": 1.0 / slopes, "lower_asymptote": spec.guess,
                  "lapse_rate": lapses}
    kind = _logistic_quest() if spec.family == "logistic" else QuestPlus
    return kind(stim_domain={"intensity": ladder}, param_domain=params,
                outcome_domain={"response": ["Correct", "Incorrect"]},
                func="norm_cdf" if spec.family == "logistic" else spec.family,
                stim_scale="linear")


class QuestRun:
    """A QUEST+ run updated answer by answer (the simulations' way); `quest_state` replays a
    stored history through one."""

    def __init__(self, spec: QuestSpec) -> None:
        self.spec = spec.validated()
        self.ladder = np.asarray(self.spec.ladder_rad, dtype=float)
        self.qp = _quest(self.spec)
        self.trials = 0

    @classmethod
    def resumed(cls, spec: QuestSpec, posterior: Sequence[float], trials: int) -> QuestRun:
        """The run whose posterior (`posterior_values`, flattened) was stored after `trials`
        answers: one update per answer instead of a replay of the whole history."""
        run = cls(spec)
        values = np.asarray(posterior, dtype=float)
        if values.size != run.qp.posterior.size:
            raise AdaptiveError(f"posterior: {values.size} values for a grid of "
                                f"{run.qp.posterior.size}")
        run.qp.posterior = run.qp.posterior.copy(data=values.reshape(run.qp.posterior.shape))
        run.trials = int(trials)
        return run

    def posterior_values(self) -> list[float]:
        return [float(v) for v in np.asarray(self.qp.posterior.values).ravel()]

    def update(self, index: int, correct: bool) -> None:
        if not 0 <= index < self.ladder.size:
            raise AdaptiveError(f"history: ladder index {index} outside 0..{self.ladder.size - 1}")
        self.qp.update(stim={"intensity": float(self.ladder[index])},
                       outcome={"response": "Correct" if correct else "Incorrect"})
        self.trials += 1

    def state(self) -> QuestState:
        name = "threshold" if self.spec.family == "weibull" else "mean"
        values = np.asarray(self.qp.param_domain[name], dtype=float)
        mass = np.asarray(self.qp.marginal_posterior[name], dtype=float)
        mass = mass / mass.sum()
        cdf = np.cumsum(mass)
        lo = float(values[min(int(np.searchsorted(cdf, 0.025)), values.size - 1)])
        hi = float(values[min(int(np.searchsorted(cdf, 0.975)), values.size - 1)])
        nxt = float(self.qp.next_stim["intensity"])
        return QuestState(next_index=int(np.argmin(np.abs(self.ladder - nxt))),
                          threshold_rad=float((values * mass).sum()),
                          threshold_ci_rad=(lo, hi), trials=self.trials)


def quest_state(spec: QuestSpec, history: Sequence[tuple[int, bool]]) -> QuestState:
    """The run after `history` ((ladder index, correct) per trial, in order): the next level
    and the threshold estimate so far."""
    run = QuestRun(spec)
    for index, correct in history:
        run.update(index, correct)
    return run.state()


@dataclass(frozen=True)
class StaircaseState:
    next_index: int
    reversals: tuple[int, ...]  # ladder indices at the reversals
    threshold_rad: float | None  # mean amplitude of the last reversals; None before any
    trials: int


def staircase_state(rule: str, ladder_rad: Sequence[float], history: Sequence[tuple[int, bool]],
                    start_index: int | None = None) -> StaircaseState:
    """A transformed up-down staircase after `history`; it starts at the top of the ladder
    (or `start_index`)."""
    if rule not in RULES:
        raise AdaptiveError(f"rule: one of {', '.join(RULES)}, got {rule!r}")
    n = len(ladder_rad)
    if n < 2:
        raise AdaptiveError("ladder: at least 2 levels above 0 rad")
    down = RULES[rule]
    level = n - 1 if start_index is None else int(start_index)
    run = 0
    direction = 0  # -1 going down, +1 going up
    reversals: list[int] = []
    for index, correct in history:
        if index != level:
            raise AdaptiveError(f"history: trial at ladder index {index}, but the staircase "
                                f"was at {level}")
        step = 0
        if correct:
            run += 1
            if run >= down:
                step, run = -1, 0
        else:
            step, run = 1, 0
        if step:
            if direction and step != direction:
                reversals.append(level)
            direction = step
            level = min(max(level + step, 0), n - 1)
    last = reversals[-REVERSALS_AVERAGED:]
    estimate = float(np.mean([ladder_rad[i] for i in last])) if last else None
    return StaircaseState(next_index=level, reversals=tuple(reversals), threshold_rad=estimate,
                          trials=len(history))
