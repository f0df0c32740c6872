"""Where a clip's gait cycle is: its period and the candidate cut points, found on the clip's
curves of time (`simulation.mocap.resample`) to a fraction of a frame.

Pure numpy/scipy. Two steps, each a minimum of one continuous function, so that copies of one
recording at different rates find the same cycle within what their samples resolve:

- **Period** P: the least windowed mean square difference between the joint angles and the same
  angles P later, over every time the clip holds both (`period_cost`). The angles are low-passed at
  PERIOD_LOWPASS_HZ first, below what a 30 Hz copy still holds, so every copy is compared on the
  same band; the window's cosine ramps (PERIOD_RAMP_S) keep the clip's ends, where copies at
  different rates stop a few milliseconds apart, from moving the minimum. It is searched within
  CYCLE_SEARCH_FRACTION of the touchdown-to-touchdown time of one foot, on the canonical grid,
  and refined continuously.
- **Cuts** at that period: every canonical grid time s with no foot on the ground at s and at
  s + P, weighted (`cut_weights`) by how deep inside its flight it lies and by the seam mismatch
  there (`seam_cost`: the low-passed angles' difference across the seam plus their velocity
  difference times SEAM_VELOCITY_S, averaged over SEAM_SMOOTH_S). The loop is the weighted mean of
  the cuts' blended loops (`simulation.mocap.looping`), so no choice between two cuts of nearly
  equal merit decides it.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import minimize_scalar
from scipy.signal import butter, sosfiltfilt

from simulation.mocap.contacts import LoopError
from simulation.mocap.resample import CANONICAL_RATE_HZ

CYCLE_SEARCH_FRACTION = 0.15
PERIOD_LOWPASS_HZ = 10.0
PERIOD_RAMP_S = 0.1
# Points the period cost's window is evaluated at (evenly spaced, whatever the window's length).
PERIOD_COST_POINTS = 400
# A velocity mismatch (rad/s) weighs in the seam cost as an angle mismatch this many seconds long.
SEAM_VELOCITY_S = 0.02
# The seam cost is averaged over cuts this close (s) to the one it prices.
SEAM_SMOOTH_S = 0.015
# The shortest stretch of the clip (s) that must repeat for its period to be measured.
MIN_OVERLAP_S = 0.05


def lowpassed_angles(times_s: np.ndarray, angles_rad: np.ndarray) -> CubicSpline:
    """The angles on the canonical grid `times_s`, low-passed at PERIOD_LOWPASS_HZ (4th-order
    Butterworth, forward and back: no lag), as a spline of time."""
    sos = butter(4, PERIOD_LOWPASS_HZ, fs=CANONICAL_RATE_HZ, output="sos")
    return CubicSpline(times_s, sosfiltfilt(sos, angles_rad, axis=0), axis=0)


def _ramp(u: np.ndarray, a: float, b: float, ramp_s: float) -> np.ndarray:
    rise = np.clip((u - a) / ramp_s, 0.0, 1.0) * np.clip((b - u) / ramp_s, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * rise)


def period_cost(curve: CubicSpline, start_s: float, end_s: float, period_s: float) -> float:
    """Mean over DOFs and the window of (q(t + P) - q(t))^2 (rad^2), t from start_s to
    end_s - P, cosine-ramped over PERIOD_RAMP_S at both ends (shorter if the overlap is)."""
    b = end_s - period_s
    overlap = b - start_s
    if overlap < MIN_OVERLAP_S:
        return math.inf
    u = np.linspace(start_s, b, PERIOD_COST_POINTS)
    w = _ramp(u, start_s, b, min(PERIOD_RAMP_S, overlap / 2.0))
    d = curve(u + period_s) - curve(u)
    return float(np.sum(w[:, None] * d**2) / (np.sum(w) * d.shape[1]))


def loop_period_s(curve: CubicSpline, start_s: float, end_s: float, hint_s: float,
                  *, clip: str = "") -> float:  # fmt: skip
    """The period (s) that minimises `period_cost` within CYCLE_SEARCH_FRACTION of `hint_s`."""
    step = 1.0 / CANONICAL_RATE_HZ
    lo = hint_s * (1.0 - CYCLE_SEARCH_FRACTION)
    hi = min(hint_s * (1.0 + CYCLE_SEARCH_FRACTION), end_s - start_s - MIN_OVERLAP_S)
    if hi <= lo + 2 * step:
        raise LoopError(
            f"clip {clip}: {end_s - start_s:.3f} s are too short for a cycle of about "
            f"{hint_s:.3f} s plus the {MIN_OVERLAP_S:.2f} s that must repeat to measure it")
    grid = np.arange(lo, hi, step)
    costs = np.array([period_cost(curve, start_s, end_s, p) for p in grid])
    i = int(np.clip(np.argmin(costs), 1, grid.size - 2))
    found = minimize_scalar(lambda p: period_cost(curve, start_s, end_s, p),
                            bounds=(grid[i - 1], grid[i + 1]), method="bounded",
                            options={"xatol": 1e-8})  # fmt: skip
    return float(found.x)


def seam_cost(curve: CubicSpline, period_s: float) -> Callable[[float], float]:
    """s -> mean over DOFs of the squared angle difference across a seam cut at s and s + P plus
    the squared velocity difference times SEAM_VELOCITY_S^2 (rad^2), averaged over cuts within
    SEAM_SMOOTH_S of s: two narrow minima a few milliseconds apart become one, so that copies at
    different rates do not choose between them by the noise their samples leave."""
    offsets = np.linspace(-SEAM_SMOOTH_S, SEAM_SMOOTH_S, 7)

    def cost(start_s: float) -> float:
        s = start_s + offsets
        d = curve(s + period_s) - curve(s)
        e = (curve(s + period_s, 1) - curve(s, 1)) * SEAM_VELOCITY_S
        return float(np.mean(d**2) + np.mean(e**2))

    return cost


def _cut_grid(grid_s: np.ndarray, down: np.ndarray, period_s: float, lo_s: float,
              hi_s: float) -> tuple[list[int], list[int]]:  # fmt: skip
    """Grid indices of the cut times in [lo_s, hi_s - P] (the seam cost's smoothing inside too),
    and of those with no foot down at s and at s + P."""
    ahead = int(round(period_s * CANONICAL_RATE_HZ))
    ks = [k for k in range(grid_s.size - ahead)
          if lo_s <= grid_s[k] - SEAM_SMOOTH_S and grid_s[k] + period_s + SEAM_SMOOTH_S <= hi_s]
    return ks, [k for k in ks if not down[k] and not down[k + ahead]]


def cut_weights(curve: CubicSpline, grid_s: np.ndarray, down: np.ndarray, period_s: float,
                lo_s: float, hi_s: float) -> list[tuple[float, float]]:  # fmt: skip
    """(cut time s, weight) for every grid time s in [lo_s, hi_s - P] with no foot down at s and
    at s + P. Within each stretch of such times the weight rises from 0 at its ends to 1 in its
    middle (sin^2), furthest from the contacts, where the loop changes least with the cut, times
    exp(-cost / least cost) of `seam_cost`. Every weight changes continuously with the clip, so
    the loop made of the weighted cuts does too. `down` is per grid time."""
    cost = seam_cost(curve, period_s)
    _, free = _cut_grid(grid_s, down, period_s, lo_s, hi_s)
    stretches: list[list[int]] = []
    for k in free:
        if stretches and k == stretches[-1][-1] + 1:
            stretches[-1].append(k)
        else:
            stretches.append([k])
    out: list[tuple[float, float, float]] = []
    for run in stretches:
        bump = np.sin(np.pi * (np.arange(len(run)) + 1) / (len(run) + 1)) ** 2
        out += [(float(grid_s[k]), float(b), cost(float(grid_s[k])))
                for k, b in zip(run, bump, strict=True)]  # fmt: skip
    if not out:
        return []
    least = max(min(c for _, _, c in out), 1e-12)
    return [(s, b * math.exp(-c / least)) for s, b, c in out]


def cut_fallbacks(curve: CubicSpline, grid_s: np.ndarray, down: np.ndarray, period_s: float,
                  lo_s: float, hi_s: float) -> list[float]:  # fmt: skip
    """Every grid cut time in [lo_s, hi_s - P], those with both ends in flight first, each group
    lowest `seam_cost` first: the single cuts tried when no weighted cut meets the bounds."""
    cost = seam_cost(curve, period_s)
    ks, flight = _cut_grid(grid_s, down, period_s, lo_s, hi_s)
    values = {k: cost(float(grid_s[k])) for k in ks}
    in_flight = set(flight)
    grounded = [k for k in ks if k not in in_flight]
    return [float(grid_s[k]) for k in sorted(flight, key=lambda k: values[k])
            + sorted(grounded, key=lambda k: values[k])]  # fmt: skip
