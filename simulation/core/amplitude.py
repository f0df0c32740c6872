"""Amplitude bookkeeping: the one place where levels, amplitudes and percentages are converted.

The amplitude of a set is stated as peak-to-peak radians on the reference DOF (scale 1.0) and as a
percentage of that DOF's nominal peak-to-peak range. Level k of N (k = 0 .. N - 1, level 0 the
unperturbed run) has the fraction k / (N - 1) of the set's maximum.

Worked example (the paper's male runner, maximum 0.65 rad on a 1.5 rad shoulder swing): level 3 of
10 is 0.217 rad, 14.4% of the swing; the mean choice 3.32 is 0.240 rad, 16.0%, 36.9% of the maximum.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass


class AmplitudeError(ValueError):
    """A level, amplitude or range that cannot be used; the message names the parameter."""


def _number(value: float, name: str) -> float:
    if isinstance(value, bool):
        raise AmplitudeError(f"{name}: expected a number, got {value!r}")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise AmplitudeError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(number):
        raise AmplitudeError(f"{name}: must be finite, got {value!r}")
    return number


def check_amplitude_rad(amplitude_rad: float, name: str = "amplitude_rad") -> float:
    """A finite amplitude >= 0 (rad peak-to-peak), or an AmplitudeError naming `name`."""
    number = _number(amplitude_rad, name)
    if number < 0:
        raise AmplitudeError(f"{name}: must be >= 0, got {amplitude_rad!r}")
    return number


def _check_n_levels(n_levels: int) -> int:
    try:
        n = operator.index(n_levels)
    except TypeError:
        raise AmplitudeError(f"n_levels: expected an integer, got {n_levels!r}") from None
    if isinstance(n_levels, bool) or n < 2:
        raise AmplitudeError(f"n_levels: a set needs at least 2 levels, got {n_levels!r}")
    return n


def _check_level(level: float, n: int, *, integral: bool) -> float:
    value = _number(level, "level")
    if integral and value != int(value):
        raise AmplitudeError(f"level: expected an integer level, got {level!r}")
    if not 0 <= value <= n - 1:
        raise AmplitudeError(f"level: must lie in 0 .. {n - 1} for {n} levels, got {level!r}")
    return value


def fraction_of_maximum(level: float, n_levels: int) -> float:
    """k / (N - 1): the share of the set's maximum at level k (a mean choice may be fractional)."""
    n = _check_n_levels(n_levels)
    return _check_level(level, n, integral=False) / (n - 1)


def level_amplitude_rad(level: int, n_levels: int, maximum_rad: float) -> float:
    """The amplitude (rad peak-to-peak on the reference DOF) of level k of N."""
    n = _check_n_levels(n_levels)
    k = _check_level(level, n, integral=True)
    return k / (n - 1) * check_amplitude_rad(maximum_rad, "maximum_rad")


def pct_of_nominal(amplitude_rad: float, nominal_rad: float) -> float:
    """An amplitude as % of the reference DOF's nominal peak-to-peak range."""
    amplitude = check_amplitude_rad(amplitude_rad)
    nominal = _number(nominal_rad, "nominal_rad")
    if nominal <= 0:
        raise AmplitudeError(f"nominal_rad: must be > 0, got {nominal_rad!r}")
    return 100.0 * amplitude / nominal


@dataclass(frozen=True)
class ChoiceAmplitude:
    """What a chosen level (or a mean of choices) means as noise."""
    choice: float
    n_levels: int
    fraction_of_maximum: float
    amplitude_rad: float
    pct_of_nominal: float | None


def choice_to_amplitude(
    choice: float, n_levels: int, maximum_rad: float, nominal_rad: float | None = None
) -> ChoiceAmplitude:
    """A participant's choice, or the mean of several (fractional, assuming perception is locally
    linear in amplitude as the paper does), as amplitude, fraction of the maximum and % of the
    nominal range (when `nominal_rad` is given)."""
    n = _check_n_levels(n_levels)
    fraction = fraction_of_maximum(choice, n)
    amplitude = fraction * check_amplitude_rad(maximum_rad, "maximum_rad")
    pct = None if nominal_rad is None else pct_of_nominal(amplitude, nominal_rad)
    return ChoiceAmplitude(
        choice=float(choice),
        n_levels=n,
        fraction_of_maximum=fraction,
        amplitude_rad=amplitude,
        pct_of_nominal=pct,
    )
