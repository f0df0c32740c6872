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
- The cycle: the period P (frames) and start s that minimise the seam mismatch (angles and
  velocities of every DOF and of the root's height and velocity, each normalised by its typical
  frame-to-frame change) for P within 15% of the touchdown-to-touchdown time of the same foot.
- Seam blending: the mismatch d = q[s+P] - q[s] and the velocity mismatch e are removed by a cubic
  Hermite correction c(k) = d h01(tau) + beta h11(tau), zero with zero slope at the cycle's start,
  d with slope e at its end, so the loop is C1 at the seam. tau(k) runs from 0 to 1 over the cycle
  at a pace that is 1 in flight (both feet off the ground) and STANCE_WEIGHT while a foot is down:
  the correction happens while no foot is on the ground, so it adds next to no foot skate. The
  cut is chosen with its seam in flight (see `blended_cycle`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation, Slerp

from simulation.bodies.clip import ClipSkeleton, points_fk, radius_m
from simulation.core.dofs import DOF_NAMES, SIDES
from simulation.core.motion import Motion
from simulation.core.rotations import matrix_to_quat_wxyz, quat_wxyz_to_matrix, rotation_log
from simulation.mocap.contacts import (
    LoopError,
    foot_contacts,
    periodicity_frames,
    skate_cm,
    touchdown_cycle_frames,
)

if TYPE_CHECKING:
    from simulation.mocap.clips import Clip

CYCLE_SEARCH_FRACTION = 0.15
# The seam correction's pace while a foot is on the ground, relative to flight (see cut_cycle).
STANCE_WEIGHT = 0.02
SMOOTH_FRAMES = 9


# ------------------------------------------------------------------------------------ contacts


# ------------------------------------------------------------------------------------ cycles


def _central(values: np.ndarray, k: int) -> np.ndarray:
    return 0.5 * (values[k + 1] - values[k - 1])


def _seam_signals(motion: Motion) -> np.ndarray:
    """Angles plus root height, normalised by each column's median frame-to-frame step."""
    cols = np.column_stack([motion.angles_rad, motion.root_pos_m[:, 2]])
    step = np.median(np.abs(np.diff(cols, axis=0)), axis=0)
    return cols / np.maximum(step, 1e-6)


def find_cycle(skeleton: ClipSkeleton, motion: Motion) -> tuple[int, int, float]:
    """(start frame s, period P in frames, cost) of the best cut; see the module docstring."""
    return cycle_candidates(skeleton, motion)[0]


def cycle_candidates(skeleton: ClipSkeleton, motion: Motion) -> list[tuple[int, int, float]]:
    """Every cut (start s, period P, cost) in the search range, lowest seam mismatch first."""
    rate = 1.0 / float(np.mean(np.diff(motion.times_s)))
    hint = touchdown_cycle_frames(skeleton, motion)
    if hint is None:
        hint = float(periodicity_frames(motion.angles_rad, int(0.4 * rate), int(1.0 * rate)))
    sig = _seam_signals(motion)
    n = sig.shape[0]
    lo = max(4, int(math.floor(hint * (1 - CYCLE_SEARCH_FRACTION))))
    hi = int(math.ceil(hint * (1 + CYCLE_SEARCH_FRACTION)))
    found: list[tuple[int, int, float]] = []
    for period in range(lo, hi + 1):
        for start in range(1, n - period - 1):
            d = sig[start + period] - sig[start]
            e = _central(sig, start + period) - _central(sig, start)
            found.append((start, period, float(np.mean(d**2) + np.mean(e**2))))
    if not found:
        raise LoopError(
            f"clip {motion.meta.get('clip', '')}: {n} frames are too few for a cycle of about "
            f"{hint:.0f} frames plus the frames the seam needs on both sides"
        )
    return sorted(found, key=lambda c: c[2])


def _hermite(k: np.ndarray, period: int) -> tuple[np.ndarray, np.ndarray]:
    tau = k / period
    return 3 * tau**2 - 2 * tau**3, tau**3 - tau**2  # h01, h11


def _rotvec(m: np.ndarray) -> np.ndarray:
    return rotation_log(m)


def _exp(v: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(v.reshape(-1, 3)).as_matrix().reshape(v.shape[:-1] + (3, 3))


@dataclass(frozen=True)
class Cycle:
    """One blended cycle at the clip's frame rate: P frames, periodic in angles and orientation,
    periodic up to +displacement_m in position."""
    angles_rad: np.ndarray  # (P, n)
    root_pos_m: np.ndarray  # (P, 3), heading along +x, floor at z = 0
    root_rot: np.ndarray  # (P, 3, 3)
    displacement_m: float  # root advance per cycle, along +x
    rate_hz: float
    start_frame: int
    phase_at_start: float  # gait phase (cycle_u mod 1) of the cycle's first frame
    raw_angle_step_rad: np.ndarray  # (n,) seam step before blending
    raw_velocity_jump_rad: np.ndarray  # (n,) seam velocity jump (per frame) before blending
    floor_shift_m: float
    heading_rad: float
    max_correction_rad: float = 0.0  # largest change the seam correction makes to any DOF angle
    max_cut_mismatch_rad: float = 0.0  # largest |q[s+P] - q[s]| over the DOFs
    seam_weight: float = 1.0  # flight_weights at the seam: 1 = both feet off the ground

    @property
    def period_frames(self) -> int:
        return int(self.angles_rad.shape[0])

    @property
    def cycle_s(self) -> float:
        return self.period_frames / self.rate_hz


# How many of the lowest-mismatch cuts are tried for one whose blended seam meets the bound.
SEAM_CANDIDATES = 400
# A cut is accepted only if its correction changes no angle by more than this many times the
# cut's largest angle mismatch (a velocity mismatch corrected over a short flight can otherwise
# bend the cycle far from the recording).
MAX_CORRECTION_FACTOR = 2.0


def blended_cycle(clip: Clip) -> Cycle:
    """The clip's cycle: of the cuts in order of seam mismatch, those with the seam in a flight
    phase (no foot on the ground) first, the first whose blended seam keeps every DOF's angle
    step and velocity change within the clip's own 99th-percentile frame-to-frame values
    (`seam_report`) and whose correction stays within MAX_CORRECTION_FACTOR times the cut's
    mismatch; the first candidate if none of the first SEAM_CANDIDATES does (its seam report
    then says `meets_bound: false`)."""
    candidates = cycle_candidates(clip.skeleton, clip.motion)
    contacts = _clip_contacts(clip)
    down = contacts["l"] | contacts["r"]
    # seams in flight first: there the correction can run while no foot is on the ground
    in_flight = [c for c in candidates if not down[c[0]] and not down[c[0] + c[1]]]
    others = [c for c in candidates if down[c[0]] or down[c[0] + c[1]]]
    first: Cycle | None = None
    for start, period, _ in (in_flight + others)[:SEAM_CANDIDATES]:
        cycle = cut_cycle(clip, start, period)
        report = seam_report(cycle, clip.motion.angles_rad, clip.motion.dof_names)
        if (
            report["max_step_over_p99"] <= 1.0
            and report["max_velocity_jump_over_p99"] <= 1.0
            and cycle.max_correction_rad <= MAX_CORRECTION_FACTOR * cycle.max_cut_mismatch_rad
        ):
            return cycle
        first = first or cycle
    assert first is not None
    return first


def flight_weights(clip: Clip, start: int, period: int) -> np.ndarray:
    """Per frame of the cut (P + 1 values), how fast the seam correction may progress: 1 while
    both feet are off the ground, STANCE_WEIGHT while a foot is down (so the correction moves no
    foot in contact), smoothed over SMOOTH_FRAMES so the correction stays C1."""
    contacts = _clip_contacts(clip)
    down = contacts["l"] | contacts["r"]
    w = np.where(down[start : start + period + 1], STANCE_WEIGHT, 1.0)
    kernel = np.ones(SMOOTH_FRAMES) / SMOOTH_FRAMES
    padded = np.pad(w, SMOOTH_FRAMES // 2, mode="edge")
    return np.convolve(padded, kernel, mode="valid")


def _clip_contacts(clip: Clip) -> dict[str, np.ndarray]:
    return foot_contacts(clip.points_fk(), clip.frame_rate_hz)


def warped_hermite(weights: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """h01 and h11 at the warped time tau(k) = W(k) / W(P) (W the running integral of the
    weights) for k = 0..P-1, and d tau / d k at the seam."""
    cumulative = np.concatenate([[0.0], np.cumsum(0.5 * (weights[:-1] + weights[1:]))])
    tau = cumulative / cumulative[-1]
    h01 = 3 * tau**2 - 2 * tau**3
    h11 = tau**3 - tau**2
    return h01[:-1], h11[:-1], float(weights[-1] / cumulative[-1])


def cut_cycle(clip: Clip, start: int, period: int) -> Cycle:
    """Cut frames [start, start + period) and blend the seam (see the module docstring)."""
    motion, skeleton = clip.motion, clip.skeleton
    rate = clip.frame_rate_hz
    h01, h11_unit, slope = warped_hermite(flight_weights(clip, start, period))
    # the h11 term matches the velocity at the seam: d c / d k = slope * beta there
    h11 = h11_unit / slope / period

    q = motion.angles_rad
    d = q[start + period] - q[start]
    e = _central(q, start + period) - _central(q, start)
    correction_q = np.outer(h01, d) + np.outer(h11 * period, e)
    angles = q[start : start + period] - correction_q
    seam_weight = float(flight_weights(clip, start, period)[0])

    p = motion.root_pos_m
    disp = p[start + period] - p[start]
    heading = math.atan2(disp[1], disp[0])
    c, s_ = math.cos(-heading), math.sin(-heading)
    turn = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    p_turned = p @ turn.T
    disp_turned = p_turned[start + period] - p_turned[start]
    d_p = disp_turned * np.array([0.0, 1.0, 1.0])  # only the lateral and vertical offsets mismatch
    e_p = _central(p_turned, start + period) - _central(p_turned, start)
    pos = p_turned[start : start + period] - np.outer(h01, d_p) - np.outer(h11 * period, e_p)


    rot = turn @ quat_wxyz_to_matrix(motion.root_quat_wxyz)
    d_r = _rotvec(rot[start + period] @ rot[start].T)
    w_s = _rotvec(rot[start + 1] @ rot[start - 1].T) / 2.0
    w_e = _rotvec(rot[start + period + 1] @ rot[start + period - 1].T) / 2.0
    correction = np.outer(h01, d_r) + np.outer(h11 * period, w_e - w_s)
    rot_loop = _exp(-correction) @ rot[start : start + period]

    # floor at z = 0, the start of the path at x = 0, the path's mean lateral position at y = 0
    probe = replace(
        motion,
        times_s=motion.times_s[:period],
        angles_rad=angles,
        root_pos_m=pos,
        root_quat_wxyz=_quat(rot_loop),
        cycle_u=motion.cycle_u[:period],
    )
    pts = points_fk(skeleton, probe)
    # the floor under the lowest surface of the foot capsules (axis points minus their radius)

    soles = np.concatenate([
        pts[f"{n}_{s}"][:, 2] - radius_m(skeleton, f"foot_{s}")
        for n in ("toe_tip", "toe", "ankle") for s in SIDES
    ])  # fmt: skip
    # the lowest sole point over the cycle: no frame puts a foot into the floor
    floor = float(np.min(soles))
    pos = pos - np.array([pos[0, 0], float(np.mean(pos[:, 1])), floor])
    return Cycle(
        angles_rad=angles,
        root_pos_m=pos,
        root_rot=rot_loop,
        displacement_m=float(disp_turned[0]),
        rate_hz=rate,
        start_frame=start,
        phase_at_start=float(motion.cycle_u[start] % 1.0),
        raw_angle_step_rad=np.abs(q[start + period - 1] - q[start]) if period else d,
        raw_velocity_jump_rad=np.abs(e),
        floor_shift_m=floor,
        heading_rad=heading,
        max_correction_rad=float(np.max(np.abs(correction_q))),
        max_cut_mismatch_rad=float(np.max(np.abs(d))),
        seam_weight=seam_weight,
    )


def _quat(rot: np.ndarray) -> np.ndarray:
    return matrix_to_quat_wxyz(rot)


def _periodic_eval(values: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Values of a periodic sampled signal (P, m) at fractional frame positions x (periodic cubic
    spline through the samples; exact at integer x)."""
    period = values.shape[0]
    closed = np.vstack([values, values[:1]])
    spline = CubicSpline(np.arange(period + 1), closed, axis=0, bc_type="periodic")
    return spline(np.mod(x, period))


def cycle_motion(cycle: Cycle, *, duration_s: float, fps: float, meta: dict[str, Any]) -> Motion:
    """The looped cycle as a Motion: round(duration_s * fps) frames from t = 0."""
    n = int(round(duration_s * fps))
    times = np.arange(n) / fps
    x = times * cycle.rate_hz  # position in clip frames from the cycle's start
    period = cycle.period_frames
    reps = np.floor(x / period)
    angles = _periodic_eval(cycle.angles_rad, x)
    # position: periodic after removing the steady advance
    drift = np.outer(np.arange(period) / period, [cycle.displacement_m, 0.0, 0.0])
    pos = _periodic_eval(cycle.root_pos_m - drift, x)
    pos[:, 0] += x / period * cycle.displacement_m
    closed = np.concatenate([cycle.root_rot, cycle.root_rot[:1]])
    slerp = Slerp(np.arange(period + 1), Rotation.from_matrix(closed))
    rot = slerp(np.mod(x, period)).as_matrix()
    cycle_u = x / period + cycle.phase_at_start
    del reps
    return Motion(
        times_s=times,
        dof_names=tuple(meta.get("dof_names", ())) or _dof_names(),
        angles_rad=angles,
        root_pos_m=pos,
        root_quat_wxyz=_quat(rot),
        cycle_u=cycle_u,
        meta={k: v for k, v in meta.items() if k != "dof_names"},
    )


def _dof_names() -> tuple[str, ...]:
    return DOF_NAMES


def seam_report(cycle: Cycle, clip_angles_rad: np.ndarray, dof_names: tuple[str, ...]) -> dict:
    """Seam figures at the clip's frame rate: per DOF the angle step and velocity jump across the
    seam (rad, per frame) after blending and before, against the clip's own 99th-percentile
    frame-to-frame angle step and velocity change."""
    a = cycle.angles_rad
    # the frames around the seam: ..., P-2, P-1 | 0, 1, ...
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
        "method": "cubic Hermite correction paced by the flight phases, seam in flight (C1 seam)",
        "start_frame": cycle.start_frame,
        "period_frames": cycle.period_frames,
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
    cycle = blended_cycle(clip)
    meta = {"source": "mocap", "clip": clip.name, "clip_sha256": clip.sha256}
    motion = cycle_motion(cycle, duration_s=duration_s, fps=fps, meta=meta)
    # skate of the loop at the clip's rate over three cycles, and of the clip as recorded
    three = cycle_motion(cycle, duration_s=3 * cycle.cycle_s, fps=cycle.rate_hz, meta=meta)
    skate_loop = skate_cm(points_fk(clip.skeleton, three), cycle.rate_hz)
    skate_raw = skate_cm(clip.points_fk(), clip.frame_rate_hz)
    seam = seam_report(cycle, clip.motion.angles_rad, clip.motion.dof_names)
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
