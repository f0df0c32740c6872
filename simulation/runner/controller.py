"""Closed-loop running controller in the spirit of Hodgins et al. (1995) and SIMBICON (Yin 2007).

Every joint is a PD servo inside MuJoCo (paper Eq. 3, `general` actuators at the physics rate:
torque = kp (theta_d - theta) - kd theta_dot, so the desired velocity is zero). This module runs at
the control rate and only sets the servos' desired angles and gains, except for the stance hip,
which is switched to torque mode to hold the pelvis attitude (SIMBICON's stance-hip rule in 3D).

States per leg: SWING (in the air, the next leg to land is placed), LOADING (touch-down until the
pelvis stops descending), THRUST (knee and ankle extend to a take-off vertical speed that is adapted
after every take-off). A foot that leaves the ground after thrust returns to SWING.

- Foot placement (Raibert): the landing leg's world angle puts the foot at
  x_f = v T_st / 2 + k_v (v - v_d) ahead of the hip, T_st the measured stance time; laterally
  y_f = v_y T_st / 2 + k_y v_y.
- The swing and flight hip servo works partly in the pelvis frame: its reference is
  w * measured pelvis pitch/roll + (1 - w) * desired lean (the feasibility study's finding).
- Arms swing along a phase-indexed trajectory in opposition to the legs, sinusoids blended with
  the CMU clips' mean cycle (`arm_reference`); `arm_targets_rad` is where the noise enters
  (sensor noise shifts the servo's reference, torque noise its torque).
- The knee targets can be blended with the clips' knee cycle (`knee_reference_*`), the state
  machine's rules keeping placement, loading and push.
- Gait phase `cycle_u`: integer part counts right-foot touch-downs, fractional part the elapsed
  fraction of the last measured cycle (capped below 1), 0 at right-foot touch-down.

Over 500 lines on purpose: `Controller.step` runs 300 times a simulated second and is written
out in one function (no per-call helpers, lookups filled once), since the simulation loop's speed
bounds every set, limit search and tuning run.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import mujoco
import numpy as np

from simulation.bodies.humanoid import DEFAULT_GAINS, geometry, joint_kind
from simulation.core.dofs import DOF_NAMES, SIDES
from simulation.runner.reference import ReferenceCycle, load_reference

SWING, LOADING, THRUST = 0, 1, 2
STATE_NAMES = {SWING: "swing", LOADING: "loading", THRUST: "thrust"}


@dataclass(frozen=True)
class ControllerParams:
    """Every tunable number of the controller (units in the names; `k_*` are gains)."""
    speed_m_s: float = 3.5
    control_every_steps: int = 3
    # Torso attitude through the stance hip: desired pelvis torque = kp e - kd w (world frame).
    lean_rad: float = 0.10
    torso_kp_pitch: float = 1200.0
    torso_kd_pitch: float = 150.0
    torso_kp_roll: float = 1200.0
    torso_kd_roll: float = 150.0
    torso_kp_yaw: float = 300.0
    torso_kd_yaw: float = 30.0
    waist_lean_rad: float = 0.05
    # Foot placement.
    k_v_s: float = 0.06
    # Integral speed control through placement: a placement offset (m) that grows by k_v_int
    # per metre of accumulated distance ahead of the commanded pace, limited to
    # k_v_int_limit_m. It removes the steady speed error a small k_v_s leaves, without
    # changing the push. 0: off.
    k_v_int: float = 0.0
    k_v_int_limit_m: float = 0.05
    k_y_s: float = 0.10
    stance_time_init_s: float = 0.18
    stance_time_ema: float = 0.5
    hip_frame_weight: float = 0.55
    step_width_rad: float = 0.02
    steer_k_rad_per_m: float = 0.05
    # Swing leg.
    swing_knee_tuck_rad: float = 1.7
    swing_tuck_time_s: float = 0.16
    # For this long after take-off the swing knee's target stays at the thrust knee's (people's
    # knee keeps extending for about 0.1 cycle after toe-off, then flexes to its peak at 0.65
    # cycle): a tuck that starts at once peaks 0.1 to 0.2 cycle early. 0: tuck at once.
    swing_knee_delay_s: float = 0.0
    # The landing leg's knee keeps its tuck this long after the other foot's touch-down (the
    # moment it becomes the landing leg), then extends for landing. People's knee keeps flexing
    # for about 0.14 cycle after the other foot lands (its peak at 0.64 cycle, the other foot
    # down at 0.50): extending at once peaks the knee that much early. 0: extend at once.
    swing_knee_hold_s: float = 0.0
    # The swing knee's rule target moves at most one radian per this many seconds (before any
    # blend with the clips' knee cycle), from the thrust knee's target at take-off: the tuck
    # and the landing extension become ramps (the clips' mean knee cycle flexes 107 degrees over
    # 0.32 cycle and extends 84 over 0.26; driven by steps, the male's swing knee flexes and
    # extends at up to 14 to 18 rad/s, each in under 0.1 cycle). 0: no limit (steps).
    swing_knee_s_per_rad: float = 0.0
    swing_knee_land_rad: float = 0.25
    swing_ankle_rad: float = 0.15
    # Blend of the ankle targets in swing and loading: 0 = the joint angle itself, 1 = the ankle
    # angle that gives the foot that pitch (toes up) in the world frame.
    ankle_world_weight: float = 0.0
    # 1: the landing leg's knee stays tucked until the final flight before its landing.
    tuck_until_final_flight: float = 0.0
    trail_hip_rad: float = -0.25
    # Back-swing: for `backswing_s` after take-off the trailing hip's target is
    # `backswing_hip_rad` (same frame as trail_hip_rad), with hip-flexion gains `backswing_kp`,
    # `backswing_kd` (kp 0: the swing hip's), so the thigh keeps extending past its take-off
    # angle as a person's does before it swings forward. 0 s: no back-swing.
    backswing_s: float = 0.0
    backswing_hip_rad: float = -0.3
    backswing_kp: float = 0.0
    backswing_kd: float = 0.0
    # The knee's gains during the back-swing (kp 0: the swing knee's). The tuck's knee torque
    # throws the thigh forward (its reaction on the thigh): at the full gain the thigh's take-off
    # extension speed reverses within 20 ms, so no back-swing happens however the hip is set.
    backswing_knee_kp: float = 0.0
    backswing_knee_kd: float = 0.0
    # The ankle's proportional gain during the back-swing (0: the swing ankle's): the swing
    # ankle's dorsiflexion at take-off whips the foot, and its reaction, through the knee,
    # reverses the thigh too.
    backswing_ankle_kp: float = 0.0
    # Leg retraction: the landing leg's hip swings this much past its placement angle while the
    # other foot is still on the ground, and comes back to it in the final flight (people's thigh
    # peaks in late swing and retracts before touch-down; it widens the hip's range).
    swing_hip_overshoot_rad: float = 0.0
    swing_hip_kp: float = 400.0
    swing_hip_kd: float = 30.0
    # Stance leg.
    load_knee_rad: float = 0.5
    load_knee_kp: float = 350.0
    load_knee_kd: float = 20.0
    load_ankle_rad: float = 0.0
    load_ankle_kp: float = 200.0
    thrust_knee_rad: float = 0.1
    thrust_knee_kp: float = 500.0
    thrust_ankle_rad: float = -0.45
    thrust_ankle_kp: float = 350.0
    thrust_hip_extension_rad_s: float = 0.0
    # The ankle's torque limit in thrust, as a fraction of the joint's own (its actuator's force
    # range is narrowed while the leg is in thrust). On the ball of the foot a saturated ankle
    # caps the ground force at limit / lever, and the stance time is then fixed by the take-off
    # speed (docs/runners.md); people push below their limit. 1: the joint's limit, unchanged.
    thrust_ankle_torque_frac: float = 1.0
    # The cap applies from this long after the start of a run (a runner accelerating from the
    # start pushes at full strength; a capped gait started from rest can sink in its first
    # steps). 0: from the start. It takes effect at the first change of leg state after it.
    thrust_ankle_cap_delay_s: float = 0.0
    takeoff_vz_m_s: float = 0.7
    thrust_adapt_rad_per_m_s: float = 0.2
    thrust_offset_limit_rad: float = 0.5
    loading_max_s: float = 0.12
    touch_threshold_n: float = 30.0
    # Arms (phase-indexed swing in opposition to the legs).
    shoulder_swing_amp_rad: float = 0.55
    shoulder_offset_rad: float = 0.05
    shoulder_abduction_rad: float = 0.15
    # Shoulder x swings in phase with shoulder y (people's arm abducts as it swings forward: the
    # CMU clips' shoulder x correlates +0.3 to +0.99 with shoulder y and moves 0.29 of its range;
    # the paper's runners 0.23 and 0.21, Table 1). 0: held at shoulder_abduction_rad.
    shoulder_abduction_swing_amp_rad: float = 0.0
    shoulder_rotation_rad: float = 0.0
    elbow_rad: float = 1.45
    elbow_swing_amp_rad: float = 0.15
    arm_phase_rad: float = 0.0
    # The arms' reference: the CMU clips' mean cycle (`simulation.runner.reference`, per side,
    # shoulder z, x, y and elbow), desired angle = the curve's mean + gain (curve(u +
    # arm_lead_cycles) - mean) + offset, the lead making up for the servos' lag. `arm_reference`
    # blends it with the sinusoids above (and shoulder z's constant): 0 the sinusoids only, 1
    # the clips' cycle only.
    arm_reference: float = 0.0
    arm_lead_cycles: float = 0.0
    arm_ref_gain_shoulder_x: float = 1.0
    arm_ref_gain_shoulder_y: float = 1.0
    arm_ref_gain_shoulder_z: float = 1.0
    arm_ref_gain_elbow: float = 1.0
    arm_ref_offset_shoulder_y_rad: float = 0.0
    arm_ref_offset_elbow_rad: float = 0.0
    # The knee's reference: the clips' mean knee cycle per side, desired angle = its mean +
    # knee_ref_gain (curve(u + knee_lead_cycles) - mean) + knee_ref_offset_rad, blended into the
    # state machine's knee target with weight knee_reference_swing in swing and
    # knee_reference_stance in loading and thrust (the state machine keeps placement, loading
    # and push; the clips give the curve's timing). 0: the state machine's targets only.
    knee_reference_swing: float = 0.0
    knee_reference_stance: float = 0.0
    knee_lead_cycles: float = 0.0
    knee_ref_gain: float = 1.0
    knee_ref_offset_rad: float = 0.0

    @classmethod
    def from_dict(cls, values: dict[str, float]) -> ControllerParams:
        known = {f.name: f.type for f in fields(cls)}
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise ValueError(f"unknown controller parameter(s): {', '.join(unknown)}")
        base = asdict(cls())
        base.update(values)
        base["control_every_steps"] = int(base["control_every_steps"])
        return cls(**base)

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def arm_targets_rad(p: ControllerParams, cycle_u: float) -> dict[str, float]:
    """The arms' nominal desired angles at gait phase u (rad): where the noise is added.

    At u = 0 (right touch-down) the right thigh is forward, so the right arm is back (opposition).
    """
    c = math.cos(2.0 * math.pi * cycle_u + p.arm_phase_rad)
    out: dict[str, float] = {}
    for (z, x, y, elbow, wx, wy), sign in _ARM_NAMES:
        out[z] = p.shoulder_rotation_rad
        out[x] = p.shoulder_abduction_rad + sign * p.shoulder_abduction_swing_amp_rad * c
        out[y] = p.shoulder_offset_rad + sign * p.shoulder_swing_amp_rad * c
        out[elbow] = p.elbow_rad + sign * p.elbow_swing_amp_rad * c
        out[wx] = 0.0
        out[wy] = 0.0
    w = p.arm_reference
    if w > 0.0:
        ref = load_reference()
        for name, _ in _arm_reference_terms(p):
            target = ref_value(ref, name, cycle_u + p.arm_lead_cycles, p)
            out[name] = (1.0 - w) * out[name] + w * target
    return out


_ARM_NAMES = tuple(
    (
        (f"shoulder_{side}_z", f"shoulder_{side}_x", f"shoulder_{side}_y", f"elbow_{side}_y",
         f"wrist_{side}_x", f"wrist_{side}_y"),
        sign,
    )
    for side, sign in (("r", -1.0), ("l", 1.0))
)  # fmt: skip


def _arm_reference_terms(p: ControllerParams) -> list[tuple[str, tuple[float, float]]]:
    """(DOF, (gain, offset_rad)) of every arm DOF the reference mode drives."""
    out = []
    for side in SIDES:
        out += [
            (f"shoulder_{side}_z", (p.arm_ref_gain_shoulder_z, 0.0)),
            (f"shoulder_{side}_x", (p.arm_ref_gain_shoulder_x, 0.0)),
            (f"shoulder_{side}_y", (p.arm_ref_gain_shoulder_y, p.arm_ref_offset_shoulder_y_rad)),
            (f"elbow_{side}_y", (p.arm_ref_gain_elbow, p.arm_ref_offset_elbow_rad)),
        ]
    return out


def ref_value(ref: ReferenceCycle, dof: str, phase: float, p: ControllerParams) -> float:
    """A reference-mode arm target: the curve's mean + gain (curve(phase) - mean) + offset."""
    gain, offset = dict(_arm_reference_terms(p))[dof]
    mean = ref.mean(dof)
    return mean + gain * (ref.value(dof, phase) - mean) + offset


_NO_BACKSWING = {"l": False, "r": False}


def _clip(x: float, lo: float, hi: float) -> float:
    """Scalar clip without numpy's per-call overhead (called many times per control step)."""
    return float(lo if x < lo else (hi if x > hi else x))


def _rows(ids: list[int]) -> slice | np.ndarray:
    """A slice over consecutive ids (a cheap numpy view), else an index array."""
    if all(b == a + 1 for a, b in zip(ids, ids[1:], strict=False)):
        return slice(ids[0], ids[-1] + 1)
    return np.asarray(ids)


class Controller:
    """The state machine; `step(model, data)` runs once per control period and writes ctrl."""

    def __init__(self, runner: str, model: mujoco.MjModel, params: ControllerParams) -> None:
        self.p = params
        self.runner = runner
        geo = geometry(runner)
        self.leg_length_m = geo.thigh_m + geo.shank_m
        self.dt_s = model.opt.timestep * params.control_every_steps
        self.act = {name: model.actuator(name).id for name in DOF_NAMES}
        self.qadr = {name: int(model.jnt_qposadr[model.joint(name).id]) for name in DOF_NAMES}
        self.jid = {name: model.joint(name).id for name in DOF_NAMES}
        self.pelvis = model.body("pelvis").id
        self.foot = {side: model.body(f"foot_{side}").id for side in SIDES}
        self.touch_adr = {
            side: int(model.sensor_adr[model.sensor(f"touch_{side}").id]) for side in SIDES
        }
        self._touch_rows = _rows([self.touch_adr["l"], self.touch_adr["r"]])
        self.kp0 = np.zeros(model.nu)
        self.kd0 = np.zeros(model.nu)
        for name in DOF_NAMES:
            kp, kd = DEFAULT_GAINS[joint_kind(name)]
            self.kp0[self.act[name]] = kp
            self.kd0[self.act[name]] = kd
        self.hip_acts = {s: [self.act[f"hip_{s}_{a}"] for a in "zxy"] for s in SIDES}
        # Per side: the leg's actuator ids (hip z, x, y, knee, ankle y), looked up once (the
        # control step runs 150 to 300 times a second).
        self.leg_acts = {
            s: tuple(self.act[n] for n in (f"hip_{s}_z", f"hip_{s}_x", f"hip_{s}_y",
                                           f"knee_{s}_y", f"ankle_{s}_y"))
            for s in SIDES
        }  # fmt: skip
        self.hip_jids = {s: [self.jid[f"hip_{s}_{a}"] for a in "zxy"] for s in SIDES}
        self.ankle_limit_nm = {
            s: float(model.actuator_forcerange[self.act[f"ankle_{s}_y"], 1]) for s in SIDES
        }
        self.ankle_qadr = {s: self.qadr[f"ankle_{s}_y"] for s in SIDES}
        # The hip hinges' rows of xaxis and actuator_force, as slices where the three hinges are
        # adjacent (a slice view costs a fraction of fancy indexing; the control step reads them
        # every period of a stance).
        self.hip_jid_rows = {s: _rows(self.hip_jids[s]) for s in SIDES}
        self.hip_act_rows = {s: _rows(self.hip_acts[s]) for s in SIDES}
        # The ctrl vector as a plain list in actuator order, written to data.ctrl once per
        # period. Entries the state machine never changes are filled here once.
        self._ctrl = [0.0] * model.nu
        for name, value in self._constant_targets_rad().items():
            self._ctrl[self.act[name]] = value
        self._arm_acts = tuple(
            (self.act[x], self.act[y], self.act[elbow],
             sign * params.shoulder_abduction_swing_amp_rad, sign * params.shoulder_swing_amp_rad,
             sign * params.elbow_swing_amp_rad)
            for (_z, x, y, elbow, _wx, _wy), sign in _ARM_NAMES
        )  # fmt: skip
        # Reference mode: per arm DOF (actuator, its own constant target or None, curve, mean,
        # gain, offset).
        self._arm_refs: tuple[tuple[int, float | None, tuple[float, ...], float, float, float],
                              ...] = ()  # fmt: skip
        if params.arm_reference > 0.0:
            ref = load_reference()
            # Shoulder z has no sinusoid: its own target is the constant rotation.
            self._arm_refs = tuple(
                (self.act[dof], params.shoulder_rotation_rad if dof.endswith("_z") else None,
                 ref.curves_rad[dof], ref.mean(dof), gain, offset)
                for dof, (gain, offset) in _arm_reference_terms(params)
            )  # fmt: skip
        # Knee reference mode: per side (curve, mean), empty when both weights are 0.
        self._knee_refs: dict[str, tuple[tuple[float, ...], float]] = {}
        if params.knee_reference_swing > 0.0 or params.knee_reference_stance > 0.0:
            ref = load_reference()
            self._knee_refs = {
                s: (ref.curves_rad[f"knee_{s}_y"], ref.mean(f"knee_{s}_y")) for s in SIDES
            }
        self._lean_cos_sin = (math.cos(params.lean_rad), math.sin(params.lean_rad))
        self.reset()

    def _constant_targets_rad(self) -> dict[str, float]:
        """The desired angles that do not change during a run (waist, neck, shoulder z, wrists,
        ankle x): the same values as arm_targets_rad and the state machine give them."""
        p = self.p
        out = {
            k: v for k, v in arm_targets_rad(p, 0.0).items()
            if k.startswith("wrist_")
            or (k.startswith("shoulder_") and k.endswith("_z") and p.arm_reference <= 0.0)
        }  # fmt: skip
        out.update(waist_z=0.0, waist_x=0.0, waist_y=p.waist_lean_rad, neck_x=0.0,
                   neck_y=-(p.lean_rad + p.waist_lean_rad), ankle_l_x=0.0, ankle_r_x=0.0)
        return out

    def reset(self) -> None:
        self.state = {"l": SWING, "r": SWING}
        self.state_time_s = {"l": 0.0, "r": 0.0}
        self.touchdown_at_s = {"l": -1.0, "r": -1.0}
        # When each leg last became the landing leg (the other foot's touch-down).
        self.landing_from_s = {"l": -math.inf, "r": -math.inf}
        # Each knee's rule target at the last control step (swing_knee_s_per_rad's ramp).
        self.knee_rule_rad: dict[str, float | None] = {"l": None, "r": None}
        self.takeoff_at_s = {"l": -1.0, "r": -1.0}
        self.min_vz_in_stance = {"l": 0.0, "r": 0.0}
        self.next_leg = "r"  # the first landing is the right foot: phase 0
        self.stance_time_s = self.p.stance_time_init_s
        self.thrust_offset_rad = 0.0
        self.cycle_count = -1
        self.last_right_td_s = 0.0
        self.cycle_s = 2.0 / 2.9
        self.cycle_u = 0.0
        self.heading_rad = 0.0
        self.placement_int_m = 0.0
        self.time_s = 0.0
        self.torque_mode = {"l": False, "r": False}
        # The leg states whose servo gains the model holds (None: not written yet).
        self._gains_key: tuple[int, int, bool, bool] | None = None
        self.touchdowns: list[tuple[float, str]] = []
        self.started = False
        self.start_s = 0.0

    # -- sensing ---------------------------------------------------------------------------
    def _update_phase(self, t_s: float) -> None:
        if self.cycle_count < 0:
            # Before the first right touch-down the phase is not yet defined: hold it at 0 so
            # that cycle_u never decreases.
            self.cycle_u = 0.0
            return
        frac = min((t_s - self.last_right_td_s) / self.cycle_s, 0.999)
        self.cycle_u = self.cycle_count + frac

    def _on_touchdown(self, side: str, t_s: float) -> None:
        self.state[side] = LOADING
        self.state_time_s[side] = 0.0
        self.touchdown_at_s[side] = t_s
        self.min_vz_in_stance[side] = 0.0
        self.touchdowns.append((t_s, side))
        self.next_leg = "l" if side == "r" else "r"
        self.landing_from_s[self.next_leg] = t_s
        if side == "r":
            if self.cycle_count >= 0:
                measured = t_s - self.last_right_td_s
                if 0.3 < measured < 1.5:
                    self.cycle_s = 0.5 * self.cycle_s + 0.5 * measured
            self.cycle_count += 1
            self.last_right_td_s = t_s

    def _on_takeoff(self, side: str, t_s: float, vz_m_s: float) -> None:
        stance = t_s - self.touchdown_at_s[side]
        if 0.04 < stance < 0.6:
            a = self.p.stance_time_ema
            self.stance_time_s = (1 - a) * self.stance_time_s + a * stance
        err = self.p.takeoff_vz_m_s - vz_m_s
        lim = self.p.thrust_offset_limit_rad
        step = self.p.thrust_adapt_rad_per_m_s * err
        self.thrust_offset_rad = _clip(self.thrust_offset_rad + step, -lim, lim)
        self.state[side] = SWING
        self.state_time_s[side] = 0.0
        self.takeoff_at_s[side] = t_s

    # -- control ---------------------------------------------------------------------------
    def step(self, model: mujoco.MjModel, data: mujoco.MjData, t_s: float) -> None:
        """Update the state machine from the sensed state and write ctrl and servo gains."""
        p = self.p
        if not self.started:
            # The initial state is a flight just after the left foot's take-off; the right
            # foot's is long past. Only differences of times are used: a run that starts with a
            # warm-up starts at t < 0 and must be controlled the same way.
            self.started = True
            self.takeoff_at_s = {"l": t_s, "r": t_s - 1.0}
            self.start_s = t_s
            self.last_right_td_s = t_s
        self.time_s = t_s
        threshold = p.touch_threshold_n
        touch = data.sensordata[self._touch_rows].tolist()
        contact = {"l": touch[0] > threshold, "r": touch[1] > threshold}
        # Plain floats from here on: numpy's per-call overhead dominates 3-vector arithmetic.
        xm = data.xmat[self.pelvis].tolist()
        r_pelvis = (xm[0:3], xm[3:6], xm[6:9])
        qv = data.qvel[0:6].tolist()
        v_world = qv[0:3]
        wl0, wl1, wl2 = qv[3:6]  # free joint angular velocity, local frame
        # The leading 0 keeps the rounding of the sum this was first written as, so that
        # trajectories stay bit-identical.
        w_world = [
            0 + xm[0] * wl0 + xm[1] * wl1 + xm[2] * wl2,
            0 + xm[3] * wl0 + xm[4] * wl1 + xm[5] * wl2,
            0 + xm[6] * wl0 + xm[7] * wl1 + xm[8] * wl2,
        ]
        yaw = math.atan2(xm[3], xm[0])
        ch, sh = math.cos(self.heading_rad), math.sin(self.heading_rad)
        v_fwd = ch * v_world[0] + sh * v_world[1]
        v_lat = -sh * v_world[0] + ch * v_world[1]
        if p.k_v_int > 0.0:
            lim_int = p.k_v_int_limit_m
            self.placement_int_m = _clip(
                self.placement_int_m + p.k_v_int * (v_fwd - p.speed_m_s) * self.dt_s,
                -lim_int, lim_int,
            )
        qpos = data.qpos
        # Steer back toward the track y = 0 (lateral drift), bounded.
        self.heading_rad = _clip(-p.steer_k_rad_per_m * qpos[1], -0.15, 0.15)

        state = self.state
        state_time = self.state_time_s
        for side in SIDES:
            state_time[side] += self.dt_s
            st = state[side]
            if st == SWING:
                # Only the leg due to land, or any leg after its tuck, can touch down.
                airborne_long = t_s - self.takeoff_at_s[side] > 0.08
                if contact[side] and airborne_long:
                    self._on_touchdown(side, t_s)
            elif st == LOADING:
                self.min_vz_in_stance[side] = min(self.min_vz_in_stance[side], v_world[2])
                if not contact[side] and state_time[side] > 0.03:
                    self._on_takeoff(side, t_s, v_world[2])
                elif (
                    v_world[2] >= 0.0 and self.min_vz_in_stance[side] < -0.05
                ) or state_time[side] > p.loading_max_s:
                    state[side] = THRUST
                    state_time[side] = 0.0
            elif st == THRUST and not contact[side]:
                self._on_takeoff(side, t_s, v_world[2])
        self._update_phase(t_s)

        ctrl = self._ctrl
        # The arms' phase-indexed swing: arm_targets_rad's sinusoids, inlined.
        c_arm = math.cos(2.0 * math.pi * (self.cycle_u % 1.0) + p.arm_phase_rad)
        for shoulder_x, shoulder_y, elbow, x_amp, y_amp, elbow_amp in self._arm_acts:
            ctrl[shoulder_x] = p.shoulder_abduction_rad + x_amp * c_arm
            ctrl[shoulder_y] = p.shoulder_offset_rad + y_amp * c_arm
            ctrl[elbow] = p.elbow_rad + elbow_amp * c_arm
        if self._arm_refs:
            # ... blended toward the clips' cycle (arm_targets_rad's reference terms, inlined).
            w_ref = p.arm_reference
            x_ref = ((self.cycle_u + p.arm_lead_cycles) % 1.0) * len(self._arm_refs[0][2])
            k_ref = int(x_ref)
            f_ref = x_ref - k_ref
            for aid, sine_free, curve, mean, gain, offset in self._arm_refs:
                n = len(curve)
                value = curve[k_ref % n] * (1.0 - f_ref) + curve[(k_ref + 1) % n] * f_ref
                own = sine_free if sine_free is not None else ctrl[aid]
                ctrl[aid] = (1.0 - w_ref) * own + w_ref * (mean + gain * (value - mean) + offset)
        # The gains depend on the two legs' states (and back-swings) only: computed and written
        # when they change.
        backswing = self._backswing(t_s) if p.backswing_s > 0.0 else _NO_BACKSWING
        key = (state["l"], state["r"], backswing["l"], backswing["r"])
        need_gains = key != self._gains_key
        kp = self.kp0.copy() if need_gains else self.kp0
        kd = self.kd0.copy() if need_gains else self.kd0

        # Pelvis attitude reference and measured pitch/roll in the heading frame.
        pitch = math.atan2(xm[2] * ch + xm[5] * sh, xm[8])
        roll = math.atan2(-(-sh * xm[2] + ch * xm[5]), xm[8])
        wgt = p.hip_frame_weight
        pitch_ref = wgt * pitch + (1 - wgt) * p.lean_rad
        roll_ref = wgt * roll

        stance_sides = [s for s in SIDES if state[s] != SWING]
        length = self.leg_length_m
        for side in SIDES:
            sgn = 1.0 if side == "l" else -1.0
            st = state[side]
            hz, hx, hy, kn, ay = self.leg_acts[side]
            if st == SWING:
                since = t_s - self.takeoff_at_s[side]
                landing = side == self.next_leg
                final_flight = state["r" if side == "l" else "l"] == SWING
                if landing:
                    x_f = v_fwd * self.stance_time_s / 2 + p.k_v_s * (v_fwd - p.speed_m_s)
                    if p.k_v_int > 0.0:
                        x_f += self.placement_int_m
                    phi = math.asin(_clip(x_f / length, -0.8, 0.8))
                    if not final_flight:
                        phi += p.swing_hip_overshoot_rad
                elif backswing[side]:
                    phi = p.backswing_hip_rad
                else:
                    phi = p.trail_hip_rad
                y_f = v_lat * self.stance_time_s / 2 + p.k_y_s * v_lat
                phi_y = math.asin(_clip(y_f / length, -0.5, 0.5))
                ctrl[hy] = phi + pitch_ref
                ctrl[hx] = sgn * (phi_y - roll_ref) + p.step_width_rad
                ctrl[hz] = sgn * (self.heading_rad - yaw)
                # The knee stays tucked until the final flight before this leg's landing (the
                # other foot has taken off), and at least swing_tuck_time_s after take-off.
                wait = p.tuck_until_final_flight > 0.5 and not final_flight
                tuck = (not landing) or wait or since < p.swing_tuck_time_s
                if t_s - self.landing_from_s[side] < p.swing_knee_hold_s:
                    tuck = True
                ctrl[kn] = p.swing_knee_tuck_rad if tuck else p.swing_knee_land_rad
                if since < p.swing_knee_delay_s:
                    ctrl[kn] = p.thrust_knee_rad - 0.5 * self.thrust_offset_rad
                ctrl[ay] = self._ankle_for_foot_pitch(data, side, p.swing_ankle_rad)
                if need_gains:
                    kp[hy] = kp[hx] = p.swing_hip_kp
                    kd[hy] = kd[hx] = p.swing_hip_kd
                    if backswing[side]:
                        # Gains of 0 leave the swing leg's own.
                        if p.backswing_kp > 0.0:
                            kp[hy], kd[hy] = p.backswing_kp, p.backswing_kd
                        if p.backswing_knee_kp > 0.0:
                            kp[kn], kd[kn] = p.backswing_knee_kp, p.backswing_knee_kd
                        if p.backswing_ankle_kp > 0.0:
                            kp[ay] = p.backswing_ankle_kp
            else:
                # The stance hip's three entries are torques, written by _stance_hip_torque.
                if st == LOADING:
                    ctrl[kn] = p.load_knee_rad
                    ctrl[ay] = self._ankle_for_foot_pitch(data, side, p.load_ankle_rad)
                    if need_gains:
                        kp[kn], kd[kn] = p.load_knee_kp, p.load_knee_kd
                        kp[ay] = p.load_ankle_kp
                else:
                    ctrl[kn] = p.thrust_knee_rad - 0.5 * self.thrust_offset_rad
                    ctrl[ay] = p.thrust_ankle_rad - self.thrust_offset_rad
                    if need_gains:
                        kp[kn] = p.thrust_knee_kp
                        kp[ay] = p.thrust_ankle_kp
            if p.swing_knee_s_per_rad > 0.0:
                prev = self.knee_rule_rad[side]
                if st == SWING and prev is not None:
                    dq = self.dt_s / p.swing_knee_s_per_rad
                    ctrl[kn] = _clip(ctrl[kn], prev - dq, prev + dq)
                self.knee_rule_rad[side] = ctrl[kn]
            # The phase is defined from the first right touchdown on (before it, no blend).
            if self._knee_refs and self.cycle_count >= 0:
                w_knee = p.knee_reference_swing if st == SWING else p.knee_reference_stance
                if w_knee > 0.0:
                    curve, mean = self._knee_refs[side]
                    n = len(curve)
                    x_ref = ((self.cycle_u + p.knee_lead_cycles) % 1.0) * n
                    k_ref = int(x_ref)
                    f_ref = x_ref - k_ref
                    value = curve[k_ref % n] * (1.0 - f_ref) + curve[(k_ref + 1) % n] * f_ref
                    target = mean + p.knee_ref_gain * (value - mean) + p.knee_ref_offset_rad
                    ctrl[kn] = (1.0 - w_knee) * ctrl[kn] + w_knee * target

        torque_mode = self.torque_mode
        torque_mode["l"] = torque_mode["r"] = False
        if stance_sides:
            self._stance_hip_torque(data, stance_sides, r_pelvis, w_world)
        data.ctrl[:] = ctrl

        # Servo gains for this period; the stance hip becomes a pure torque source.
        if need_gains:
            self._gains_key = key
            if p.thrust_ankle_torque_frac < 1.0:
                capped = t_s - self.start_s >= p.thrust_ankle_cap_delay_s
                for side in SIDES:
                    lim = self.ankle_limit_nm[side]
                    if capped and state[side] == THRUST:
                        lim *= p.thrust_ankle_torque_frac
                    model.actuator_forcerange[self.leg_acts[side][4]] = (-lim, lim)
            model.actuator_gainprm[:, 0] = kp
            model.actuator_biasprm[:, 1] = -kp
            model.actuator_biasprm[:, 2] = -kd
            for side in stance_sides:
                acts = self.hip_acts[side]
                model.actuator_gainprm[acts, 0] = 1.0
                model.actuator_biasprm[acts, 1] = 0.0
                model.actuator_biasprm[acts, 2] = 0.0

    @property
    def arm_desired_rad(self) -> dict[str, float]:
        """The arms' desired angles written at the last control step (before any noise)."""
        return {name: self._ctrl[self.act[name]] for names, _ in _ARM_NAMES for name in names}

    def _backswing(self, t_s: float) -> dict[str, bool]:
        """Per side: whether the leg is trailing within backswing_s of its take-off."""
        return {
            s: self.state[s] == SWING and s != self.next_leg
            and t_s - self.takeoff_at_s[s] < self.p.backswing_s
            for s in SIDES
        }

    def _ankle_for_foot_pitch(self, data: mujoco.MjData, side: str, pitch_rad: float) -> float:
        """The ankle target for a foot pitch: blended toward the ankle angle that gives the foot
        that pitch in the world frame (toes up positive), so that it lands and loads at a chosen
        angle to the ground whatever the leg's inclination."""
        w = self.p.ankle_world_weight
        if w <= 0.0:
            return pitch_rad
        toes_up = math.asin(_clip(data.xmat[self.foot[side], 6], -1.0, 1.0))
        q = data.qpos[self.ankle_qadr[side]]
        world = _clip(q + (pitch_rad - toes_up), -0.9, 0.55)
        return (1.0 - w) * pitch_rad + w * world

    def _stance_hip_torque(
        self,
        data: mujoco.MjData,
        stance_sides: list[str],
        r_pelvis: tuple[list[float], list[float], list[float]],
        w_world: list[float],
    ) -> None:
        """Write the stance hips' torques into the ctrl list (their servos are in torque mode)."""
        # Plain floats: these few 3-vector operations cost more in numpy call overhead than in
        # arithmetic, and they run every control step of every stance. The sums keep the
        # leading 0 and the order of the loops they were first written as (bit-identical runs).
        p = self.p
        c, s = math.cos(self.heading_rad), math.sin(self.heading_rad)
        cl, sl = self._lean_cos_sin
        # Desired pelvis orientation Rz(heading) Ry(lean), rows.
        d0, d1, d2 = (c * cl, -s, c * sl), (s * cl, c, s * sl), (-sl, 0.0, cl)
        r0, r1, r2 = r_pelvis
        # E = Rd R^T; the rotation vector of E (world frame) is the attitude error.
        e00 = 0 + d0[0] * r0[0] + d0[1] * r0[1] + d0[2] * r0[2]
        e01 = 0 + d0[0] * r1[0] + d0[1] * r1[1] + d0[2] * r1[2]
        e02 = 0 + d0[0] * r2[0] + d0[1] * r2[1] + d0[2] * r2[2]
        e10 = 0 + d1[0] * r0[0] + d1[1] * r0[1] + d1[2] * r0[2]
        e11 = 0 + d1[0] * r1[0] + d1[1] * r1[1] + d1[2] * r1[2]
        e12 = 0 + d1[0] * r2[0] + d1[1] * r2[1] + d1[2] * r2[2]
        e20 = 0 + d2[0] * r0[0] + d2[1] * r0[1] + d2[2] * r0[2]
        e21 = 0 + d2[0] * r1[0] + d2[1] * r1[1] + d2[2] * r1[2]
        e22 = 0 + d2[0] * r2[0] + d2[1] * r2[1] + d2[2] * r2[2]
        v0, v1, v2 = 0.5 * (e21 - e12), 0.5 * (e02 - e20), 0.5 * (e10 - e01)
        sin_a = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        if sin_a > 1e-9:
            f = math.atan2(sin_a, 0.5 * (e00 + e11 + e22 - 1.0)) / sin_a
            v0, v1, v2 = f * v0, f * v1, f * v2
        w = w_world
        # Gains in the heading frame (x roll, y pitch, z yaw): rotate by -heading about z.
        ex, ey, ez = c * v0 + s * v1, -s * v0 + c * v1, v2
        wx, wy, wz = c * w[0] + s * w[1], -s * w[0] + c * w[1], w[2]
        tx = p.torso_kp_roll * ex - p.torso_kd_roll * wx
        ty = p.torso_kp_pitch * ey - p.torso_kd_pitch * wy
        t0, t1, t2 = c * tx - s * ty, s * tx + c * ty, p.torso_kp_yaw * ez - p.torso_kd_yaw * wz
        # The swing hip's torque acts on the pelvis too: the stance hip supplies the remainder.
        xaxis = data.xaxis
        for sw in SIDES:
            if sw in stance_sides:
                continue
            # The three hinges (z, x, y) one after the other, each torque along its axis.
            f0, f1, f2 = data.actuator_force[self.hip_act_rows[sw]].tolist()
            a, c, e = xaxis[self.hip_jid_rows[sw]].tolist()
            t0, t1, t2 = t0 + f0 * a[0], t1 + f0 * a[1], t2 + f0 * a[2]
            t0, t1, t2 = t0 + f1 * c[0], t1 + f1 * c[1], t2 + f1 * c[2]
            t0, t1, t2 = t0 + f2 * e[0], t1 + f2 * e[1], t2 + f2 * e[2]
        share = -1.0 / len(stance_sides)
        ctrl = self._ctrl
        b0, b1, b2 = share * t0, share * t1, share * t2
        for side in stance_sides:
            # The hip torque tau on the thigh pushes the pelvis with -sum(tau_j a_j): solve
            # sum(tau_j a_j) = rhs for the three hinges (independent axes away from gimbal lock),
            # by Cramer's rule written out (_solve3's arithmetic, in its order).
            (a0, a1, a2), (c0, c1, c2), (e0, e1, e2) = xaxis[self.hip_jid_rows[side]].tolist()
            x0, x1, x2 = c1 * e2 - c2 * e1, c2 * e0 - c0 * e2, c0 * e1 - c1 * e0  # c x e
            y0, y1, y2 = e1 * a2 - e2 * a1, e2 * a0 - e0 * a2, e0 * a1 - e1 * a0  # e x a
            z0, z1, z2 = a1 * c2 - a2 * c1, a2 * c0 - a0 * c2, a0 * c1 - a1 * c0  # a x c
            det = a0 * x0 + a1 * x1 + a2 * x2
            hz, hx, hy = self.hip_acts[side]
            if abs(det) < 1e-9:
                ctrl[hz] = ctrl[hx] = ctrl[hy] = 0.0
            else:
                ctrl[hz] = (b0 * x0 + b1 * x1 + b2 * x2) / det
                ctrl[hx] = (b0 * y0 + b1 * y1 + b2 * y2) / det
                ctrl[hy] = (b0 * z0 + b1 * z1 + b2 * z2) / det
            self.torque_mode[side] = True

    def gain_of(self, model: mujoco.MjModel, dof: str) -> float:
        """The servo's current proportional gain (1 for torque mode): converts a torque to ctrl."""
        return float(model.actuator_gainprm[self.act[dof], 0])

    def gait_state(self) -> dict[str, str]:
        return {s: STATE_NAMES[self.state[s]] for s in SIDES}
