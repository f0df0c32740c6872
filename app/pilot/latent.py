"""Simulated observers for comparison tasks: a latent naturalness curve over a set's levels.

Observer i has s_i(k) = -((k - p_i) / w)^2 with p_i = mean + u_i, u_i ~ N(0, between_sd^2) and
width w (levels). It answers by the choice rules of the scale models (`app.analysis.
choice_models`) on strengths exp(s_i(k)):

- a pair (`ab`): Bradley-Terry, P(a over b) = 1 / (1 + exp(s_i(b) - s_i(a)));
- a pick among several (`abc`, `pick_one`): Luce, P(k) proportional to exp(s_i(k));
- a ranking (`abc`, `rank = true`): Plackett-Luce, successive Luce picks from what is left;
- a rating on a 1..P scale (`rate`): s_i(k) + N(0, within_sd^2), mapped linearly from
  [-((N-1)/w)^2, 0] (the worst and the best a curve can score in an N-level set) onto [1, P],
  rounded and clipped.

The population's mean curve is E s_i(k) = -((k - mean)^2 + between_sd^2) / w^2: its peak is at
`mean`. All draws come from the Generator the caller passes in.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LatentSpec:
    mean: float = 3.0
    between_sd: float = 1.0
    width: float = 3.0
    within_sd: float = 1.0  # ratings only

    def __post_init__(self) -> None:
        if not self.width > 0:
            raise ValueError(f"width: must be > 0 levels, got {self.width!r}")
        if self.between_sd < 0 or self.within_sd < 0:
            raise ValueError("between_sd and within_sd must be >= 0")

    def mean_curve(self, n_levels: int) -> np.ndarray:
        k = np.arange(n_levels, dtype=float)
        return -((k - self.mean) ** 2 + self.between_sd**2) / self.width**2


@dataclass(frozen=True)
class LatentObserver:
    spec: LatentSpec
    preferred: float  # p_i

    def score(self, levels: Sequence[int] | np.ndarray) -> np.ndarray:
        k = np.asarray(levels, dtype=float)
        return -(((k - self.preferred) / self.spec.width) ** 2)

    def pick(self, levels: Sequence[int], rng: np.random.Generator) -> int:
        """The index (into `levels`) of the Luce choice."""
        s = self.score(levels)
        p = np.exp(s - s.max())
        return int(rng.choice(len(levels), p=p / p.sum()))

    def prefers_first(self, a: int, b: int, rng: np.random.Generator) -> bool:
        return self.pick([a, b], rng) == 0

    def rank(self, levels: Sequence[int], rng: np.random.Generator) -> list[int]:
        """Indices into `levels`, best first."""
        left = list(range(len(levels)))
        out: list[int] = []
        while left:
            i = self.pick([levels[j] for j in left], rng)
            out.append(left.pop(i))
        return out

    def rate(self, level: int, n_levels: int, scale_points: int,
             rng: np.random.Generator) -> int:
        span = ((n_levels - 1) / self.spec.width) ** 2
        s = float(self.score([level])[0]) + rng.normal(0.0, self.spec.within_sd)
        value = 1.0 + (scale_points - 1) * (s + span) / span
        return int(min(max(round(value), 1), scale_points))


def draw_latent(spec: LatentSpec, rng: np.random.Generator) -> LatentObserver:
    return LatentObserver(spec, spec.mean + float(rng.normal(0.0, spec.between_sd)))


LATENT_KEYS = ("mean", "between_sd", "width", "within_sd")


def parse_latent(text: str) -> LatentSpec:
    """`mean=3,between_sd=1,width=3[,within_sd=1]` (levels; within_sd for ratings only);
    keys left out keep their defaults. ValueError names a bad key."""
    from app.pilot.observers import parse_numbers

    values = parse_numbers(text, LATENT_KEYS)
    return LatentSpec(**values)
