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

The step runs 300 times a simulated second: it is compiled (Numba, `control_step.py`), and this
module keeps the parameters, the arrays the step works on and the model writes it asks for.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import mujoco
import numpy as np

from simulation.bodies.humanoid import DEFAULT_GAINS, geometry, joint_kind
from simulation.core.dofs import DOF_NAMES, SIDES
from simulation.runner import control_step as cs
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
    # The swing knee indexed by the thigh: blended with weight knee_thigh_weight into the swing
    # knee's target (after the rules above, before the clips' knee cycle), swing_knee_land_rad
    # + (swing_knee_tuck_rad - swing_knee_land_rad) exp(-d^2 / 2 w^2), d the thigh's most forward
    # world pitch since take-off (hip flexion minus the pelvis's pitch, rad) less
    # knee_thigh_peak_rad, w knee_thigh_back_rad before the peak and knee_thigh_front_rad after
    # it. People's knee peaks in mid-swing as the thigh passes the vertical (the clips' at 0.64
    # cycle, hip near +30 degrees), where a rule that tucks at take-off peaks 0.2 cycle early.
    # 0: the rules only.
    knee_thigh_weight: float = 0.0
    knee_thigh_peak_rad: float = 0.0
    knee_thigh_back_rad: float = 0.35
    knee_thigh_front_rad: float = 0.15
    # The clips' knee cycle's swing weight and gain move linearly from knee_ref_start_weight and
    # knee_ref_start_gain at the first right touch-down to knee_reference_swing and
    # knee_ref_gain knee_ref_ramp_cycles gait cycles later. The first steps from the initial
    # state are shorter than the measured period that indexes the curve, so a curve of full
    # weight and gain lands them on a knee still flexed for mid-swing; a gait tuned with the
    # curve on cannot start without it either, so the ramp starts from a weight and gain it
    # bears. The ramp should end within the warm-up, which is not recorded. 0: no ramp.
    knee_ref_ramp_cycles: float = 0.0
    knee_ref_start_weight: float = 0.0
    knee_ref_start_gain: float = 1.0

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


class _PerSide:
    """A dict-like view {"l": ..., "r": ...} of one per-side entry of the controller's state."""

    def __init__(self, state: np.ndarray, index: int, kind: type) -> None:
        self._state, self._index, self._kind = state, index, kind

    def _get(self, side: str) -> object:
        value = float(self._state[self._index + _SIDE[side]])
        if self._kind is float and math.isnan(value):
            return None  # a knee rule target not set yet
        return self._kind(value)

    def __getitem__(self, side: str) -> object:
        return self._get(side)

    def __setitem__(self, side: str, value: object) -> None:
        self._state[self._index + _SIDE[side]] = math.nan if value is None else float(value)

    def as_dict(self) -> dict[str, object]:
        return {side: self._get(side) for side in SIDES}

    def __eq__(self, other: object) -> bool:
        return self.as_dict() == (other.as_dict() if isinstance(other, _PerSide) else other)

    def __repr__(self) -> str:
        return repr(self.as_dict())


_SIDE = {"l": 0, "r": 1}


def _per_side(index: int, kind: type = float) -> property:
    def get(self: Controller) -> _PerSide:
        return _PerSide(self._s, index, kind)

    def put(self: Controller, values: dict[str, object]) -> None:
        view = _PerSide(self._s, index, kind)
        for side in SIDES:
            view[side] = values[side]

    return property(get, put)


def _scalar(index: int, kind: type = float) -> property:
    def get(self: Controller) -> object:
        return kind(self._s[index])

    def put(self: Controller, value: object) -> None:
        self._s[index] = float(value)

    return property(get, put)


class Controller:
    """The state machine; `step(model, data)` runs once per control period and writes ctrl.

    The step itself is `simulation.runner.control_step.control_step` (compiled); this class
    holds its arrays (parameters, ids, constants, state) and writes what it returns into the
    model: the targets into data.ctrl, the servo gains when the legs' states change. The state's
    entries read as attributes (`state`, `takeoff_at_s`, `cycle_u`, ...)."""

    state = _per_side(cs.S_STATE, int)
    state_time_s = _per_side(cs.S_STATE_TIME)
    touchdown_at_s = _per_side(cs.S_TOUCHDOWN_AT)
    landing_from_s = _per_side(cs.S_LANDING_FROM)  # when each leg last became the landing leg
    knee_rule_rad = _per_side(cs.S_KNEE_RULE)  # swing_knee_s_per_rad's last rule target
    thigh_reach_rad = _per_side(cs.S_THIGH_REACH)  # the swing thigh's most forward pitch
    takeoff_at_s = _per_side(cs.S_TAKEOFF_AT)
    min_vz_in_stance = _per_side(cs.S_MIN_VZ)
    torque_mode = _per_side(cs.S_TORQUE_MODE, bool)
    stance_time_s = _scalar(cs.S_STANCE_TIME)
    thrust_offset_rad = _scalar(cs.S_THRUST_OFFSET)
    cycle_count = _scalar(cs.S_CYCLE_COUNT, int)
    last_right_td_s = _scalar(cs.S_LAST_RIGHT_TD)
    cycle_s = _scalar(cs.S_CYCLE_S)
    cycle_u = _scalar(cs.S_CYCLE_U)
    heading_rad = _scalar(cs.S_HEADING)
    placement_int_m = _scalar(cs.S_PLACEMENT_INT)
    time_s = _scalar(cs.S_TIME)
    started = _scalar(cs.S_STARTED, bool)
    start_s = _scalar(cs.S_START_S)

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
        self.kp0 = np.zeros(model.nu)
        self.kd0 = np.zeros(model.nu)
        for name in DOF_NAMES:
            kp, kd = DEFAULT_GAINS[joint_kind(name)]
            self.kp0[self.act[name]] = kp
            self.kd0[self.act[name]] = kd
        self.hip_acts = {s: [self.act[f"hip_{s}_{a}"] for a in "zxy"] for s in SIDES}
        # Per side: the leg's actuator ids (hip z, x, y, knee, ankle y).
        self.leg_acts = {
            s: tuple(self.act[n] for n in (f"hip_{s}_z", f"hip_{s}_x", f"hip_{s}_y",
                                           f"knee_{s}_y", f"ankle_{s}_y"))
            for s in SIDES
        }  # fmt: skip
        self.hip_jids = {s: [self.jid[f"hip_{s}_{a}"] for a in "zxy"] for s in SIDES}
        self.ankle_limit_nm = {
            s: float(model.actuator_forcerange[self.act[f"ankle_{s}_y"], 1]) for s in SIDES
        }
        # The ctrl vector in actuator order, written to data.ctrl once per period. Entries the
        # state machine never changes are filled here once.
        self._ctrl = np.zeros(model.nu)
        for name, value in self._constant_targets_rad().items():
            self._ctrl[self.act[name]] = value
        self._kp = self.kp0.copy()
        self._kd = self.kd0.copy()
        self._p = np.array([float(getattr(params, f.name)) for f in fields(params)])
        self._ids, self._f, self._arm_curves, self._knee_curves = self._layout(params)
        self._s = np.zeros(cs.N_STATE)
        self._views: tuple[object, ...] | None = None
        self.reset()

    def _layout(self, params: ControllerParams) -> tuple[np.ndarray, ...]:
        """The step's ids, constant floats and reference curves (control_step's layout)."""
        ids = np.zeros(cs.N_IDS, dtype=np.int64)
        f = np.zeros(cs.N_FLOATS)
        ids[cs.I_PELVIS] = self.pelvis
        for k, side in enumerate(SIDES):
            ids[cs.I_FOOT + k] = self.foot[side]
            ids[cs.I_TOUCH + k] = self.touch_adr[side]
            ids[cs.I_ANKLE_QADR + k] = self.qadr[f"ankle_{side}_y"]
            ids[cs.I_HIP_Y_QADR + k] = self.qadr[f"hip_{side}_y"]
            ids[cs.I_LEG_ACTS + 5 * k: cs.I_LEG_ACTS + 5 * k + 5] = self.leg_acts[side]
            ids[cs.I_HIP_JIDS + 3 * k: cs.I_HIP_JIDS + 3 * k + 3] = self.hip_jids[side]
        for k, ((_z, x, y, elbow, _wx, _wy), sign) in enumerate(_ARM_NAMES):  # right, left
            ids[cs.I_ARM_ACTS + 3 * k: cs.I_ARM_ACTS + 3 * k + 3] = (
                self.act[x], self.act[y], self.act[elbow])
            f[cs.F_ARM_AMPS + 3 * k: cs.F_ARM_AMPS + 3 * k + 3] = (
                sign * params.shoulder_abduction_swing_amp_rad,
                sign * params.shoulder_swing_amp_rad, sign * params.elbow_swing_amp_rad)
        f[cs.F_DT] = self.dt_s
        f[cs.F_LEG_LENGTH] = self.leg_length_m
        f[cs.F_LEAN_COS], f[cs.F_LEAN_SIN] = math.cos(params.lean_rad), math.sin(params.lean_rad)
        arm_curves = np.zeros((0, 1))
        if params.arm_reference > 0.0:
            ref = load_reference()
            terms = _arm_reference_terms(params)
            arm_curves = np.array([ref.curves_rad[dof] for dof, _ in terms], dtype=float)
            ids[cs.I_N_ARM_REFS] = len(terms)
            for r, (dof, (gain, offset)) in enumerate(terms):
                ids[cs.I_ARM_REF_ACTS + r] = self.act[dof]
                # Shoulder z has no sinusoid: its own target is the constant rotation.
                own = dof.endswith("_z")
                f[cs.F_ARM_REFS + 5 * r: cs.F_ARM_REFS + 5 * r + 5] = (
                    1.0 if own else 0.0, params.shoulder_rotation_rad if own else 0.0,
                    ref.mean(dof), gain, offset)
        knee_curves = np.zeros((0, 1))
        if params.knee_reference_swing > 0.0 or params.knee_reference_stance > 0.0:
            ref = load_reference()
            knee_curves = np.array([ref.curves_rad[f"knee_{s}_y"] for s in SIDES], dtype=float)
            ids[cs.I_HAS_KNEE_REFS] = 1
            for k, side in enumerate(SIDES):
                f[cs.F_KNEE_MEANS + k] = ref.mean(f"knee_{side}_y")
        return ids, f, arm_curves, knee_curves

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
        s = self._s
        s[:] = 0.0
        s[cs.S_STATE: cs.S_STATE + 2] = cs.SWING
        s[cs.S_TOUCHDOWN_AT: cs.S_TOUCHDOWN_AT + 2] = -1.0
        s[cs.S_LANDING_FROM: cs.S_LANDING_FROM + 2] = -math.inf
        s[cs.S_KNEE_RULE: cs.S_KNEE_RULE + 2] = math.nan
        s[cs.S_THIGH_REACH: cs.S_THIGH_REACH + 2] = -math.pi  # both legs start in swing
        s[cs.S_TAKEOFF_AT: cs.S_TAKEOFF_AT + 2] = -1.0
        s[cs.S_GAINS_KEY: cs.S_GAINS_KEY + 4] = -1.0  # no gains written yet
        s[cs.S_NEXT_LEG] = 1.0  # the first landing is the right foot: phase 0
        s[cs.S_STANCE_TIME] = self.p.stance_time_init_s
        s[cs.S_CYCLE_COUNT] = -1.0
        s[cs.S_CYCLE_S] = 2.0 / 2.9
        self.touchdowns: list[tuple[float, str]] = []

    @property
    def next_leg(self) -> str:
        return SIDES[int(self._s[cs.S_NEXT_LEG])]

    def _on_touchdown(self, side: str, t_s: float) -> None:
        cs.on_touchdown(self._s, _SIDE[side], t_s)
        self.touchdowns.append((t_s, side))

    def _data_views(self, data: mujoco.MjData) -> tuple[object, ...]:
        """The data and the buffers the step reads, fetched once per data (they stay valid)."""
        self._views = (data, data.xmat, data.qpos, data.qvel, data.sensordata, data.xaxis,
                       data.actuator_force, data.ctrl)
        return self._views

    # -- control ---------------------------------------------------------------------------
    def step(self, model: mujoco.MjModel, data: mujoco.MjData, t_s: float) -> None:
        """Update the state machine from the sensed state and write ctrl and servo gains."""
        s = self._s
        if s[cs.S_STARTED] == 0.0:
            # The initial state is a flight just after the left foot's take-off; the right
            # foot's is long past. Only differences of times are used: a run that starts with a
            # warm-up starts at t < 0 and must be controlled the same way.
            s[cs.S_STARTED] = 1.0
            s[cs.S_TAKEOFF_AT], s[cs.S_TAKEOFF_AT + 1] = t_s, t_s - 1.0
            s[cs.S_START_S] = t_s
            s[cs.S_LAST_RIGHT_TD] = t_s
        views = self._views
        if views is None or views[0] is not data:
            views = self._data_views(data)
        _, xmat, qpos, qvel, sensordata, xaxis, force, d_ctrl = views
        events = cs.control_step(t_s, s, self._p, self._ids, self._f, self._arm_curves,
                                 self._knee_curves, self.kp0, self.kd0, self._kp, self._kd,
                                 self._ctrl, xmat, qpos, qvel, sensordata, xaxis, force)
        if events & cs.TOUCHDOWN_L:
            self.touchdowns.append((t_s, "l"))
        if events & cs.TOUCHDOWN_R:
            self.touchdowns.append((t_s, "r"))
        d_ctrl[:] = self._ctrl
        if events & cs.NEED_GAINS:
            self._write_gains(model, t_s)

    def _write_gains(self, model: mujoco.MjModel, t_s: float) -> None:
        """Servo gains for this period (the step computed them); the stance hip becomes a pure
        torque source; in thrust the ankle's torque limit may be capped."""
        p = self.p
        state = self.state
        if p.thrust_ankle_torque_frac < 1.0:
            capped = t_s - self.start_s >= p.thrust_ankle_cap_delay_s
            for side in SIDES:
                lim = self.ankle_limit_nm[side]
                if capped and state[side] == THRUST:
                    lim *= p.thrust_ankle_torque_frac
                model.actuator_forcerange[self.leg_acts[side][4]] = (-lim, lim)
        kp, kd = self._kp, self._kd
        model.actuator_gainprm[:, 0] = kp
        model.actuator_biasprm[:, 1] = -kp
        model.actuator_biasprm[:, 2] = -kd
        for side in SIDES:
            if state[side] == SWING:
                continue
            acts = self.hip_acts[side]
            model.actuator_gainprm[acts, 0] = 1.0
            model.actuator_biasprm[acts, 1] = 0.0
            model.actuator_biasprm[acts, 2] = 0.0

    @property
    def arm_desired_rad(self) -> dict[str, float]:
        """The arms' desired angles written at the last control step (before any noise)."""
        return {name: float(self._ctrl[self.act[name]]) for names, _ in _ARM_NAMES
                for name in names}

    def gain_of(self, model: mujoco.MjModel, dof: str) -> float:
        """The servo's current proportional gain (1 for torque mode): converts a torque to ctrl."""
        return float(model.actuator_gainprm[self.act[dof], 0])

    def gait_state(self) -> dict[str, str]:
        return {s: STATE_NAMES[self.state[s]] for s in SIDES}
