"""Pair schedules (balanced per participant, both orders across participants) and the choice
models on one scale: Bradley-Terry, Plackett-Luce and Luce's top-1 fitted with choix, against the
latent curves of simulated observers."""

from __future__ import annotations

from collections import Counter

import choix
import numpy as np
import pytest

from app.analysis.choice_models import (
    ChoiceModelError,
    fit_scale,
    fit_scores,
    peak,
    spearman,
    wins_matrix,
)
from app.experiments.pair_schedules import (
    ScheduleError,
    level_counts,
    n_pairs,
    orient,
    pair_schedule,
)
from app.pilot.latent import LatentSpec, draw_latent


@pytest.mark.parametrize("n_levels", [2, 3, 4, 7, 10, 21, 41])
def test_balanced_incomplete_schedules_balance_every_level(n_levels: int) -> None:
    ks = {1, n_levels // 2, n_levels, n_pairs(n_levels) // 2, n_pairs(n_levels)}
    for k in sorted(k for k in ks if 1 <= k <= n_pairs(n_levels)):
        for m in range(3):
            pairs = pair_schedule("balanced_incomplete", n_levels, participant_number=m,
                                  rng=np.random.default_rng([n_levels, k, m]),
                                  pairs_per_participant=k)
            counts = level_counts(pairs, n_levels)
            assert len(pairs) == k and counts.max() - counts.min() <= 1
            assert len({tuple(sorted(p)) for p in pairs}) == k  # no pair twice
            assert all(a != b for a, b in pairs)


def test_all_pairs_and_both_orders_across_participants() -> None:
    seen: Counter[tuple[int, int]] = Counter()
    for m in range(4):
        pairs = pair_schedule("all_pairs", 6, participant_number=m,
                              rng=np.random.default_rng(m))
        assert sorted(tuple(sorted(p)) for p in pairs) == [(i, j) for i in range(6)
                                                           for j in range(i + 1, 6)]
        seen.update(pairs)
    # Every ordered pair twice in four participants: both orders equally often.
    assert set(seen.values()) == {2} and len(seen) == 30
    assert orient((2, 5), 0) == (5, 2) and orient((2, 5), 1) == (2, 5)


def test_schedule_errors_name_their_key() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ScheduleError, match="pairs_per_participant"):
        pair_schedule("balanced_incomplete", 4, participant_number=0, rng=rng,
                      pairs_per_participant=7)
    with pytest.raises(ScheduleError, match="schedule"):
        pair_schedule("round_robin", 4, participant_number=0, rng=rng)
    with pytest.raises(ScheduleError, match="levels"):
        pair_schedule("all_pairs", 1, participant_number=0, rng=rng)


def test_the_dense_fit_equals_choix_on_the_comparison_list() -> None:
    rng = np.random.default_rng(1)
    answers = [tuple(rng.permutation(6)[:2]) for _ in range(300)]
    dense = fit_scores("bradley_terry", 6, answers)
    listed = choix.ilsr_pairwise(6, answers, alpha=0.01)
    assert dense == pytest.approx(listed - listed.mean(), abs=1e-6)
    assert wins_matrix(3, [(0, 1), (0, 1), (2, 0)]).tolist() == [[0, 2, 0], [0, 0, 0],
                                                                  [1, 0, 0]]


def test_peak_refines_the_argmax_with_a_parabola() -> None:
    k = np.arange(10, dtype=float)
    assert peak(-((k - 3.3) ** 2)) == pytest.approx(3.3)
    assert peak(-((k - 0.2) ** 2)) == 0.0  # at an end: the argmax
    assert peak(np.array([0.0, 1.0, 1.0, 0.0])) == pytest.approx(1.5)


def _observers(n: int, spec: LatentSpec, seed: int, trials: int
               ) -> tuple[dict[str, list], dict[str, list]]:
    ab: dict[str, list] = {}
    picks: dict[str, list] = {}
    for m in range(n):
        rng = np.random.default_rng([seed, m])
        obs = draw_latent(spec, rng)
        pairs = pair_schedule("balanced_incomplete", 10, participant_number=m, rng=rng,
                              pairs_per_participant=trials)
        ab[f"P{m}"] = [(a, b) if obs.prefers_first(a, b, rng) else (b, a) for a, b in pairs]
        chosen = [obs.pick(list(range(10)), rng) for _ in range(3)]
        picks[f"P{m}"] = [(c, tuple(j for j in range(10) if j != c)) for c in chosen]
    return ab, picks


def test_bradley_terry_recovers_the_mean_latent_curve_and_agrees_with_pick_one() -> None:
    spec = LatentSpec(mean=3, between_sd=1, width=3)
    ab, picks = _observers(40, spec, seed=2, trials=30)
    bt = fit_scale("bradley_terry", 10, ab, np.random.default_rng(0), resamples=200)
    assert spearman(bt.scores, spec.mean_curve(10)) >= 0.95
    assert bt.best_level_ci[0] <= 3.0 <= bt.best_level_ci[1]
    assert all(lo <= s <= hi for s, (lo, hi) in zip(bt.scores, bt.scores_ci, strict=True))
    top1 = fit_scale("luce_top1", 10, picks, np.random.default_rng(0), resamples=200)
    assert spearman(bt.scores, top1.scores) >= 0.8
    assert (bt.n_participants, bt.n_answers) == (40, 1200)


def test_plackett_luce_on_rankings_of_three() -> None:
    spec = LatentSpec(mean=6, between_sd=0.5, width=2)
    answers: dict[str, list] = {}
    for m in range(30):
        rng = np.random.default_rng([9, m])
        obs = draw_latent(spec, rng)
        rows = []
        for _ in range(10):
            offered = [int(x) for x in rng.choice(10, size=3, replace=False)]
            rows.append(tuple(offered[i] for i in obs.rank(offered, rng)))
        answers[f"P{m}"] = rows
    fit = fit_scale("plackett_luce", 10, answers, np.random.default_rng(1), resamples=100)
    assert fit.argmax_level in (5, 6, 7)
    assert spearman(fit.scores, spec.mean_curve(10)) >= 0.9


def test_choice_model_errors() -> None:
    with pytest.raises(ChoiceModelError, match="model"):
        fit_scores("thurstone", 3, [(0, 1)])
    with pytest.raises(ChoiceModelError, match="no answers"):
        fit_scores("bradley_terry", 3, [])
    with pytest.raises(ChoiceModelError, match="2 participants"):
        fit_scale("bradley_terry", 3, {"P1": [(0, 1)]}, np.random.default_rng(0))


def test_latent_ratings_map_the_curve_onto_the_scale() -> None:
    spec = LatentSpec(mean=3, between_sd=0, width=3, within_sd=0)
    obs = draw_latent(spec, np.random.default_rng(0))
    rng = np.random.default_rng(0)
    assert obs.rate(3, 10, 7, rng) == 7  # the peak: the top of the scale
    assert obs.rate(9, 10, 7, rng) < obs.rate(6, 10, 7, rng) < 7
    assert all(1 <= obs.rate(k, 10, 7, rng) <= 7 for k in range(10))


def test_the_smoothed_fit_is_the_penalised_likelihood_maximum() -> None:
    from scipy import optimize
    from scipy.special import logsumexp

    from app.analysis.choice_models import smooth_scores, top1_choices

    rng = np.random.default_rng(3)
    truth = -((np.arange(8) - 3.0) / 2.0) ** 2
    ranks = []
    for _ in range(300):
        offered = [int(x) for x in rng.choice(8, size=3, replace=False)]
        left, ranking = list(offered), []
        while left:
            p = np.exp(truth[left] - logsumexp(truth[left]))
            ranking.append(left.pop(int(rng.choice(len(left), p=p))))
        ranks.append(tuple(ranking))
    choices = top1_choices("plackett_luce", ranks)
    assert len(choices) == 2 * len(ranks)
    d2 = np.diff(np.eye(8), n=2, axis=0)
    triples = np.array([[c, *o] for c, o in choices if len(o) == 2])
    pairs = np.array([[c, *o] for c, o in choices if len(o) == 1])

    def penalised(theta: np.ndarray, s: float) -> float:
        ll = sum(float(np.sum(theta[g[:, 0]] - logsumexp(theta[g], axis=1)))
                 for g in (triples, pairs))
        return -(ll - s * np.sum((d2 @ theta) ** 2) - 0.01 * theta @ theta)

    for s in (0.5, 3.0):
        got = smooth_scores(8, choices, s)
        # The maximum: the objective's numerical gradient vanishes there (theta is centred,
        # and alpha makes the centred point the optimum), and no nearby point is better.
        grad = optimize.approx_fprime(got, penalised, 1e-6, s)
        assert np.abs(grad).max() < 1e-3, grad
        nearby = got + 0.05 * rng.standard_normal((30, 8))
        assert all(penalised(got, s) <= penalised(x, s) for x in nearby)
        assert abs(got.mean()) < 1e-9
    rough = np.sum((d2 @ smooth_scores(8, choices, 0.01)) ** 2)
    smooth = np.sum((d2 @ smooth_scores(8, choices, 30.0)) ** 2)
    assert smooth < rough
    # A weight of 2 is the choice given twice; near 0 smoothing it is the plain MLE of choix.
    twice = smooth_scores(8, choices + choices[:50], 3.0)
    weighted = smooth_scores(8, choices, 3.0, weights=[2.0] * 50 + [1.0] * (len(choices) - 50))
    np.testing.assert_allclose(twice, weighted, atol=1e-5)
    plain = fit_scores("plackett_luce", 8, ranks, alpha=1e-4)
    near = fit_scores("plackett_luce", 8, ranks, alpha=1e-4, smoothing=1e-6)
    np.testing.assert_allclose(near, plain, atol=0.02)
    with pytest.raises(ChoiceModelError, match="smoothing"):
        fit_scores("plackett_luce", 8, ranks, smoothing=-1.0)
