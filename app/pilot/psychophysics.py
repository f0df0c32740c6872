"""Simulated observers for the ladder tasks (method of adjustment, 2AFC detection) and the
coverage checks of their estimates. All draws come from the Generator the caller passes in.

- **Adjustment**: observer i prefers p_i = mean + u_i, u_i ~ N(0, between_sd^2) (levels); it
  stops at round(p_i + e), e ~ N(0, within_sd^2), clipped to the ladder's 0..N-1, wherever it
  started.
- **Start pull** (optional, `start_pull` = g): the observer stops short of its preference by a
  share of the distance from the start, at round(p_i + g (start - p_i) + e); g = 0 ignores the
  start. It moves from the start to that level one level at a time (each step a move).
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
class LadderSpec:
    """A population of observers for the ladder tasks (levels for adjustment, rad for
    detection)."""
    mean_level: float = 20.0
    between_sd: float = 4.0
    within_sd: float = 2.0
    start_pull: float = 0.0
    threshold_rad: float = 0.3
    slope: float = 3.0
    lapse: float = 0.02
    between_log_sd: float = 0.3
    family: str = "weibull"


@dataclass(frozen=True)
class LadderObserver:
    """One observer: its preferred level and its detection psychometric function."""
    preferred_level: float
    within_sd: float
    start_pull: float
    detector: Detector

    def adjust(self, start: int, n_levels: int, rng: np.random.Generator) -> list[int]:
        """The levels it moves through from `start`, one step at a time; the last is its
        answer (the start itself when it does not move)."""
        aim = self.preferred_level + self.start_pull * (start - self.preferred_level)
        final = adjust_final(aim, n_levels, self.within_sd, rng)
        step = 1 if final >= start else -1
        return list(range(start + step, final + step, step)) or [start]

    def detect(self, amplitude_rad: float, rng: np.random.Generator) -> bool:
        return self.detector.correct(amplitude_rad, rng)


def draw_ladder_observer(spec: LadderSpec, rng: np.random.Generator) -> LadderObserver:
    preferred = float(spec.mean_level + rng.normal(0.0, spec.between_sd))
    detector = draw_detector(spec.threshold_rad, spec.slope, spec.lapse, spec.between_log_sd,
                             rng, spec.family)
    return LadderObserver(preferred, spec.within_sd, spec.start_pull, detector)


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


LADDER_KEYS = ("mean", "between_sd", "within_sd", "start_pull", "threshold", "slope", "lapse",
               "between_log_sd")


def parse_ladder(text: str) -> LadderSpec:
    """`mean=20,between_sd=4,within_sd=2[,start_pull=0.3][,threshold=0.3,slope=3,lapse=0.02,
    between_log_sd=0.3]` (levels for adjustment; rad and the Weibull's slope for detection);
    keys left out keep their defaults. ValueError names a bad key."""
    from app.pilot.observers import parse_numbers

    values = parse_numbers(text, LADDER_KEYS)
    for key in ("between_sd", "within_sd", "between_log_sd"):
        if values.get(key, 0.0) < 0:
            raise ValueError(f"{key}: must be >= 0, got {values[key]:g}")
    if not 0.0 <= values.get("start_pull", 0.0) < 1.0:
        raise ValueError(f"start_pull: from 0 to below 1, got {values['start_pull']:g}")
    if values.get("threshold", 1.0) <= 0 or values.get("slope", 1.0) <= 0:
        raise ValueError("threshold and slope: must be > 0")
    if not 0.0 <= values.get("lapse", 0.0) < 0.5:
        raise ValueError(f"lapse: from 0 to below 0.5, got {values['lapse']:g}")
    renamed = {("mean_level" if k == "mean" else "threshold_rad" if k == "threshold" else k): v
               for k, v in values.items()}
    return LadderSpec(**renamed)


def ladder_text(spec: LadderSpec) -> str:
    return (f"ladder:mean={spec.mean_level:g},between_sd={spec.between_sd:g},within_sd="
            f"{spec.within_sd:g},start_pull={spec.start_pull:g},threshold={spec.threshold_rad:g},"
            f"slope={spec.slope:g},lapse={spec.lapse:g},between_log_sd={spec.between_log_sd:g}")
