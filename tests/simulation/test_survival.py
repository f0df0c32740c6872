"""The survival-curve limit (`simulation.limits.survival`) on synthetic oracles: the fit is
monotone, the limit is where it crosses the criterion, the bootstrap CI covers the population's
limit, and every bad setting is refused by name."""

from __future__ import annotations

import numpy as np
import pytest

from simulation.limits.search import StabilityError
from simulation.limits.survival import (
    N_COARSE,
    crossing,
    fine_amplitudes,
    limit_of,
    measure_curve,
    monotone_fit,
)


def threshold_oracle(thresholds, calls=None):
    """Seed i survives amplitude a when a <= thresholds[i] (each seed's own limit)."""

    def oracle(amplitudes):
        if calls is not None:
            calls.append(list(amplitudes))
        return [tuple(a <= t for t in thresholds) for a in amplitudes]

    return oracle


def test_monotone_fit_pools_a_recovery_instead_of_reading_it_as_a_limit():
    fit = monotone_fit([0.0, 0.5, 1.0, 1.5, 2.0], [1.0, 0.8, 0.95, 0.3, 0.0])
    assert np.all(np.diff(fit) <= 1e-12)
    assert fit[1] == pytest.approx(0.875) and fit[2] == pytest.approx(0.875)
    with pytest.raises(StabilityError, match="ascending"):
        monotone_fit([0.0, 0.0], [1.0, 1.0])


def test_crossing_interpolates_inside_the_cell_and_reports_the_grid_ends():
    assert crossing([0.0, 1.0, 2.0], [1.0, 1.0, 0.8], 0.9) == (pytest.approx(1.5), "estimated")
    assert crossing([0.0, 1.0], [1.0, 0.95], 0.9) == (1.0, "above_grid")
    assert crossing([0.0, 1.0], [0.5, 0.0], 0.9) == (0.0, "below_grid")


def test_fine_amplitudes_fill_the_cells_around_the_first_drop():
    coarse = [0.0, 1.0, 2.0, 3.0]
    fine = fine_amplitudes(coarse, [1.0, 1.0, 0.5, 0.0], 0.9, n_fine=3)
    assert fine == pytest.approx([1.5, 2.5])  # linspace(1, 3, 5) inside, minus the coarse 2.0
    assert fine_amplitudes(coarse, [1.0] * 4, 0.9) == []
    assert fine_amplitudes(coarse, [0.5] * 4, 0.9) == []


def test_limit_of_a_known_population_and_its_ci():
    rng = np.random.default_rng(5)
    thresholds = rng.uniform(0.8, 1.6, size=40)
    calls: list[list[float]] = []
    curve = measure_curve(threshold_oracle(list(thresholds), calls), top=3.0, n_seeds=40,
                          rng=np.random.default_rng(1), resamples=400)  # fmt: skip
    assert curve.status == "estimated"
    assert len(calls) == 2 and len(calls[0]) == N_COARSE  # coarse, then fine near the drop
    assert len(curve.amplitudes) >= 12 and list(curve.amplitudes) == sorted(curve.amplitudes)
    # the population's 90% survival amplitude (10th percentile of thresholds) lies in the CI
    true = 0.8 + 0.1 * 0.8
    lo, hi = curve.ci95
    assert lo <= curve.limit <= hi
    assert lo <= true + 0.1 and hi >= true - 0.1
    assert np.all(np.diff(curve.fit) <= 1e-12)
    lo_cell, hi_cell = curve.cell()
    assert lo_cell <= curve.limit <= hi_cell


def test_identical_seeds_give_a_point_ci_and_the_same_limit_each_run():
    a = measure_curve(threshold_oracle([1.2] * 10), top=3.0, n_seeds=10,
                      rng=np.random.default_rng(0), resamples=50)  # fmt: skip
    b = measure_curve(threshold_oracle([1.2] * 10), top=3.0, n_seeds=10,
                      rng=np.random.default_rng(0), resamples=50)  # fmt: skip
    assert a == b
    assert a.ci95[0] == pytest.approx(a.ci95[1])
    assert 1.0 <= a.limit <= 1.4


def test_statuses_at_the_grid_ends():
    above = measure_curve(threshold_oracle([9.0] * 5), top=2.0, n_seeds=5,
                          rng=np.random.default_rng(0), resamples=10)  # fmt: skip
    assert above.status == "above_grid" and above.limit == 2.0 and above.above_grid
    assert above.cell() is None
    below = measure_curve(threshold_oracle([-1.0] * 5), top=2.0, n_seeds=5,
                          rng=np.random.default_rng(0), resamples=10)  # fmt: skip
    assert below.status == "below_grid" and below.limit == 0.0


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [({"criterion": 1.0}, "criterion"), ({"n_coarse": 8}, "n_coarse"), ({"n_seeds": 1}, "seeds")],
)
def test_bad_settings_are_refused_by_name(kwargs, needle):
    args = {"top": 1.0, "n_seeds": 4, "rng": np.random.default_rng(0), **kwargs}
    with pytest.raises(StabilityError, match=needle):
        measure_curve(threshold_oracle([0.5] * args["n_seeds"]), **args)


def test_an_oracle_with_the_wrong_shape_is_refused():
    with pytest.raises(StabilityError, match="oracle"):
        measure_curve(lambda amps: [(True,)] * len(amps), top=1.0, n_seeds=3,
                      rng=np.random.default_rng(0))  # fmt: skip


def test_limit_of_matches_the_fit_of_the_matrix():
    m = np.array([[1, 1, 1, 1], [1, 1, 1, 0], [1, 0, 0, 0]], dtype=bool)
    limit, status, fit = limit_of([0.0, 1.0, 2.0], m, 0.9)
    assert status == "estimated" and fit.tolist() == [1.0, 0.75, 0.25]
    assert limit == pytest.approx(0.4)
