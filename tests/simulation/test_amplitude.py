"""Amplitude bookkeeping (simulation/core/amplitude.py): the paper's worked example, invariants."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from simulation.core.amplitude import (
    AmplitudeError,
    check_amplitude_rad,
    choice_to_amplitude,
    fraction_of_maximum,
    level_amplitude_rad,
    pct_of_nominal,
)

FAST = settings(max_examples=40, derandomize=True, deadline=None)


def test_paper_worked_example_male_runner():
    maximum, swing = 0.65, 1.5
    level3 = level_amplitude_rad(3, 10, maximum)
    assert round(level3, 3) == 0.217
    assert round(pct_of_nominal(level3, swing), 1) == 14.4
    mean = choice_to_amplitude(3.32, 10, maximum, swing)
    assert round(mean.amplitude_rad, 3) == 0.240
    assert round(mean.pct_of_nominal, 1) == 16.0
    assert round(100 * mean.fraction_of_maximum, 1) == 36.9
    # The stability limit itself: "about 45% of the nominal peak-to-peak value".
    assert round(pct_of_nominal(maximum, swing), 1) == 43.3


@FAST
@given(n=st.integers(min_value=2, max_value=50), maximum=st.floats(min_value=0.0, max_value=5.0))
def test_levels_span_zero_to_the_maximum_linearly(n, maximum):
    amplitudes = [level_amplitude_rad(k, n, maximum) for k in range(n)]
    assert amplitudes[0] == 0.0
    assert amplitudes[-1] == pytest.approx(maximum)
    steps = [b - a for a, b in zip(amplitudes[:-1], amplitudes[1:], strict=True)]
    assert all(s == pytest.approx(maximum / (n - 1), abs=1e-12) for s in steps)
    for k in range(n):
        assert fraction_of_maximum(k, n) == k / (n - 1)
        assert choice_to_amplitude(k, n, maximum).amplitude_rad == pytest.approx(amplitudes[k])


def test_choice_without_nominal_has_no_percentage():
    assert choice_to_amplitude(2, 5, 1.0).pct_of_nominal is None


@pytest.mark.parametrize(
    ("call", "parameter"),
    [
        (lambda: level_amplitude_rad(3, 10, -0.1), "maximum_rad"),
        (lambda: level_amplitude_rad(3, 10, float("nan")), "maximum_rad"),
        (lambda: level_amplitude_rad(10, 10, 0.65), "level"),
        (lambda: level_amplitude_rad(-1, 10, 0.65), "level"),
        (lambda: level_amplitude_rad(2.5, 10, 0.65), "level"),
        (lambda: level_amplitude_rad(0, 1, 0.65), "n_levels"),
        (lambda: level_amplitude_rad(0, 2.0, 0.65), "n_levels"),
        (lambda: fraction_of_maximum(float("nan"), 10), "level"),
        (lambda: pct_of_nominal(0.2, 0.0), "nominal_rad"),
        (lambda: pct_of_nominal(-0.2, 1.0), "amplitude_rad"),
        (lambda: check_amplitude_rad(float("inf"), "amplitude_rad_p2p"), "amplitude_rad_p2p"),
        (lambda: choice_to_amplitude(3.32, 10, 0.65, -1.5), "nominal_rad"),
    ],
)
def test_bad_input_names_its_parameter(call, parameter):
    with pytest.raises(AmplitudeError, match=parameter):
        call()
