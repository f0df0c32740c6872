"""Gait metrics of a simulated run: contacts, steps, flight, duty factor, speed, drift, arm-leg
correlation and ground force. Pure numpy on a Trajectory's arrays."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy.signal import butter, sosfiltfilt

from simulation.core.dofs import DOF_NAMES

G_M_S2 = 9.81


@dataclass(frozen=True)
class Stance:
    side: str  # "l" or "r"
    start_s: float
    end_s: float
    peak_force_bw: float


@dataclass(frozen=True)
class GaitSummary:
    duration_s: float
    mean_speed_m_s: float
    step_frequency_hz: float
    flight_fraction: float
    duty_factor: float
    stance_time_s: float
    min_flight_s: float
    frac_steps_with_flight: float
    frac_alternating: float
    median_peak_force_bw: float
    mean_tilt_rad: float
    heading_drift_rad_per_10s: float
    lateral_drift_m_per_10s: float
    n_steps: int

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def stances(times_s: np.ndarray, contact: np.ndarray, force_bw: np.ndarray) -> list[Stance]:
    """Contact intervals per foot (contact (N, 2) bool, left then right), in time order."""
    out: list[Stance] = []
    for col, side in enumerate(("l", "r")):
        c = contact[:, col].astype(np.int8)
        edges = np.diff(np.concatenate([[0], c, [0]]))
        starts = np.flatnonzero(edges == 1)
        ends = np.flatnonzero(edges == -1)
        for a, b in zip(starts, ends, strict=True):
            if a == 0 or b >= len(times_s):
                continue  # a stance cut by the record's edges
            out.append(Stance(side, float(times_s[a]), float(times_s[b - 1]),
                              float(force_bw[a:b].max())))  # fmt: skip
    return sorted(out, key=lambda s: s.start_s)


def lowpass_force_bw(force_n: np.ndarray, mass_kg: float, dt_s: float, cutoff_hz: float = 50.0):
    """Summed vertical ground force in body weights, low-passed (zero-phase, 2nd-order)."""
    total = force_n.sum(axis=1) / (mass_kg * G_M_S2)
    if total.shape[0] < 20:
        return total
    sos = butter(2, cutoff_hz, fs=1.0 / dt_s, output="sos")
    return sosfiltfilt(sos, total)


def _yaw(quat_wxyz: np.ndarray) -> np.ndarray:
    w, x, y, z = quat_wxyz.T
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _tilt(quat_wxyz: np.ndarray) -> np.ndarray:
    w, x, y, z = quat_wxyz.T
    return np.arccos(np.clip(1 - 2 * (x * x + y * y), -1.0, 1.0))


def gait_summary(traj, mass_kg: float, skip_s: float = 1.0) -> GaitSummary:
    """Metrics over the part of the run after `skip_s` seconds of the recorded (t >= 0) record,
    or of the whole record when the run used no warm-up."""
    t = traj.times_s
    sel = t >= (t[0] if t[0] >= 0 else 0.0) + skip_s
    if sel.sum() < 10:
        sel = np.ones_like(t, dtype=bool)
    t = t[sel]
    dt = traj.timestep_s
    contact = traj.contacts()[sel]
    force = lowpass_force_bw(traj.foot_force_n, mass_kg, dt)[sel]
    quat = traj.qpos[sel, 3:7]
    pos = traj.qpos[sel, 0:3]
    dur = float(t[-1] - t[0]) if t.size > 1 else 0.0
    st = stances(t, contact, force)
    n = len(st)
    if dur <= 0:
        return GaitSummary(0.0, 0.0, 0.0, 0.0, 1.0, math.nan, 0.0, 0.0, 0.0, math.nan,
                           float(_tilt(quat).mean()), 0.0, 0.0, 0)  # fmt: skip
    speed = float(np.hypot(*(pos[-1, :2] - pos[0, :2])) / dur)
    none = ~contact.any(axis=1)
    flight_fraction = float(none.mean())
    duty = float(contact.mean(axis=0).mean())
    stance_time = float(np.median([s.end_s - s.start_s + dt for s in st])) if n else math.nan
    flights, alternating = [], []
    for a, b in zip(st[:-1], st[1:], strict=False):
        flights.append(b.start_s - a.end_s - dt)
        alternating.append(a.side != b.side)
    min_flight = float(min(flights)) if flights else 0.0
    frac_flight = float(np.mean(np.array(flights) >= 0.030)) if flights else 0.0
    frac_alt = float(np.mean(alternating)) if alternating else 0.0
    yaw = np.unwrap(_yaw(quat))
    per10 = 10.0 / dur
    return GaitSummary(
        duration_s=dur,
        mean_speed_m_s=speed,
        step_frequency_hz=n / dur,
        flight_fraction=flight_fraction,
        duty_factor=duty,
        stance_time_s=stance_time,
        min_flight_s=min_flight,
        frac_steps_with_flight=frac_flight,
        frac_alternating=frac_alt,
        median_peak_force_bw=float(np.median([s.peak_force_bw for s in st])) if n else math.nan,
        mean_tilt_rad=float(_tilt(traj.qpos[sel, 3:7]).mean()),
        heading_drift_rad_per_10s=float(abs(yaw[-1] - yaw[0]) * per10),
        lateral_drift_m_per_10s=float(abs(pos[-1, 1] - pos[0, 1]) * per10),
        n_steps=n,
    )


HEADING_SPAN_S = 1.0


def travel_heading_rad(times_s: np.ndarray, pos_m: np.ndarray, start_s: float) -> float:
    """Direction of running: of the pelvis's horizontal displacement over HEADING_SPAN_S from
    start_s (about three steps, so the pelvis's yaw and sway within a stride cancel out)."""
    i, j = np.searchsorted(times_s, [start_s, start_s + HEADING_SPAN_S])
    j = min(j, len(times_s) - 1)
    d = pos_m[j, :2] - pos_m[i, :2]
    return float(math.atan2(d[1], d[0]))


def windowed_drift(traj, window_s: float = 10.0, start_s: float = 0.0) -> tuple[float, float]:
    """Worst heading change (rad) and lateral displacement (m) over consecutive windows. The
    heading is the direction of travel at the window's start and at its end (each over
    HEADING_SPAN_S); the lateral displacement is the pelvis's, across the initial heading."""
    t = traj.times_s
    pos = traj.qpos[:, 0:3]
    worst_h = worst_y = 0.0
    a = start_s
    while a + window_s <= t[-1] + 1e-9:
        h0 = travel_heading_rad(t, pos, a)
        h1 = travel_heading_rad(t, pos, a + window_s - HEADING_SPAN_S)
        worst_h = max(worst_h, abs(math.remainder(h1 - h0, 2 * math.pi)))
        i, j = np.searchsorted(t, [a, a + window_s - 1e-9])
        j = min(j, len(t) - 1)
        worst_y = max(worst_y, abs(pos[j, 1] - pos[i, 1]))
        a += window_s
    return float(worst_h), float(worst_y)


def arm_leg_correlation(angles_rad: np.ndarray, side: str) -> float:
    """Pearson correlation of shoulder_<side>_y with hip_<side>_y (opposition: negative)."""
    sh = angles_rad[:, DOF_NAMES.index(f"shoulder_{side}_y")]
    hp = angles_rad[:, DOF_NAMES.index(f"hip_{side}_y")]
    return float(np.corrcoef(sh, hp)[0, 1])


def per_cycle_p2p(angles: np.ndarray, cycle_u: np.ndarray) -> float:
    """Mean over complete gait cycles of the per-cycle peak-to-peak of one angle series (rad)."""
    idx = np.floor(cycle_u).astype(int)
    values = []
    for k in np.unique(idx)[1:-1]:
        seg = angles[idx == k]
        if seg.size > 2:
            values.append(seg.max() - seg.min())
    return float(np.mean(values)) if values else math.nan
