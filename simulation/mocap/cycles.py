"""Gait cycles of any record of foot points and joint angles, by one kinematic rule shared by the
clips and the simulated runners, and the curves compared between them. Pure numpy.

- Touchdowns: `simulation.mocap.contacts.foot_contacts` on the heel (ankle joint) and ball points,
  whatever produced them (a clip's skeleton, a runner's MuJoCo body).
- The cycle coordinate u: 0 at each right-foot touchdown, linear between touchdowns, extrapolated
  with the mean touchdown-to-touchdown period before the first and after the last.
- A record's cycles are the windows [u0 + m, u0 + m + 1) for m = 0, 1, ... that the record covers,
  u0 its first frame's u; each is resampled at PHASE_POINTS phases (linear interpolation in u) and
  indexed by phase u mod 1, so index 0 is right touchdown whatever the window's start. A clip of
  1.2 cycles gives one window (all its data); a long simulation gives one per cycle.
- Per-cycle range: the mean over a record's windows of each window's max - min.
- Knee at toe-off: the least knee flexion from mid-stance to TOE_OFF_WINDOW_S after the last
  contact frame of each whole stance (the push-off's extension).
- Thigh retraction: at each touchdown of a leg preceded by a whole swing, the hip flexion's maximum
  over that swing minus its value at touchdown (the thigh swinging back before the foot lands).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from simulation.core.dofs import SIDES
from simulation.mocap.contacts import LoopError, cycle_u_from_contacts, foot_contacts, runs

PHASE_POINTS = 100
# The knee extends fully just before or just after the foot leaves the ground.
TOE_OFF_WINDOW_S = 0.1


class CycleError(ValueError):
    """A record without a whole gait cycle; the message says what it lacks."""


def cycle_windows(angles: np.ndarray, cycle_u: np.ndarray, n: int = PHASE_POINTS) -> np.ndarray:
    """(W, n, J) the record's whole cycles (module docstring), index i at phase i / n."""
    angles = np.asarray(angles, dtype=float)
    if angles.ndim == 1:
        angles = angles[:, None]
    u = np.asarray(cycle_u, dtype=float)
    u0, u1 = float(u[0]), float(u[-1])
    count = int(math.floor(u1 - u0 + 1e-9))
    if count < 1:
        raise CycleError(f"the record spans {u1 - u0:.2f} cycles; a whole cycle is needed")
    phases = np.arange(n) / n
    out = np.empty((count, n, angles.shape[1]))
    for m in range(count):
        start = u0 + m
        # the u values in [start, start + 1) whose phase (u mod 1) is i / n
        query = np.floor(start) + phases
        query = np.where(query < start, query + 1.0, query)
        for j in range(angles.shape[1]):
            out[m, :, j] = np.interp(query, u, angles[:, j])
    return out


@dataclass(frozen=True)
class CycleCurves:
    """One record's gait cycle for a list of joints."""
    joints: tuple[str, ...]
    mean_rad: np.ndarray  # (n, J) mean over the record's windows, index i at phase i / n
    range_rad: np.ndarray  # (J,) per-cycle range: mean over windows of max - min
    windows: int


def cycle_curves(angles: np.ndarray, cycle_u: np.ndarray, joints: tuple[str, ...],
                 n: int = PHASE_POINTS) -> CycleCurves:  # fmt: skip
    win = cycle_windows(angles, cycle_u, n)
    return CycleCurves(
        joints=tuple(joints),
        mean_rad=win.mean(axis=0),
        range_rad=(win.max(axis=1) - win.min(axis=1)).mean(axis=0),
        windows=int(win.shape[0]),
    )


def record_cycle_u(points: dict[str, np.ndarray], rate_hz: float,
                   fallback_period_frames: float | None = None) -> np.ndarray:  # fmt: skip
    """The cycle coordinate of a record from its foot points (`ankle_l`, `toe_l`, ... in m)."""
    try:
        return cycle_u_from_contacts(foot_contacts(points, rate_hz), fallback_period_frames)
    except LoopError as exc:
        raise CycleError(str(exc)) from None


def knee_at_toe_off_rad(points: dict[str, np.ndarray], rate_hz: float,
                        knee_rad: dict[str, np.ndarray]) -> np.ndarray:  # fmt: skip
    """Per whole stance of either leg, the knee's extension at push-off: its least flexion (rad)
    from the stance's midpoint to TOE_OFF_WINDOW_S after the last contact frame."""
    contacts = foot_contacts(points, rate_hz)
    after = int(round(TOE_OFF_WINDOW_S * rate_hz))
    out: list[float] = []
    for s in SIDES:
        n = contacts[s].shape[0]
        for a, b in runs(contacts[s]):
            if a > 0 and b + after <= n:
                out.append(float(np.min(knee_rad[s][(a + b) // 2:b + after])))
    return np.array(out)


def thigh_retraction_rad(points: dict[str, np.ndarray], rate_hz: float,
                         hip_rad: dict[str, np.ndarray]) -> np.ndarray:  # fmt: skip
    """Per touchdown after a whole swing: hip flexion's swing maximum minus its touchdown value."""
    contacts = foot_contacts(points, rate_hz)
    out: list[float] = []
    for s in SIDES:
        spans = runs(contacts[s])
        for (_, off), (on, _) in zip(spans[:-1], spans[1:], strict=True):
            swing = hip_rad[s][off:on + 1]
            out.append(float(swing.max() - hip_rad[s][on]))
    return np.array(out)


def zero_lag_correlation(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson correlation of two cycles sampled at the same phases."""
    a = np.asarray(a, dtype=float) - np.mean(a)
    b = np.asarray(b, dtype=float) - np.mean(b)
    den = float(np.sqrt(np.sum(a * a) * np.sum(b * b)))
    return float(np.sum(a * b) / den) if den > 0 else float("nan")


def best_lag(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(lag in cycles, correlation) of the circular shift of `a` that best matches `b`; a positive
    lag means `a` runs ahead of `b` by that fraction of a cycle."""
    n = len(a)
    corr = [zero_lag_correlation(np.roll(a, k), b) for k in range(n)]
    k = int(np.nanargmax(corr))
    lag = k / n if k <= n // 2 else (k - n) / n
    return lag, float(corr[k])
