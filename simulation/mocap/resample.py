"""A clip as continuous curves of time, so that what is computed from it does not depend on the rate
it was recorded at.

Pure numpy/scipy. Times are the clip file's own time axis: frame k of the file is at k / rate,
counting the calibration frames the conversion dropped, so two copies of one recording at
different rates (every second frame of it, say) share one time axis. Joint angles and the root
position are cubic splines through the recorded frames; the root orientation is a cubic spline of
its quaternion (signs made continuous first) normalised after evaluation, which at these rates
stays within a hair of the slerp path.

Everything the looping measures is sampled from these curves on one canonical grid
(CANONICAL_RATE_HZ, whole multiples of 1 / CANONICAL_RATE_HZ on the file's time axis), whatever the
clip's own rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.signal import butter, sosfiltfilt

from simulation.core.motion import Motion
from simulation.mocap.contacts import LoopError

if TYPE_CHECKING:
    from simulation.mocap.clips import Clip

# The rate every cycle computation samples a clip at (Hz): twice the CMU clips' 120 Hz, so that
# nothing a 120 Hz recording holds is lost between samples.
CANONICAL_RATE_HZ = 240.0
# What a loop holds of a recording: its motion below this frequency (Hz). A 30 Hz copy of a clip
# still resolves it (its Nyquist frequency is 15 Hz), so every copy from 30 Hz up gives the same
# loop; it is also the usual cut-off for running kinematics from markers (the touchdown impact,
# shorter than one 30 fps video frame, is what it removes: up to 0.13 rad at the ankle).
LOOP_LOWPASS_HZ = 10.0


def _continuous_quaternions(quat_wxyz: np.ndarray) -> np.ndarray:
    """q and -q are one rotation: flip signs so that neighbouring quaternions agree."""
    out = np.array(quat_wxyz, dtype=float, copy=True)
    for k in range(1, out.shape[0]):
        if float(np.dot(out[k], out[k - 1])) < 0.0:
            out[k] = -out[k]
    return out


@dataclass(frozen=True)
class ClipCurves:
    """A clip's motion as functions of time on the file's own time axis (see the module
    docstring)."""

    dof_names: tuple[str, ...]
    frame_times_s: np.ndarray  # (T,) the recorded frames' times on the file's axis
    angles: CubicSpline  # (n,) rad
    root_pos: CubicSpline  # (3,) m
    root_quat: CubicSpline  # (4,) unnormalised
    cycle_u: np.ndarray  # (T,) the clip's cycle coordinate at its frames

    @property
    def start_s(self) -> float:
        return float(self.frame_times_s[0])

    @property
    def end_s(self) -> float:
        return float(self.frame_times_s[-1])

    def grid_s(self, rate_hz: float = CANONICAL_RATE_HZ) -> np.ndarray:
        """The times k / rate_hz (k whole) inside the recorded span."""
        return _grid(self.start_s, self.end_s, rate_hz)

    def motion_at(self, times_s: np.ndarray, meta: dict | None = None) -> Motion:
        """The motion sampled at `times_s` (inside the recorded span); `cycle_u` interpolated
        linearly between the recorded frames."""
        t = np.asarray(times_s, dtype=float)
        if t.size and (t[0] < self.start_s - 1e-9 or t[-1] > self.end_s + 1e-9):
            raise LoopError(
                f"times {t[0]:.4f} to {t[-1]:.4f} s fall outside the clip's recorded span "
                f"{self.start_s:.4f} to {self.end_s:.4f} s")
        quat = self.root_quat(t)
        quat /= np.linalg.norm(quat, axis=1, keepdims=True)
        return Motion(
            times_s=t,
            dof_names=self.dof_names,
            angles_rad=self.angles(t),
            root_pos_m=self.root_pos(t),
            root_quat_wxyz=quat,
            cycle_u=np.interp(t, self.frame_times_s, self.cycle_u),
            meta=dict(meta or {}),
        )


def clip_curves(clip: Clip, lowpass_hz: float | None = None) -> ClipCurves:
    """The clip's curves; its frame k (after the dropped calibration frames) is at
    (k + dropped) / rate on the file's time axis. With `lowpass_hz`, the curves are the recorded
    ones sampled on the canonical grid and low-passed there (4th-order Butterworth, forward and
    back, so without lag), and their span is that grid's."""
    motion = clip.motion
    if motion.n_frames < 4:
        raise LoopError(f"clip {clip.name}: {motion.n_frames} frames are too few to loop")
    times = (np.arange(motion.n_frames) + clip.dropped_leading_frames) / clip.frame_rate_hz
    recorded = [CubicSpline(times, values, axis=0) for values in (
        motion.angles_rad, motion.root_pos_m, _continuous_quaternions(motion.root_quat_wxyz))]
    grid = _grid(times[0], times[-1], CANONICAL_RATE_HZ)
    if lowpass_hz is None:
        curves, knots = recorded, times
    else:
        sos = butter(4, lowpass_hz, fs=CANONICAL_RATE_HZ, output="sos")
        curves = [CubicSpline(grid, sosfiltfilt(sos, c(grid), axis=0), axis=0) for c in recorded]
        knots = grid
    return ClipCurves(
        dof_names=tuple(motion.dof_names),
        frame_times_s=knots,
        angles=curves[0],
        root_pos=curves[1],
        root_quat=curves[2],
        cycle_u=np.interp(knots, times, np.asarray(motion.cycle_u, dtype=float)),
    )


def _grid(start_s: float, end_s: float, rate_hz: float) -> np.ndarray:
    first = math.ceil(start_s * rate_hz - 1e-9)
    last = math.floor(end_s * rate_hz + 1e-9)
    return np.arange(first, last + 1) / rate_hz
