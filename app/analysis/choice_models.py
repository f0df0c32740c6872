"""One naturalness scale across designs: choice models fitted with `choix`, per set.

Each level k of a set gets a strength exp(theta_k); the designs' answers are the choice rules of
those strengths:

- Bradley-Terry (`ab`): P(a over b) = exp(theta_a) / (exp(theta_a) + exp(theta_b));
- Plackett-Luce (`abc` with ranks): a ranking is a sequence of top-1 choices from what is left;
- Luce's top-1 choice (`abc` picks, and `pick_one`, a top-1 choice among all N levels):
  P(k | offered S) = exp(theta_k) / sum_{j in S} exp(theta_j).

Fitted by choix's iterative Luce spectral ranking (`ilsr_pairwise`, `ilsr_rankings`,
`ilsr_top1`), with a small regularisation `alpha` so that a level never chosen still has a finite
score. theta is identified up to a constant: scores are centred to mean 0. Intervals: the
percentile bootstrap over participants (all of a participant's answers resampled together, since
they are not independent), from a Generator the caller seeds. The best level is the peak of the
score curve: the argmax, refined by the vertex of the parabola through it and its two neighbours
(a continuous level; the argmax itself at either end of the set); its CI is the bootstrap's.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

MODELS = ("bradley_terry", "plackett_luce", "luce_top1")
ALPHA = 0.01
BOOTSTRAP_RESAMPLES = 1000
CONFIDENCE = 0.95


class ChoiceModelError(ValueError):
    """Answers a choice model cannot be fitted to; the message says why."""


# An answer: bradley_terry (winner, loser); plackett_luce a tuple of levels best first;
# luce_top1 (winner, (the other offered levels, ...)).
Answer = Any


def wins_matrix(n_levels: int, answers: Sequence[Answer]) -> np.ndarray:
    """W[i, j]: how often level i was chosen over level j (choix's dense comparison matrix)."""
    w = np.zeros((n_levels, n_levels))
    for winner, loser in answers:
        w[int(winner), int(loser)] += 1.0
    return w


def fit_scores(model: str, n_levels: int, answers: Sequence[Answer], alpha: float = ALPHA
               ) -> np.ndarray:
    """Centred log-strengths theta_0..theta_{N-1}."""
    import choix

    if model not in MODELS:
        raise ChoiceModelError(f"model: one of {', '.join(MODELS)}, got {model!r}")
    if not answers:
        raise ChoiceModelError("no answers to fit")
    if model == "bradley_terry":
        theta = choix.ilsr_pairwise_dense(wins_matrix(n_levels, answers), alpha=alpha)
    elif model == "plackett_luce":
        theta = choix.ilsr_rankings(n_levels, [tuple(a) for a in answers], alpha=alpha)
    else:
        theta = choix.ilsr_top1(n_levels, [(int(w), tuple(o)) for w, o in answers], alpha=alpha)
    theta = np.asarray(theta, dtype=float)
    return theta - theta.mean()


def peak(scores: np.ndarray) -> float:
    """The level of the highest score, refined by the parabola through the argmax and its
    neighbours (clamped to within half a level of the argmax)."""
    k = int(np.argmax(scores))
    if k == 0 or k == scores.size - 1:
        return float(k)
    left, mid, right = scores[k - 1], scores[k], scores[k + 1]
    curvature = left - 2.0 * mid + right
    if curvature >= 0:
        return float(k)
    offset = 0.5 * (left - right) / curvature
    return float(k + min(max(offset, -0.5), 0.5))


@dataclass(frozen=True)
class ScaleFit:
    model: str
    n_levels: int
    n_participants: int
    n_answers: int
    scores: tuple[float, ...]
    scores_ci: tuple[tuple[float, float], ...]
    best_level: float
    best_level_ci: tuple[float, float]
    argmax_level: int
    resamples: int
    alpha: float


def fit_scale(model: str, n_levels: int, answers_by_participant: Mapping[str, Sequence[Answer]],
              rng: np.random.Generator, resamples: int = BOOTSTRAP_RESAMPLES,
              confidence: float = CONFIDENCE, alpha: float = ALPHA) -> ScaleFit:
    """Scores per level with bootstrap CIs over participants, and the best level with its CI."""
    people = sorted(p for p, a in answers_by_participant.items() if a)
    if len(people) < 2:
        raise ChoiceModelError("a scale needs answers from at least 2 participants")
    if resamples < 100:
        raise ChoiceModelError("resamples: at least 100")
    import choix

    every = [a for p in people for a in answers_by_participant[p]]
    scores = fit_scores(model, n_levels, every, alpha)
    boot_scores = np.empty((resamples, n_levels))
    boot_peaks = np.empty(resamples)
    # Bradley-Terry depends on the answers only through the wins matrix: resampling people is
    # a weighted sum of their matrices, which keeps 1000 resamples to seconds.
    mats = (np.stack([wins_matrix(n_levels, answers_by_participant[p]) for p in people])
            if model == "bradley_terry" else None)
    for b in range(resamples):
        pick = rng.integers(len(people), size=len(people))
        if mats is not None:
            weights = np.bincount(pick, minlength=len(people)).astype(float)
            theta = choix.ilsr_pairwise_dense(np.tensordot(weights, mats, axes=1), alpha=alpha)
            boot_scores[b] = theta - theta.mean()
        else:
            sample = [a for i in pick for a in answers_by_participant[people[int(i)]]]
            boot_scores[b] = fit_scores(model, n_levels, sample, alpha)
        boot_peaks[b] = peak(boot_scores[b])
    q = ((1.0 - confidence) / 2.0, 1.0 - (1.0 - confidence) / 2.0)
    lo, hi = np.quantile(boot_scores, q, axis=0)
    plo, phi = np.quantile(boot_peaks, q)
    return ScaleFit(
        model=model, n_levels=n_levels, n_participants=len(people), n_answers=len(every),
        scores=tuple(float(s) for s in scores),
        scores_ci=tuple((float(a), float(b)) for a, b in zip(lo, hi, strict=True)),
        best_level=peak(scores), best_level_ci=(float(plo), float(phi)),
        argmax_level=int(np.argmax(scores)), resamples=resamples, alpha=alpha,
    )


def spearman(a: Sequence[float], b: Sequence[float]) -> float:
    from scipy import stats as sps

    res = sps.spearmanr(a, b)
    return float(res.statistic) if math.isfinite(res.statistic) else math.nan
