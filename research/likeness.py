"""How much a simulated runner's gait cycle looks like the CMU clips' (issue targets in
docs/runners.md): the eight curves (hip and knee flexion, shoulder y, elbow, left and right)
correlated at zero lag with the clips' mean cycle, their per-cycle range and mean against the
clips', shoulder x and z ranges, the knee's extension at push-off and the thigh's retraction
before touchdown. Runner and clips go through the same kinematic touchdown rule
(`simulation.mocap.cycles`), on foot points from their own bodies.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass

import mujoco
import numpy as np

from simulation.core.dofs import DOF_NAMES, SIDES
from simulation.mocap.cycles import (
    PHASE_POINTS,
    cycle_curves,
    knee_at_toe_off_rad,
    record_cycle_u,
    thigh_retraction_rad,
    zero_lag_correlation,
)
from simulation.runner.reference import REFERENCE_JOINTS, REFERENCE_TOML, load_reference

CURVES: tuple[str, ...] = tuple(
    f"{j}_{s}_y" for j in ("hip", "knee", "shoulder", "elbow") for s in SIDES
)
ABDUCTION_ROTATION: tuple[str, ...] = tuple(f"shoulder_{s}_{a}" for a in "xz" for s in SIDES)

# The targets (docs/runners.md).
CORRELATION_MIN = 0.85
RANGE_RATIO = (0.8, 1.25)
MEAN_OFFSET_MAX_DEG = 8.0
SHOULDER_XZ_RANGE_MIN = 0.6
KNEE_TOE_OFF_MAX_DEG = 12.0
RETRACTION_MIN_DEG = 8.0


@dataclass(frozen=True)
class ClipBand:
    """The clips' mean cycle and mean per-cycle range per reference joint."""
    mean_rad: dict[str, np.ndarray]
    sd_rad: dict[str, np.ndarray]
    range_rad: dict[str, float]


def clip_band() -> ClipBand:
    """From `simulation/params/clip_cycle.toml` (research.clip_reference writes it)."""
    raw = tomllib.loads(REFERENCE_TOML.read_text())["joints"]
    load_reference()  # validates the file
    return ClipBand(
        mean_rad={j: np.array(raw[j]["mean_rad"]) for j in REFERENCE_JOINTS},
        sd_rad={j: np.array(raw[j]["sd_rad"]) for j in REFERENCE_JOINTS},
        range_rad={j: float(raw[j]["range_rad"]) for j in REFERENCE_JOINTS},
    )


def foot_points_m(model: mujoco.MjModel, qpos: np.ndarray) -> dict[str, np.ndarray]:
    """The runner's heel (ankle joint) and ball points per frame, named as the clips' (`ankle_l`,
    `toe_l`): the foot body's origin and the midpoint of its two ball spheres."""
    data = mujoco.MjData(model)
    body = {s: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"foot_{s}") for s in SIDES}
    balls = {s: [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"foot_{s}_ball_{e}")
                 for e in ("in", "out")] for s in SIDES}  # fmt: skip
    out = {f"{p}_{s}": np.empty((len(qpos), 3)) for p in ("ankle", "toe") for s in SIDES}
    for k, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        for s in SIDES:
            out[f"ankle_{s}"][k] = data.xpos[body[s]]
            out[f"toe_{s}"][k] = data.geom_xpos[balls[s]].mean(axis=0)
    return out


@dataclass(frozen=True)
class Likeness:
    """One record's figures against the clips (angles in degrees, ratios plain)."""
    correlation: dict[str, float]
    range_ratio: dict[str, float]
    mean_offset_deg: dict[str, float]
    xz_range_ratio: dict[str, float]
    knee_toe_off_deg: float
    retraction_deg: float
    cycles: int
    mean_cycle_rad: dict[str, np.ndarray]
    range_rad: dict[str, float]  # per-cycle range of every reference joint

    def failures(self) -> list[str]:
        out = []
        for j in CURVES:
            if not self.correlation[j] >= CORRELATION_MIN:
                out.append(f"{j} correlation {self.correlation[j]:.2f} < {CORRELATION_MIN}")
            lo, hi = RANGE_RATIO
            if not lo <= self.range_ratio[j] <= hi:
                out.append(f"{j} range ratio {self.range_ratio[j]:.2f} outside {lo}-{hi}")
            if not abs(self.mean_offset_deg[j]) <= MEAN_OFFSET_MAX_DEG:
                out.append(f"{j} mean off by {self.mean_offset_deg[j]:+.1f} deg")
        for j in ABDUCTION_ROTATION:
            if not self.xz_range_ratio[j] >= SHOULDER_XZ_RANGE_MIN:
                out.append(f"{j} range ratio {self.xz_range_ratio[j]:.2f} < "
                           f"{SHOULDER_XZ_RANGE_MIN}")  # fmt: skip
        if not self.knee_toe_off_deg <= KNEE_TOE_OFF_MAX_DEG:
            out.append(f"knee at toe-off {self.knee_toe_off_deg:.1f} deg > {KNEE_TOE_OFF_MAX_DEG}")
        if not self.retraction_deg >= RETRACTION_MIN_DEG:
            out.append(f"thigh retraction {self.retraction_deg:.1f} deg < {RETRACTION_MIN_DEG}")
        return out


def likeness(model: mujoco.MjModel, qpos: np.ndarray, rate_hz: float,
             band: ClipBand | None = None) -> Likeness:  # fmt: skip
    """Figures of a runner's frames `qpos` (T, nq) at `rate_hz` (its joints named as DOF_NAMES)."""
    band = clip_band() if band is None else band
    adr = {n: int(model.jnt_qposadr[model.joint(n).id]) for n in DOF_NAMES}
    points = foot_points_m(model, qpos)
    u = record_cycle_u(points, rate_hz)
    joints = REFERENCE_JOINTS
    angles = qpos[:, [adr[j] for j in joints]]
    curves = cycle_curves(angles, u, joints, PHASE_POINTS)
    mean = {j: curves.mean_rad[:, k] for k, j in enumerate(joints)}
    rng = {j: float(curves.range_rad[k]) for k, j in enumerate(joints)}
    knee = {s: qpos[:, adr[f"knee_{s}_y"]] for s in SIDES}
    hip = {s: qpos[:, adr[f"hip_{s}_y"]] for s in SIDES}
    toe_off = knee_at_toe_off_rad(points, rate_hz, knee)
    retraction = thigh_retraction_rad(points, rate_hz, hip)
    return Likeness(
        correlation={j: zero_lag_correlation(mean[j], band.mean_rad[j]) for j in CURVES},
        range_ratio={j: rng[j] / band.range_rad[j] for j in CURVES},
        mean_offset_deg={j: math.degrees(float(mean[j].mean() - band.mean_rad[j].mean()))
                         for j in CURVES},  # fmt: skip
        xz_range_ratio={j: rng[j] / band.range_rad[j] for j in ABDUCTION_ROTATION},
        knee_toe_off_deg=math.degrees(float(np.mean(toe_off))) if toe_off.size else math.nan,
        retraction_deg=math.degrees(float(np.mean(retraction))) if retraction.size else math.nan,
        cycles=curves.windows,
        mean_cycle_rad=mean,
        range_rad=rng,
    )


def likeness_cost(fig: Likeness) -> float:
    """A tuning term: 0 when every target holds, growing with each miss (unit per 0.1 of
    correlation, per 0.1 of range ratio, per 4 degrees of mean or toe-off or retraction)."""
    cost = 0.0
    lo, hi = RANGE_RATIO
    for j in CURVES:
        cost += max(0.0, CORRELATION_MIN + 0.03 - fig.correlation[j]) / 0.1
        r = fig.range_ratio[j]
        cost += (max(0.0, lo + 0.05 - r) + max(0.0, r - (hi - 0.05))) / 0.1
        cost += max(0.0, abs(fig.mean_offset_deg[j]) - (MEAN_OFFSET_MAX_DEG - 2.0)) / 4.0
    for j in ABDUCTION_ROTATION:
        cost += max(0.0, SHOULDER_XZ_RANGE_MIN + 0.1 - fig.xz_range_ratio[j]) / 0.1
    toe_off = fig.knee_toe_off_deg if math.isfinite(fig.knee_toe_off_deg) else 90.0
    cost += max(0.0, toe_off - (KNEE_TOE_OFF_MAX_DEG - 2.0)) / 4.0
    retr = fig.retraction_deg if math.isfinite(fig.retraction_deg) else 0.0
    cost += max(0.0, RETRACTION_MIN_DEG + 2.0 - retr) / 4.0
    return cost / 8.0


def trajectory_likeness(tr, fps: float = 30.0, band: ClipBand | None = None) -> Likeness:
    """`likeness` of a simulated Trajectory's recorded frames at `fps` (30: the set's video rate;
    1 / timestep: the physics rate)."""
    step = max(1, round(1.0 / (fps * tr.timestep_s)))
    rec = np.flatnonzero(tr.times_s >= -0.5 * tr.timestep_s)[::step]
    return likeness(tr.model(), tr.qpos[rec], 1.0 / (step * tr.timestep_s), band)
