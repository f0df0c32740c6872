"""Foot contacts and the gait cycle of a clip's frames, the rules the loop and the clip reader
share (definitions in `simulation.mocap.looping`'s docstring). Pure numpy.

- A foot point (the ankle, standing for the heel, and the toe joint, the ball of the foot) is *in
  contact* when it is within CONTACT_HEIGHT_M of its floor level (the 2nd percentile of that point's
  height over both feet and the whole clip) and moves horizontally slower than CONTACT_SPEED_M_S.
  A foot is in contact when either of its points is. Touchdown: the first frame of a foot contact.
- The cycle coordinate: phase 0 at right-foot touchdown, linear between touchdowns.
"""

from __future__ import annotations

import math

import numpy as np

from simulation.bodies.clip import ClipSkeleton, points_fk
from simulation.core.dofs import SIDES
from simulation.core.motion import Motion

CONTACT_HEIGHT_M = 0.03


CONTACT_SPEED_M_S = 1.0


# Contacts separated by less than this are one contact (a foot rocking from heel to ball).
CONTACT_MERGE_GAP_S = 0.05


FLOOR_PERCENTILE = 2.0


class LoopError(ValueError):
    """A clip that cannot be looped, or bad loop settings; the message names the parameter."""


def _speed_m_s(xy: np.ndarray, rate_hz: float) -> np.ndarray:
    return np.linalg.norm(np.gradient(xy, axis=0), axis=1) * rate_hz


def point_contacts(points: dict[str, np.ndarray], rate_hz: float) -> dict[str, np.ndarray]:
    """Contact (bool per frame) of each foot point `heel_l`, `ball_l`, `heel_r`, `ball_r`."""
    out: dict[str, np.ndarray] = {}
    for tag, joint in (("heel", "ankle"), ("ball", "toe")):
        heights = np.concatenate([points[f"{joint}_{s}"][:, 2] for s in SIDES])
        floor = float(np.percentile(heights, FLOOR_PERCENTILE))
        for s in SIDES:
            p = points[f"{joint}_{s}"]
            low = p[:, 2] < floor + CONTACT_HEIGHT_M
            slow = _speed_m_s(p[:, :2], rate_hz) < CONTACT_SPEED_M_S
            out[f"{tag}_{s}"] = merge_gaps(low & slow, int(round(CONTACT_MERGE_GAP_S * rate_hz)))
    return out


def merge_gaps(mask: np.ndarray, max_gap: int) -> np.ndarray:
    """`mask` with gaps of at most `max_gap` frames between two True runs filled."""
    out = mask.astype(bool).copy()
    spans = runs(out)
    for (_, stop), (start, _) in zip(spans[:-1], spans[1:], strict=True):
        if start - stop <= max_gap:
            out[stop:start] = True
    return out


def foot_contacts(points: dict[str, np.ndarray], rate_hz: float) -> dict[str, np.ndarray]:
    """Contact of each foot (`l`, `r`): heel or ball in contact."""
    pc = point_contacts(points, rate_hz)
    gap = int(round(CONTACT_MERGE_GAP_S * rate_hz))
    return {s: merge_gaps(pc[f"heel_{s}"] | pc[f"ball_{s}"], gap) for s in SIDES}


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of each run of True."""
    padded = np.concatenate([[False], mask.astype(bool), [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def touchdowns(contact: np.ndarray) -> np.ndarray:
    """Frames where a contact starts (a contact already under way at frame 0 is not one)."""
    return np.array([a for a, _ in runs(contact) if a > 0], dtype=int)


def skate_cm(points: dict[str, np.ndarray], rate_hz: float) -> float:
    """Mean over whole foot contacts (not cut by the record's start or end) of the foot's
    horizontal travel while in contact (cm); see the module docstring. NaN when there is none."""
    pc = point_contacts(points, rate_hz)
    feet = foot_contacts(points, rate_hz)
    per_contact: list[float] = []
    for s in SIDES:
        for a, b in runs(feet[s]):
            if a == 0 or b == feet[s].shape[0]:
                continue  # cut by the start or end of the record: not a whole contact
            travel = 0.0
            for tag, joint in (("heel", "ankle"), ("ball", "toe")):
                mask = pc[f"{tag}_{s}"][a:b]
                xy = points[f"{joint}_{s}"][a:b, :2]
                steps = np.linalg.norm(np.diff(xy, axis=0), axis=1)
                both = mask[1:] & mask[:-1]
                travel = max(travel, float(np.sum(steps[both])))
            per_contact.append(travel * 100.0)
    return float(np.mean(per_contact)) if per_contact else float("nan")


def periodicity_frames(angles: np.ndarray, lo: int, hi: int) -> int:
    """The lag in [lo, hi] at which the DOF angles best repeat (least mean squared difference)."""
    n = angles.shape[0]
    hi = min(hi, n - 2)
    if hi < lo:
        raise LoopError(f"clip: {n} frames cannot hold a cycle of at least {lo} frames")
    cost = [float(np.mean((angles[lag:] - angles[:-lag]) ** 2)) for lag in range(lo, hi + 1)]
    return lo + int(np.argmin(cost))


def touchdown_period_frames(contacts: dict[str, np.ndarray]) -> float | None:
    """Touchdown-to-touchdown frames of the same foot, mean over the feet that have two."""
    periods: list[int] = []
    for s in SIDES:
        periods.extend(np.diff(touchdowns(contacts[s])).tolist())
    return float(np.mean(periods)) if periods else None


def cycle_u_from_contacts(
    contacts: dict[str, np.ndarray], fallback_period_frames: float | None = None
) -> np.ndarray:
    """Cycle coordinate of every frame from the feet's contacts: phase 0 at right-foot touchdown,
    linear between touchdowns, extrapolated with the cycle period; integer part counts cycles
    from frame 0. `fallback_period_frames` stands in when no foot touches down twice."""
    n = int(contacts["r"].shape[0])
    td_r = touchdowns(contacts["r"])
    period = touchdown_period_frames(contacts)
    if period is None:
        if fallback_period_frames is None:
            raise LoopError("no foot touches down twice: no gait period")
        period = float(fallback_period_frames)
    if td_r.size == 0:
        td_l = touchdowns(contacts["l"])
        if td_l.size == 0:
            raise LoopError("no foot touchdown found")
        td_r = np.array([td_l[0] - period / 2.0])
    frames = np.arange(n, dtype=float)
    if td_r.size >= 2:
        knots_x = np.concatenate([[td_r[0] - period], td_r, [td_r[-1] + period]]).astype(float)
        knots_u = np.arange(-1, td_r.size + 1, dtype=float)
        u = np.interp(frames, knots_x, knots_u)
        before, after = frames < knots_x[0], frames > knots_x[-1]
        u[before] = -1 + (frames[before] - knots_x[0]) / period
        u[after] = knots_u[-1] + (frames[after] - knots_x[-1]) / period
    else:
        u = (frames - td_r[0]) / period
    return u + math.ceil(-u[0]) if u[0] < 0 else u - math.floor(u[0])


def clip_cycle_u(skeleton: ClipSkeleton, motion: Motion) -> np.ndarray:
    """Cycle coordinate of a clip's frames (`cycle_u_from_contacts` on its foot points); with
    fewer than two touchdowns of either foot the joint angles' own period stands in."""
    rate = 1.0 / float(np.mean(np.diff(motion.times_s)))
    contacts = foot_contacts(points_fk(skeleton, motion), rate)
    fallback = None
    if touchdown_period_frames(contacts) is None:
        fallback = float(periodicity_frames(motion.angles_rad, int(0.4 * rate), int(1.0 * rate)))
    try:
        return cycle_u_from_contacts(contacts, fallback)
    except LoopError:
        raise LoopError(f"clip {motion.meta.get('clip', '')}: no foot touchdown found") from None
