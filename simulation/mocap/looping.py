"""Gait cycles of a clip: foot contacts, cycle detection, seam blending, looping and foot skate.

Pure numpy/scipy. A clip holds one gait cycle and a little more; `loop_clip` cuts one cycle out of
it, blends the seam so that every DOF's angle and velocity are continuous across it, advances the
root by the cycle's displacement each repetition, keeps the heading straight (+x) and resamples to
any frame rate and duration.

Definitions (stated here once, used by the docs and tests):
- A foot point (the ankle, standing for the heel, and the toe joint, the ball of the foot) is *in
  contact* when it is within CONTACT_HEIGHT_M of its floor level (the 2nd percentile of that point's
  height over both feet and the whole clip) and moves horizontally slower than CONTACT_SPEED_M_S.
  A foot is in contact when either of its points is. Touchdown: the first frame of a foot contact.
- Foot skate (cm): for each foot contact, the larger of the heel's and the ball's horizontal path
  while that point is in contact; `skate_cm` is the mean over the contacts.
- The cycle (`simulation.mocap.cycle_search`), found on the clip's curves of time
  (`simulation.mocap.resample`) to a fraction of a frame, so copies of one recording at different
  rates give the same loop: the period P minimises the windowed mean square difference between
  the joint angles and the angles P later, within 15% of the touchdown-to-touchdown time of one
  foot; every cut s at that period with no foot on the ground at s and at s + P is blended on its
  own (below), and the cycle is the weighted mean of those whose seams meet the bounds
  (`blended_cycle`), sampled at a whole number of samples per period, close to 240 Hz.
- Seam blending: the mismatch d = q(s+P) - q(s) and the velocity mismatch e are removed by a cubic
  Hermite correction c(k) = d h01(tau) + beta h11(tau), zero with zero slope at the cycle's start,
  d with slope e at its end, so the loop is C1 at the seam. tau(k) runs from 0 to 1 over the cycle
  at a pace that is 1 in flight (both feet off the ground) and STANCE_WEIGHT while a foot is down:
  the correction happens while no foot is on the ground, so it adds next to no foot skate.
- The loop at time t shows the clip at its own time t (the file's time axis), folded into the
  cycle: where the cuts fall decides only where their corrections sit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation, Slerp

from simulation.bodies.clip import points_fk, radius_m
from simulation.core.dofs import DOF_NAMES, SIDES
from simulation.core.motion import Motion
from simulation.core.rotations import matrix_to_quat_wxyz, quat_wxyz_to_matrix, rotation_log
from simulation.mocap.contacts import (
    LoopError,
    cycle_u_from_contacts,
    foot_contacts,
    periodicity_frames,
    skate_cm,
    touchdown_period_frames,
)
from simulation.mocap.cycle_search import (
    PERIOD_LOWPASS_HZ,
    SEAM_SMOOTH_S,
    cut_fallbacks,
    cut_weights,
    loop_period_s,
    lowpassed_angles,
)
from simulation.mocap.resample import (
    CANONICAL_RATE_HZ,
    LOOP_LOWPASS_HZ,
    ClipCurves,
    clip_curves,
)

if TYPE_CHECKING:
    from simulation.mocap.clips import Clip

# The seam correction's pace while a foot is on the ground, relative to flight (see cut_cycle).
STANCE_WEIGHT = 0.02
# The flight-weight smoothing window (s): 9 frames at 120 Hz.
SMOOTH_S = 0.075


def _exp(v: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(v.reshape(-1, 3)).as_matrix().reshape(v.shape[:-1] + (3, 3))


@dataclass(frozen=True)
class Cycle:
    """One blended cycle: `samples` evenly spaced samples over one period (rate_hz = samples /
    period_s, close to CANONICAL_RATE_HZ), periodic in angles and orientation, periodic up to
    +displacement_m in position. Times (`start_s`) are on the clip file's time axis."""
    angles_rad: np.ndarray  # (N, n)
    root_pos_m: np.ndarray  # (N, 3), heading along +x, floor at z = 0
    root_rot: np.ndarray  # (N, 3, 3)
    displacement_m: float  # root advance per cycle, along +x
    rate_hz: float
    start_s: float  # the cut's start on the file's time axis
    start_frame: int  # the clip frame nearest the cut's start (frames after the dropped ones)
    phase_at_start: float  # gait phase (cycle_u mod 1) at the cut's start
    raw_angle_step_rad: np.ndarray  # (n,) seam step before blending
    raw_velocity_jump_rad: np.ndarray  # (n,) seam velocity jump (per sample) before blending
    floor_shift_m: float
    heading_rad: float
    max_correction_rad: float = 0.0  # largest change the seam correction makes to any DOF angle
    max_cut_mismatch_rad: float = 0.0  # largest |q(s + P) - q(s)| over the DOFs
    seam_weight: float = 1.0  # flight_weights at the seam: 1 = both feet off the ground
    cuts: int = 1  # how many cuts' blended cycles this one is the weighted mean of
    cut_span_s: tuple[float, float] = (0.0, 0.0)  # the earliest and latest of their starts

    @property
    def samples(self) -> int:
        return int(self.angles_rad.shape[0])

    @property
    def cycle_s(self) -> float:
        return self.samples / self.rate_hz

    def clip_frames(self, clip_rate_hz: float) -> slice:
        """The clip's recorded frames (after the dropped ones) that the cycle spans."""
        return slice(self.start_frame, self.start_frame + int(round(self.cycle_s * clip_rate_hz)))


# A cut is accepted only if its correction changes no angle by more than this many times the
# cut's largest angle mismatch (a velocity mismatch corrected over a short flight can otherwise
# bend the cycle far from the recording).
MAX_CORRECTION_FACTOR = 2.0
# How many of the fallback cuts are tried when no weighted cut meets the bounds.
SEAM_CANDIDATES = 400
# Cuts weighing less than this fraction of the heaviest are left out of the mean.
MIN_CUT_WEIGHT = 1e-3
# How far inside the recording's ends a cut's samples stay (s): within the first and last 30 ms
# the curves of a 60 Hz and a 120 Hz copy differ by up to 0.1 rad (the splines' and the low-pass
# filter's end conditions), further in by at most 0.03.
CUT_EDGE_S = 0.04


@dataclass(frozen=True)
class ClipTimebase:
    """What the cycle search needs of a clip, on the canonical grid (see resample.py)."""
    curves: ClipCurves
    grid_s: np.ndarray  # canonical times inside the recorded span
    down: np.ndarray  # per grid time: a foot on the ground
    cycle_u: np.ndarray  # per grid time: the gait's cycle coordinate from these contacts
    period_hint_s: float  # one foot's touchdown-to-touchdown time (else the angles' periodicity)
    heading_rad: float  # direction of the root's straight-line path over the clip (from +x)
    speed_m_s: float  # the root's speed along that line (least squares over the clip)

    def down_at(self, times_s: np.ndarray) -> np.ndarray:
        k = np.rint((np.asarray(times_s) - self.grid_s[0]) * CANONICAL_RATE_HZ).astype(int)
        return self.down[np.clip(k, 0, self.down.size - 1)]


def clip_timebase(clip: Clip) -> ClipTimebase:
    curves = clip_curves(clip, LOOP_LOWPASS_HZ)
    grid = curves.grid_s()
    canonical = curves.motion_at(grid)
    contacts = foot_contacts(points_fk(clip.skeleton, canonical), CANONICAL_RATE_HZ)
    hint = touchdown_period_frames(contacts)
    fallback = None
    if hint is None:
        rate = CANONICAL_RATE_HZ
        hint = fallback = float(
            periodicity_frames(canonical.angles_rad, int(0.4 * rate), int(1.0 * rate)))
    try:
        cycle_u = cycle_u_from_contacts(contacts, fallback)
    except LoopError:
        cycle_u = canonical.cycle_u  # no touchdown at all: the clip's own, interpolated
    vx, vy = (np.polyfit(grid, canonical.root_pos_m[:, i], 1)[0] for i in (0, 1))
    return ClipTimebase(curves=curves, grid_s=grid, down=contacts["l"] | contacts["r"],
                        cycle_u=cycle_u, period_hint_s=hint / CANONICAL_RATE_HZ,
                        heading_rad=math.atan2(vy, vx), speed_m_s=math.hypot(vx, vy))  # fmt: skip


def meets_bounds(cycle: Cycle, report: dict[str, Any]) -> bool:
    return bool(
        report["max_step_over_p99"] <= 1.0
        and report["max_velocity_jump_over_p99"] <= 1.0
        and cycle.max_correction_rad <= MAX_CORRECTION_FACTOR * cycle.max_cut_mismatch_rad
    )


def blended_cycle(clip: Clip, base: ClipTimebase | None = None) -> Cycle:
    """The clip's cycle: the period from `loop_period_s`; then every cut at that period with both
    seam ends in flight (`cut_weights`) is blended on its own (`cut_cycle`), those whose seam keeps
    every DOF's angle step and velocity change within the clip's own 99th-percentile
    sample-to-sample values (`seam_report`) and whose correction stays within
    MAX_CORRECTION_FACTOR times the cut's mismatch are kept, and the cycle is their weighted mean
    (`mean_cycle`), C1 everywhere since each is. If none is kept, the single cut of
    `cut_fallbacks` that meets the bounds, or the first of them (its seam report then says
    `meets_bound: false`)."""
    base = base or clip_timebase(clip)
    curves = base.curves
    smooth = lowpassed_angles(base.grid_s, curves.angles(base.grid_s))
    # a cut stays CUT_EDGE_S inside the recording: near its ends the curves depend on the rate
    lo, hi = base.grid_s[0] + CUT_EDGE_S, base.grid_s[-1] - CUT_EDGE_S
    period = loop_period_s(smooth, base.grid_s[0], base.grid_s[-1], base.period_hint_s,
                           clip=clip.name)  # fmt: skip
    reference = reference_angles(curves, cycle_rate_hz(period))
    weighted = cut_weights(smooth, base.grid_s, base.down, period, lo, hi)
    top = max((w for _, w in weighted), default=0.0)
    kept: list[tuple[Cycle, float]] = []
    for start, weight in weighted:
        if weight < MIN_CUT_WEIGHT * top:
            continue
        cycle = cut_cycle(clip, base, start, period)
        if meets_bounds(cycle, seam_report(cycle, reference, curves.dof_names)):
            kept.append((cycle, weight))
    if kept:
        return settle(clip, mean_cycle(kept))
    fallbacks = cut_fallbacks(smooth, base.grid_s, base.down, period, lo, hi)
    if not fallbacks:
        need = period + 2 * (CUT_EDGE_S + SEAM_SMOOTH_S)
        raise LoopError(
            f"clip {clip.name}: {curves.end_s - curves.start_s:.3f} s are too few to cut a cycle "
            f"of {period:.3f} s: it needs at least {need:.3f} s (the cycle, and "
            f"{CUT_EDGE_S + SEAM_SMOOTH_S:.3f} s on both sides for the seam)")
    first: Cycle | None = None
    for start in fallbacks[:SEAM_CANDIDATES]:
        cycle = cut_cycle(clip, base, start, period)
        if meets_bounds(cycle, seam_report(cycle, reference, curves.dof_names)):
            return settle(clip, cycle)
        first = first or cycle
    assert first is not None
    return settle(clip, first)


def mean_cycle(weighted: list[tuple[Cycle, float]]) -> Cycle:
    """The weighted mean of cycles of one period and heading (unsettled: positions in the clip's
    turned frame), sampled from the heaviest one's start; angles and positions averaged,
    orientations by their normalised mean quaternion."""
    ref = max(weighted, key=lambda cw: cw[1])[0]
    n = ref.samples
    total = sum(w for _, w in weighted)
    angles = np.zeros_like(ref.angles_rad)
    pos = np.zeros_like(ref.root_pos_m)
    quat = np.zeros((n, 4))
    ref_quat = matrix_to_quat_wxyz(ref.root_rot)
    for cycle, weight in weighted:
        # this cycle's samples at the reference's sample times (x in this cycle's samples)
        a, p, rot = cycle_at(cycle, np.arange(n) + (ref.start_s - cycle.start_s) * cycle.rate_hz)
        angles += weight * a
        pos += weight * p
        q = matrix_to_quat_wxyz(rot)
        q *= np.sign(np.sum(q * ref_quat, axis=1, keepdims=True))
        quat += weight * q
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    return replace(
        ref,
        angles_rad=angles / total,
        root_pos_m=pos / total,
        root_rot=quat_wxyz_to_matrix(quat),
        max_correction_rad=max(c.max_correction_rad for c, _ in weighted),
        max_cut_mismatch_rad=max(c.max_cut_mismatch_rad for c, _ in weighted),
        cuts=len(weighted),
        cut_span_s=(min(c.start_s for c, _ in weighted), max(c.start_s for c, _ in weighted)),
    )


def settle(clip: Clip, cycle: Cycle) -> Cycle:
    """Floor at z = 0 under the lowest sole point over the cycle (no frame puts a foot into the
    floor), the path's start at x = 0 and its mean lateral position at y = 0."""
    probe = Motion(
        times_s=np.arange(cycle.samples) / cycle.rate_hz,
        dof_names=tuple(clip.motion.dof_names),
        angles_rad=cycle.angles_rad,
        root_pos_m=cycle.root_pos_m,
        root_quat_wxyz=matrix_to_quat_wxyz(cycle.root_rot),
        cycle_u=np.zeros(cycle.samples),
    )
    pts = points_fk(clip.skeleton, probe)
    # the floor under the lowest surface of the foot capsules (axis points minus their radius)
    soles = np.concatenate([
        pts[f"{n}_{s}"][:, 2] - radius_m(clip.skeleton, f"foot_{s}")
        for n in ("toe_tip", "toe", "ankle") for s in SIDES
    ])  # fmt: skip
    floor = float(np.min(soles))
    pos = cycle.root_pos_m
    return replace(cycle, root_pos_m=pos - np.array([pos[0, 0], float(np.mean(pos[:, 1])), floor]),
                   floor_shift_m=floor)  # fmt: skip


def cycle_rate_hz(period_s: float) -> float:
    """The sample rate of a cycle of this period: a whole number of samples per period, as close
    to CANONICAL_RATE_HZ as that allows."""
    return max(4, int(round(period_s * CANONICAL_RATE_HZ))) / period_s


def reference_angles(curves: ClipCurves, rate_hz: float) -> np.ndarray:
    """The clip's angles sampled at `rate_hz` over its recorded span: the seam bounds' reference."""
    n = int(math.floor((curves.end_s - curves.start_s) * rate_hz + 1e-9)) + 1
    return curves.angles(curves.start_s + np.arange(n) / rate_hz)


def flight_weights(down: np.ndarray, rate_hz: float) -> np.ndarray:
    """Per sample of the cut, how fast the seam correction may progress: 1 while both feet are
    off the ground, STANCE_WEIGHT while a foot is down (so the correction moves no foot in
    contact), smoothed over SMOOTH_S so the correction stays C1."""
    w = np.where(down, STANCE_WEIGHT, 1.0)
    width = max(1, 2 * int(round(SMOOTH_S * rate_hz / 2.0)) + 1)
    kernel = np.ones(width) / width
    padded = np.pad(w, width // 2, mode="edge")
    return np.convolve(padded, kernel, mode="valid")


def warped_hermite(weights: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """h01 and h11 at the warped time tau(k) = W(k) / W(P) (W the running integral of the
    weights) for k = 0..P-1, and d tau / d k at the seam."""
    cumulative = np.concatenate([[0.0], np.cumsum(0.5 * (weights[:-1] + weights[1:]))])
    tau = cumulative / cumulative[-1]
    h01 = 3 * tau**2 - 2 * tau**3
    h11 = tau**3 - tau**2
    return h01[:-1], h11[:-1], float(weights[-1] / cumulative[-1])


def _central(values: np.ndarray, k: int) -> np.ndarray:
    return 0.5 * (values[k + 1] - values[k - 1])


def cut_cycle(clip: Clip, base: ClipTimebase, start_s: float, period_s: float) -> Cycle:
    """Sample one period from start_s on the clip's curves and blend the seam (see the module
    docstring); positions stay in the clip's frame turned to the heading (`settle` places the
    cycle on the floor). Samples k = -1 .. N + 1 are taken so the seam's velocities are central
    differences; the cycle keeps k = 0 .. N - 1."""
    rate = cycle_rate_hz(period_s)
    period = int(round(period_s * rate))
    times = start_s + np.arange(-1, period + 2) / rate
    window = base.curves.motion_at(times)
    start = 1  # the cut's first sample in the window
    weights = flight_weights(base.down_at(times[start : start + period + 1]), rate)
    h01, h11_unit, slope = warped_hermite(weights)
    # the h11 term matches the velocity at the seam: d c / d k = slope * beta there
    h11 = h11_unit / slope / period

    q = window.angles_rad
    d = q[start + period] - q[start]
    e = _central(q, start + period) - _central(q, start)
    correction_q = np.outer(h01, d) + np.outer(h11 * period, e)
    angles = q[start : start + period] - correction_q

    # heading and advance from the whole clip's path, not from the cut's two ends: a runner who
    # speeds up or slows down would otherwise advance by a different amount per cycle for a
    # different cut; the cut's own mismatch along the path is corrected like the others
    p = window.root_pos_m
    heading, advance = base.heading_rad, base.speed_m_s * period_s
    c, s_ = math.cos(-heading), math.sin(-heading)
    turn = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    p_turned = p @ turn.T
    d_p = p_turned[start + period] - p_turned[start] - np.array([advance, 0.0, 0.0])
    e_p = _central(p_turned, start + period) - _central(p_turned, start)
    pos = p_turned[start : start + period] - np.outer(h01, d_p) - np.outer(h11 * period, e_p)

    rot = turn @ quat_wxyz_to_matrix(window.root_quat_wxyz)
    d_r = rotation_log(rot[start + period] @ rot[start].T)
    w_s = rotation_log(rot[start + 1] @ rot[start - 1].T) / 2.0
    w_e = rotation_log(rot[start + period + 1] @ rot[start + period - 1].T) / 2.0
    correction = np.outer(h01, d_r) + np.outer(h11 * period, w_e - w_s)
    rot_loop = _exp(-correction) @ rot[start : start + period]

    first_frame = clip.dropped_leading_frames / clip.frame_rate_hz  # on the file's time axis
    return Cycle(
        angles_rad=angles,
        root_pos_m=pos,
        root_rot=rot_loop,
        displacement_m=float(advance),
        rate_hz=rate,
        start_s=float(start_s),
        start_frame=int(round((start_s - first_frame) * clip.frame_rate_hz)),
        phase_at_start=float(np.interp(start_s, base.grid_s, base.cycle_u) % 1.0),
        raw_angle_step_rad=np.abs(q[start + period - 1] - q[start]),
        raw_velocity_jump_rad=np.abs(e),
        floor_shift_m=0.0,
        heading_rad=heading,
        max_correction_rad=float(np.max(np.abs(correction_q))),
        max_cut_mismatch_rad=float(np.max(np.abs(d))),
        seam_weight=float(weights[0]),
    )


def _periodic_eval(values: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Values of a periodic sampled signal (P, m) at fractional sample positions x (periodic cubic
    spline through the samples; exact at integer x)."""
    period = values.shape[0]
    closed = np.vstack([values, values[:1]])
    spline = CubicSpline(np.arange(period + 1), closed, axis=0, bc_type="periodic")
    return spline(np.mod(x, period))


def cycle_at(cycle: Cycle, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Angles (rad), root positions (m) and root rotations of the repeated cycle at fractional
    sample positions x from its start: angles periodic (`_periodic_eval`), positions periodic
    after removing the steady advance of displacement_m per cycle, rotations by slerp."""
    period = cycle.samples
    angles = _periodic_eval(cycle.angles_rad, x)
    drift = np.outer(np.arange(period) / period, [cycle.displacement_m, 0.0, 0.0])
    pos = _periodic_eval(cycle.root_pos_m - drift, x)
    pos[:, 0] += x / period * cycle.displacement_m
    closed = np.concatenate([cycle.root_rot, cycle.root_rot[:1]])
    slerp = Slerp(np.arange(period + 1), Rotation.from_matrix(closed))
    return angles, pos, slerp(np.mod(x, period)).as_matrix()


def cycle_motion(cycle: Cycle, *, duration_s: float, fps: float, meta: dict[str, Any]) -> Motion:
    """The looped cycle as a Motion: round(duration_s * fps) frames from t = 0. Loop time t shows
    the clip at its own time t (the file's time axis), folded into the cycle, so the loop does not
    depend on where the cut fell or on the clip's frame rate; the root starts at x = 0."""
    n = int(round(duration_s * fps))
    times = np.arange(n) / fps
    period = cycle.samples
    x = (times - cycle.start_s) * cycle.rate_hz  # position in cycle samples from the cut's start
    angles, pos, rot = cycle_at(cycle, x)
    pos[:, 0] -= pos[0, 0] if n else 0.0
    cycle_u = x / period + cycle.phase_at_start
    if n:
        cycle_u -= math.floor(cycle_u[0])
    return Motion(
        times_s=times,
        dof_names=tuple(meta.get("dof_names", ())) or DOF_NAMES,
        angles_rad=angles,
        root_pos_m=pos,
        root_quat_wxyz=matrix_to_quat_wxyz(rot),
        cycle_u=cycle_u,
        meta={k: v for k, v in meta.items() if k != "dof_names"},
    )


LOOP_METHOD = (
    f"the clip as cubic splines of time, low-passed at {LOOP_LOWPASS_HZ:g} Hz and sampled at "
    f"{CANONICAL_RATE_HZ:g} Hz; period: least windowed mean square difference of the joint angles "
    f"and the angles one period later (low-passed at {PERIOD_LOWPASS_HZ:g} Hz), refined "
    f"continuously; cuts: every sample time with both seam ends in flight, each blended by a cubic "
    f"Hermite correction paced by the flight phases (C1), the loop their weighted mean (weights "
    f"rising toward the middle of each flight and falling with the seam mismatch); loop time t "
    f"shows the clip at its own time t"
)


def seam_report(cycle: Cycle, clip_angles_rad: np.ndarray, dof_names: tuple[str, ...]) -> dict:
    """Seam figures at the cycle's sample rate: per DOF the angle step and velocity jump across the
    seam (rad, per sample) after blending and before, against the 99th-percentile sample-to-sample
    angle step and velocity change of the clip sampled at that rate (`reference_angles`)."""
    a = cycle.angles_rad
    # the samples around the seam: ..., N-2, N-1 | 0, 1, ...
    step = np.abs(a[0] - a[-1])
    jump = np.abs((a[1] - a[0]) - (a[-1] - a[-2]))
    # the velocity change across the seam, as a second difference centred on the seam
    seam_accel = np.abs(a[0] - 2 * a[-1] + a[-2])
    seam_accel = np.maximum(seam_accel, np.abs(a[1] - 2 * a[0] + a[-1]))
    steps = np.abs(np.diff(clip_angles_rad, axis=0))
    accels = np.abs(np.diff(clip_angles_rad, n=2, axis=0))
    p99_step = np.percentile(steps, 99, axis=0)
    p99_accel = np.percentile(accels, 99, axis=0)
    ratio_step = float(np.max(step / np.maximum(p99_step, 1e-12)))
    ratio_accel = float(np.max(seam_accel / np.maximum(p99_accel, 1e-12)))
    return {
        "method": LOOP_METHOD,
        "period_s": round(cycle.cycle_s, 6),
        "start_s": round(cycle.start_s, 6),
        "start_frame": cycle.start_frame,
        "samples": cycle.samples,
        "rate_hz": cycle.rate_hz,
        "max_step_over_p99": ratio_step,
        "max_velocity_jump_over_p99": ratio_accel,
        "raw_max_step_over_p99": float(
            np.max(cycle.raw_angle_step_rad / np.maximum(p99_step, 1e-12))
        ),
        "raw_max_velocity_jump_over_p99": float(
            np.max(cycle.raw_velocity_jump_rad / np.maximum(p99_accel, 1e-12))
        ),
        "per_dof": {
            name: {
                "step_rad": float(step[i]),
                "velocity_jump_rad": float(seam_accel[i]),
                "p99_step_rad": float(p99_step[i]),
                "p99_velocity_change_rad": float(p99_accel[i]),
                "raw_step_rad": float(cycle.raw_angle_step_rad[i]),
                "raw_velocity_jump_rad": float(cycle.raw_velocity_jump_rad[i]),
            }
            for i, name in enumerate(dof_names)
        },
        "jump_rad_max": float(np.max(step)),
        "velocity_jump_rad_per_frame_max": float(np.max(jump)),
        "heading_correction_rad": cycle.heading_rad,
        "max_correction_rad": cycle.max_correction_rad,
        "max_cut_mismatch_rad": cycle.max_cut_mismatch_rad,
        "seam_in_flight": bool(cycle.seam_weight > 0.5),
        "cuts": cycle.cuts,
        "cut_starts_s": [round(cycle.cut_span_s[0], 6), round(cycle.cut_span_s[1], 6)],
        "floor_shift_m": cycle.floor_shift_m,
    }


@dataclass(frozen=True)
class LoopedClip:
    motion: Motion
    cycle_s: float
    seam: dict[str, Any]
    skate_cm: float  # after looping, at the clip's frame rate (see skate_cm())
    skate_clip_cm: float  # the clip as recorded
    speed_m_s: float
    cycle: Cycle


def loop_clip(clip: Clip, duration_s: float, fps: float) -> LoopedClip:
    """A seamless loop of the clip: exactly round(duration_s * fps) frames from t = 0, root
    advanced by the cycle's displacement each repetition, heading along +x, `cycle_u` from the
    clip's own cycle (phase 0 at right-foot touchdown)."""
    for value, what in ((duration_s, "duration_s"), (fps, "fps")):
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise LoopError(f"{what} must be a positive number, got {value!r}")
    if round(duration_s * fps) < 2:
        raise LoopError(f"duration_s * fps must give at least 2 frames, got {duration_s * fps}")
    base = clip_timebase(clip)
    cycle = blended_cycle(clip, base)
    meta = {"source": "mocap", "clip": clip.name, "clip_sha256": clip.sha256}
    motion = cycle_motion(cycle, duration_s=duration_s, fps=fps, meta=meta)
    # skate of the loop at the cycle's rate over three cycles, and of the clip as recorded
    three = cycle_motion(cycle, duration_s=3 * cycle.cycle_s, fps=cycle.rate_hz, meta=meta)
    skate_loop = skate_cm(points_fk(clip.skeleton, three), cycle.rate_hz)
    skate_raw = skate_cm(clip.points_fk(), clip.frame_rate_hz)
    curves = base.curves
    seam = seam_report(cycle, reference_angles(curves, cycle.rate_hz), curves.dof_names)
    seam["meets_bound"] = bool(
        seam["max_step_over_p99"] <= 1.0 and seam["max_velocity_jump_over_p99"] <= 1.0
    )
    seam["skate_cm_clip"] = skate_raw
    seam["skate_cm_loop"] = skate_loop
    return LoopedClip(
        motion=motion,
        cycle_s=cycle.cycle_s,
        seam=seam,
        skate_cm=skate_loop,
        skate_clip_cm=skate_raw,
        speed_m_s=cycle.displacement_m / cycle.cycle_s,
        cycle=cycle,
    )
