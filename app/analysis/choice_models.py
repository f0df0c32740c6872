"""One naturalness scale across designs: choice models fitted with `choix`, per set.

Each level k of a set gets a strength exp(theta_k); the designs' answers are the choice rules of
those strengths:

- Bradley-Terry (`ab`): P(a over b) = exp(theta_a) / (exp(theta_a) + exp(theta_b));
- Plackett-Luce (`abc` with ranks): a ranking is a sequence of top-1 choices from what is left;
- Luce's top-1 choice (`abc` picks, and `pick_one`, a top-1 choice among all N levels):
  P(k | offered S) = exp(theta_k) / sum_{j in S} exp(theta_j).

The levels of a set are an ordered ladder of noise amplitudes, so by default the fit carries a
smoothness prior: the penalised log-likelihood

    l(theta) - smoothing * sum_k (theta_{k+1} - 2 theta_k + theta_{k-1})^2 - alpha * |theta|^2

(every answer as the top-1 choices it is made of: a pair is a choice from 2, a ranking its
successive choices), maximised by scipy's L-BFGS with the analytic gradient. The prior says the
second differences of theta are N(0, 1 / (2 smoothing)) a priori (smoothing 3: sd 0.41, against
the 0.22 of a latent curve of width 3); it orders the levels few participants ever prefer by the
trend of their neighbours instead of by chance, and leaves where the peak is to the data.
`smoothing = 0` is the plain model, fitted by choix's iterative Luce spectral ranking
(`ilsr_pairwise_dense`, `ilsr_rankings`, `ilsr_top1`), with a small regularisation `alpha` so
that a level never chosen still has a finite score. theta is identified up to a constant:
scores are centred to mean 0. Intervals: the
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
SMOOTHING = 3.0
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


def top1_choices(model: str, answers: Sequence[Answer]) -> list[tuple[int, tuple[int, ...]]]:
    """Every answer as the top-1 choices it is made of: (chosen, the others offered)."""
    if model == "bradley_terry":
        return [(int(w), (int(lo),)) for w, lo in answers]
    if model == "luce_top1":
        return [(int(w), tuple(int(x) for x in o)) for w, o in answers]
    out = []
    for ranking in answers:
        r = [int(x) for x in ranking]
        out += [(r[i], tuple(r[i + 1:])) for i in range(len(r) - 1)]
    return out


def _second_differences(n_levels: int) -> np.ndarray:
    d = np.diff(np.eye(n_levels), n=2, axis=0)
    return d.T @ d


ChoiceTable = list[tuple[np.ndarray, np.ndarray, np.ndarray]]


def choice_table(choices: Sequence[tuple[int, tuple[int, ...]]]) -> ChoiceTable:
    """Top-1 choices grouped by the size of their choice set, identical ones merged: per size
    (the distinct rows [chosen, *others] (M, k), each choice's index, each choice's row). A
    set of N levels has few distinct choices (at most N(N-1) pairs), so a fit over them costs
    the same however many participants answered."""
    by_size: dict[int, tuple[list[list[int]], list[int]]] = {}
    for i, (chosen, others) in enumerate(choices):
        rows, index = by_size.setdefault(len(others) + 1, ([], []))
        rows.append([int(chosen), *(int(o) for o in others)])
        index.append(i)
    out = []
    for rows, index in by_size.values():
        unique, inverse = np.unique(np.asarray(rows), axis=0, return_inverse=True)
        out.append((unique, np.asarray(index), np.asarray(inverse).ravel()))
    return out


def penalised_fit(n_levels: int, table: ChoiceTable, weights: np.ndarray, smoothing: float,
                  alpha: float = ALPHA) -> np.ndarray:
    """The penalised maximum-likelihood theta (module docstring) of the table's choices, each
    counted `weights[i]` times; centred."""
    from scipy import optimize
    from scipy.special import logsumexp

    sets = [(unique, np.bincount(inverse, weights=weights[index], minlength=len(unique)))
            for unique, index, inverse in table]
    if not any(float(ws.sum()) > 0 for _u, ws in sets):
        raise ChoiceModelError("no answers to fit")
    penalty = 2.0 * smoothing * _second_differences(n_levels) + 2.0 * alpha * np.eye(n_levels)

    def objective(theta: np.ndarray) -> tuple[float, np.ndarray]:
        nll = 0.5 * float(theta @ penalty @ theta)
        grad = penalty @ theta
        for offered, ws in sets:
            t = theta[offered]
            lse = logsumexp(t, axis=1)
            nll -= float(ws @ (t[:, 0] - lse))
            p = np.exp(t - lse[:, None]) * ws[:, None]
            grad += np.bincount(offered.ravel(), weights=p.ravel(), minlength=n_levels)
            grad -= np.bincount(offered[:, 0], weights=ws, minlength=n_levels)
        return nll, grad

    res = optimize.minimize(objective, np.zeros(n_levels), jac=True, method="L-BFGS-B",
                            options={"ftol": 1e-13, "gtol": 1e-8})
    theta = np.asarray(res.x, dtype=float)
    return theta - theta.mean()


def smooth_scores(n_levels: int, choices: Sequence[tuple[int, tuple[int, ...]]],
                  smoothing: float, alpha: float = ALPHA, weights: Sequence[float] | None = None
                  ) -> np.ndarray:
    """The penalised maximum-likelihood theta of top-1 choices (module docstring), centred.
    `weights`: a count per choice (the bootstrap's resampling), 1 by default."""
    if not choices:
        raise ChoiceModelError("no answers to fit")
    w = np.ones(len(choices)) if weights is None else np.asarray(weights, dtype=float)
    return penalised_fit(n_levels, choice_table(choices), w, smoothing, alpha)


def fit_scores(model: str, n_levels: int, answers: Sequence[Answer], alpha: float = ALPHA,
               smoothing: float = 0.0) -> np.ndarray:
    """Centred log-strengths theta_0..theta_{N-1}: the smoothed fit when `smoothing` > 0, else
    choix's."""
    import choix

    if model not in MODELS:
        raise ChoiceModelError(f"model: one of {', '.join(MODELS)}, got {model!r}")
    if not answers:
        raise ChoiceModelError("no answers to fit")
    if smoothing < 0 or not math.isfinite(smoothing):
        raise ChoiceModelError(f"smoothing: a number >= 0, got {smoothing!r}")
    if smoothing > 0:
        return smooth_scores(n_levels, top1_choices(model, answers), smoothing, alpha)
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
    smoothing: float = 0.0


def fit_scale(model: str, n_levels: int, answers_by_participant: Mapping[str, Sequence[Answer]],
              rng: np.random.Generator, resamples: int = BOOTSTRAP_RESAMPLES,
              confidence: float = CONFIDENCE, alpha: float = ALPHA,
              smoothing: float = SMOOTHING) -> ScaleFit:
    """Scores per level with bootstrap CIs over participants, and the best level with its CI."""
    people = sorted(p for p, a in answers_by_participant.items() if a)
    if len(people) < 2:
        raise ChoiceModelError("a scale needs answers from at least 2 participants")
    if resamples < 100:
        raise ChoiceModelError("resamples: at least 100")
    import choix

    every = [a for p in people for a in answers_by_participant[p]]
    scores = fit_scores(model, n_levels, every, alpha, smoothing)
    boot_scores = np.empty((resamples, n_levels))
    boot_peaks = np.empty(resamples)
    # Bradley-Terry depends on the answers only through the wins matrix: resampling people is
    # a weighted sum of their matrices, which keeps 1000 resamples to seconds. The smoothed
    # fit weights each participant's choices by how often the resample draws them.
    mats = (np.stack([wins_matrix(n_levels, answers_by_participant[p]) for p in people])
            if model == "bradley_terry" and smoothing == 0 else None)
    choices = [top1_choices(model, answers_by_participant[p]) for p in people]
    table = choice_table([c for per in choices for c in per]) if smoothing > 0 else []
    owner = np.repeat(np.arange(len(people)), [len(per) for per in choices])
    for b in range(resamples):
        pick = rng.integers(len(people), size=len(people))
        if smoothing > 0:
            counts = np.bincount(pick, minlength=len(people)).astype(float)
            boot_scores[b] = penalised_fit(n_levels, table, counts[owner], smoothing, alpha)
        elif mats is not None:
            weights = np.bincount(pick, minlength=len(people)).astype(float)
            theta = choix.ilsr_pairwise_dense(np.tensordot(weights, mats, axes=1), alpha=alpha)
            boot_scores[b] = theta - theta.mean()
        else:
            sample = [a for i in pick for a in answers_by_participant[people[int(i)]]]
            boot_scores[b] = fit_scores(model, n_levels, sample, alpha, smoothing)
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
        smoothing=smoothing,
    )


def spearman(a: Sequence[float], b: Sequence[float]) -> float:
    from scipy import stats as sps

    res = sps.spearmanr(a, b)
    return float(res.statistic) if math.isfinite(res.statistic) else math.nan
