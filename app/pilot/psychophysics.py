"""Simulated observers for the ladder tasks (method of adjustment, 2AFC detection) and the
coverage checks of their estimates. All draws come from the Generator the caller passes in.

- **Adjustment**: observer i prefers p_i = mean + u_i, u_i ~ N(0, between_sd^2) (levels); it
  stops at round(p_i + e), e ~ N(0, within_sd^2), clipped to the ladder's 0..N-1, wherever it
  started.
- **Detection**: observer i answers a 2AFC trial at amplitude x correctly with probability
  psi(x) = 0.5 + (1 - 0.5 - lapse) F(x; threshold_i, slope) (app.analysis.psychometric), its
  threshold drawn log-normally around the population's: log threshold_i ~ N(log threshold,
  between_log_sd^2).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from app.analysis.psychometric import psi
from app.analysis.stats import t_interval
from app.experiments.adaptive import QuestRun, QuestSpec


@dataclass(frozen=True)
class Detector:
    threshold_rad: float
    slope: float
    lapse: float
    family: str = "weibull"

    def correct(self, amplitude_rad: float, rng: np.random.Generator) -> bool:
        p = float(psi([amplitude_rad], self.threshold_rad, self.slope, lapse=self.lapse,
                      family=self.family)[0])
        return bool(rng.random() < p)


def draw_detector(threshold_rad: float, slope: float, lapse: float, between_log_sd: float,
                  rng: np.random.Generator, family: str = "weibull") -> Detector:
    t = float(threshold_rad * np.exp(rng.normal(0.0, between_log_sd)))
    return Detector(t, slope, lapse, family)


def adjust_final(preferred: float, n_levels: int, within_sd: float,
                 rng: np.random.Generator) -> int:
    return int(min(max(round(preferred + rng.normal(0.0, within_sd)), 0), n_levels - 1))


@dataclass(frozen=True)
class QuestOutcome:
    true_threshold_rad: float
    estimate_rad: float
    ci_rad: tuple[float, float]

    @property
    def covered(self) -> bool:
        return self.ci_rad[0] <= self.true_threshold_rad <= self.ci_rad[1]


def quest_run(spec: QuestSpec, observer: Detector, trials: int, rng: np.random.Generator
              ) -> QuestOutcome:
    """One observer through a QUEST+ run of `trials` 2AFC trials."""
    run = QuestRun(spec)
    for _ in range(trials):
        index = run.state().next_index
        run.update(index, observer.correct(spec.ladder_rad[index], rng))
    state = run.state()
    return QuestOutcome(observer.threshold_rad, state.threshold_rad, state.threshold_ci_rad)


def adjust_study(n_observers: int, n_levels: int, mean: float, between_sd: float,
                 within_sd: float, rng: np.random.Generator
                 ) -> tuple[float, tuple[float, float]]:
    """One simulated adjustment study: the mean final level with its 95% t interval."""
    finals = np.array([adjust_final(mean + rng.normal(0.0, between_sd), n_levels, within_sd,
                                    rng) for _ in range(n_observers)], dtype=float)
    m, sd = float(finals.mean()), float(finals.std(ddof=1))
    return m, t_interval(m, sd, finals.size)


def coverage(outcomes: Sequence[QuestOutcome]) -> float:
    return sum(o.covered for o in outcomes) / max(len(outcomes), 1)
