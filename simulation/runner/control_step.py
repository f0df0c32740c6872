"""The controller's step, compiled: `control_step` is `Controller.step`'s state machine, foot
placement, arm and knee targets and stance-hip torques, on flat arrays so Numba compiles it
(`simulation.runner.controller` holds the parameters, the layout and the Python-side bookkeeping).

Why compiled: the step runs 300 times a simulated second, and interpreted it took a third of the
simulation loop (bench/simulate.py). Why its runs are reproducible to the bit: every expression
keeps one fixed order of operations (the sums' leading 0 included, which turns a -0.0 into 0.0),
Numba compiles without fast-math (no reassociation, no fused multiply-add) and calls the same
libm for cos, sin, atan2 and asin as Python does; the eight reference runs
(tests/simulation/test_reference_runs.py) hold the hashes, and the runners' tuned gaits depend
on them.

Layouts (indices below): `p` the ControllerParams fields in declaration order (a test checks the
order); `s` the controller's state, per-side entries at [X] (left) and [X + 1] (right); `ids` the
model's ids; `f` the constant floats. States: 0 swing, 1 loading, 2 thrust.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

(P_SPEED_M_S, P_CONTROL_EVERY_STEPS, P_LEAN_RAD, P_TORSO_KP_PITCH, P_TORSO_KD_PITCH,
    P_TORSO_KP_ROLL, P_TORSO_KD_ROLL, P_TORSO_KP_YAW, P_TORSO_KD_YAW, P_WAIST_LEAN_RAD, P_K_V_S,
    P_K_V_INT, P_K_V_INT_LIMIT_M, P_K_Y_S, P_STANCE_TIME_INIT_S, P_STANCE_TIME_EMA,
    P_HIP_FRAME_WEIGHT, P_STEP_WIDTH_RAD, P_STEER_K_RAD_PER_M, P_SWING_KNEE_TUCK_RAD,
    P_SWING_TUCK_TIME_S, P_SWING_KNEE_DELAY_S, P_SWING_KNEE_HOLD_S, P_SWING_KNEE_S_PER_RAD,
    P_SWING_KNEE_LAND_RAD, P_SWING_ANKLE_RAD, P_ANKLE_WORLD_WEIGHT, P_TUCK_UNTIL_FINAL_FLIGHT,
    P_TRAIL_HIP_RAD, P_BACKSWING_S, P_BACKSWING_HIP_RAD, P_BACKSWING_KP, P_BACKSWING_KD,
    P_BACKSWING_KNEE_KP, P_BACKSWING_KNEE_KD, P_BACKSWING_ANKLE_KP, P_SWING_HIP_OVERSHOOT_RAD,
    P_SWING_HIP_KP, P_SWING_HIP_KD, P_LOAD_KNEE_RAD, P_LOAD_KNEE_KP, P_LOAD_KNEE_KD,
    P_LOAD_ANKLE_RAD, P_LOAD_ANKLE_KP, P_THRUST_KNEE_RAD, P_THRUST_KNEE_KP, P_THRUST_ANKLE_RAD,
    P_THRUST_ANKLE_KP, P_THRUST_ANKLE_TORQUE_FRAC,
    P_THRUST_ANKLE_CAP_DELAY_S, P_TAKEOFF_VZ_M_S, P_THRUST_ADAPT_RAD_PER_M_S,
    P_THRUST_OFFSET_LIMIT_RAD, P_LOADING_MAX_S, P_TOUCH_THRESHOLD_N, P_SHOULDER_SWING_AMP_RAD,
    P_SHOULDER_OFFSET_RAD, P_SHOULDER_ABDUCTION_RAD, P_SHOULDER_ABDUCTION_SWING_AMP_RAD,
    P_SHOULDER_ROTATION_RAD, P_ELBOW_RAD, P_ELBOW_SWING_AMP_RAD, P_ARM_PHASE_RAD,
    P_ARM_REFERENCE, P_ARM_LEAD_CYCLES, P_ARM_REF_GAIN_SHOULDER_X, P_ARM_REF_GAIN_SHOULDER_Y,
    P_ARM_REF_GAIN_SHOULDER_Z, P_ARM_REF_GAIN_ELBOW, P_ARM_REF_OFFSET_SHOULDER_Y_RAD,
    P_ARM_REF_OFFSET_ELBOW_RAD, P_KNEE_REFERENCE_SWING, P_KNEE_REFERENCE_STANCE,
    P_KNEE_LEAD_CYCLES, P_KNEE_REF_GAIN, P_KNEE_REF_OFFSET_RAD, P_KNEE_THIGH_WEIGHT,
    P_KNEE_THIGH_PEAK_RAD, P_KNEE_THIGH_BACK_RAD, P_KNEE_THIGH_FRONT_RAD,
    P_KNEE_REF_RAMP_CYCLES, P_KNEE_REF_START_WEIGHT, P_KNEE_REF_START_GAIN) = range(83)  # fmt: skip

# State: per side (two entries each), then scalars.
S_STATE, S_STATE_TIME, S_TOUCHDOWN_AT, S_LANDING_FROM, S_KNEE_RULE = 0, 2, 4, 6, 8
S_TAKEOFF_AT, S_MIN_VZ, S_TORQUE_MODE = 10, 12, 14
S_GAINS_KEY = 16  # four entries: the legs' states and back-swings the servo gains are set for
(S_NEXT_LEG, S_STANCE_TIME, S_THRUST_OFFSET, S_CYCLE_COUNT, S_LAST_RIGHT_TD, S_CYCLE_S,
    S_CYCLE_U, S_HEADING, S_PLACEMENT_INT, S_TIME, S_STARTED, S_START_S) = range(20, 32)
S_THIGH_REACH = 32  # per side: the swing thigh's most forward world angle since take-off (rad)
N_STATE = 34

# Ids: pelvis body, per side foot body, touch sensor address, ankle qpos address; per side the
# leg's actuators (hip z, x, y, knee, ankle y) and hip joints (z, x, y); per arm (right, left)
# the shoulder x, shoulder y and elbow actuators; the arm reference's actuators; two counts.
I_PELVIS, I_FOOT, I_TOUCH, I_ANKLE_QADR = 0, 1, 3, 5
I_LEG_ACTS = 7  # 2 x 5
I_HIP_JIDS = 17  # 2 x 3
I_ARM_ACTS = 23  # 2 x 3
I_ARM_REF_ACTS = 29  # 8
I_N_ARM_REFS, I_HAS_KNEE_REFS = 37, 38
I_HIP_Y_QADR = 39  # 2
N_IDS = 41

# Floats: the control period, the leg length, cos and sin of the lean; per arm (right, left) the
# signed swing amplitudes (shoulder x, shoulder y, elbow); per arm reference DOF (has its own
# constant target, that target, the curve's mean, gain, offset); per side the knee curve's mean.
F_DT, F_LEG_LENGTH, F_LEAN_COS, F_LEAN_SIN = 0, 1, 2, 3
F_ARM_AMPS = 4  # 2 x 3
F_ARM_REFS = 10  # 8 x 5
F_KNEE_MEANS = 50  # 2
N_FLOATS = 52

SWING, LOADING, THRUST = 0.0, 1.0, 2.0
TOUCHDOWN_L, TOUCHDOWN_R, NEED_GAINS = 1, 2, 4


@njit(cache=True)
def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else (hi if x > hi else x)


@njit(cache=True)
def on_touchdown(s: np.ndarray, side: int, t_s: float) -> None:
    """The foot `side` (0 left, 1 right) lands at t_s: loading, the next leg, the gait phase."""
    s[S_STATE + side] = LOADING
    s[S_STATE_TIME + side] = 0.0
    s[S_TOUCHDOWN_AT + side] = t_s
    s[S_MIN_VZ + side] = 0.0
    other = 1 - side
    s[S_NEXT_LEG] = other
    s[S_LANDING_FROM + other] = t_s
    if side == 1:
        if s[S_CYCLE_COUNT] >= 0:
            measured = t_s - s[S_LAST_RIGHT_TD]
            if 0.3 < measured < 1.5:
                s[S_CYCLE_S] = 0.5 * s[S_CYCLE_S] + 0.5 * measured
        s[S_CYCLE_COUNT] += 1.0
        s[S_LAST_RIGHT_TD] = t_s


@njit(cache=True)
def _on_takeoff(s: np.ndarray, p: np.ndarray, side: int, t_s: float, vz_m_s: float) -> None:
    stance = t_s - s[S_TOUCHDOWN_AT + side]
    if 0.04 < stance < 0.6:
        a = p[P_STANCE_TIME_EMA]
        s[S_STANCE_TIME] = (1 - a) * s[S_STANCE_TIME] + a * stance
    err = p[P_TAKEOFF_VZ_M_S] - vz_m_s
    lim = p[P_THRUST_OFFSET_LIMIT_RAD]
    step = p[P_THRUST_ADAPT_RAD_PER_M_S] * err
    s[S_THRUST_OFFSET] = _clip(s[S_THRUST_OFFSET] + step, -lim, lim)
    s[S_STATE + side] = SWING
    s[S_STATE_TIME + side] = 0.0
    s[S_TAKEOFF_AT + side] = t_s
    s[S_THIGH_REACH + side] = -math.pi


@njit(cache=True)
def _ankle_for_foot_pitch(p: np.ndarray, ids: np.ndarray, xmat: np.ndarray, qpos: np.ndarray,
                          side: int, pitch_rad: float) -> float:
    w = p[P_ANKLE_WORLD_WEIGHT]
    if w <= 0.0:
        return pitch_rad
    toes_up = math.asin(_clip(xmat[ids[I_FOOT + side], 6], -1.0, 1.0))
    q = qpos[ids[I_ANKLE_QADR + side]]
    world = _clip(q + (pitch_rad - toes_up), -0.9, 0.55)
    return (1.0 - w) * pitch_rad + w * world


@njit(cache=True)
def control_step(t_s: float, s: np.ndarray, p: np.ndarray, ids: np.ndarray, f: np.ndarray,
                 arm_curves: np.ndarray, knee_curves: np.ndarray, kp0: np.ndarray,
                 kd0: np.ndarray, kp: np.ndarray, kd: np.ndarray, ctrl: np.ndarray,
                 xmat: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, sensordata: np.ndarray,
                 xaxis: np.ndarray, actuator_force: np.ndarray) -> int:
    """One control period: update the state machine from the sensed state, write `ctrl` (every
    actuator's target, the stance hips' torques) and, when the legs' states change, the servo
    gains into `kp`, `kd`. Returns TOUCHDOWN_L | TOUCHDOWN_R (the feet that landed) | NEED_GAINS
    (the caller writes kp, kd into the model)."""
    events = 0
    s[S_TIME] = t_s
    threshold = p[P_TOUCH_THRESHOLD_N]
    contact_l = sensordata[ids[I_TOUCH]] > threshold
    contact_r = sensordata[ids[I_TOUCH + 1]] > threshold
    pel = ids[I_PELVIS]
    xm0, xm1, xm2 = xmat[pel, 0], xmat[pel, 1], xmat[pel, 2]
    xm3, xm4, xm5 = xmat[pel, 3], xmat[pel, 4], xmat[pel, 5]
    xm6, xm7, xm8 = xmat[pel, 6], xmat[pel, 7], xmat[pel, 8]
    v0, v1, v2 = qvel[0], qvel[1], qvel[2]
    wl0, wl1, wl2 = qvel[3], qvel[4], qvel[5]
    # The leading 0 keeps the rounding of the sums as first written (bit-identical runs).
    w_world0 = 0 + xm0 * wl0 + xm1 * wl1 + xm2 * wl2
    w_world1 = 0 + xm3 * wl0 + xm4 * wl1 + xm5 * wl2
    w_world2 = 0 + xm6 * wl0 + xm7 * wl1 + xm8 * wl2
    yaw = math.atan2(xm3, xm0)
    ch, sh = math.cos(s[S_HEADING]), math.sin(s[S_HEADING])
    v_fwd = ch * v0 + sh * v1
    v_lat = -sh * v0 + ch * v1
    dt = f[F_DT]
    if p[P_K_V_INT] > 0.0:
        lim_int = p[P_K_V_INT_LIMIT_M]
        s[S_PLACEMENT_INT] = _clip(
            s[S_PLACEMENT_INT] + p[P_K_V_INT] * (v_fwd - p[P_SPEED_M_S]) * dt, -lim_int, lim_int
        )
    # Steer back toward the track y = 0 (lateral drift), bounded.
    s[S_HEADING] = _clip(-p[P_STEER_K_RAD_PER_M] * qpos[1], -0.15, 0.15)

    for side in range(2):
        s[S_STATE_TIME + side] += dt
        st = s[S_STATE + side]
        contact = contact_l if side == 0 else contact_r
        if st == SWING:
            # Only the leg due to land, or any leg after its tuck, can touch down.
            airborne_long = t_s - s[S_TAKEOFF_AT + side] > 0.08
            if contact and airborne_long:
                on_touchdown(s, side, t_s)
                events |= TOUCHDOWN_L if side == 0 else TOUCHDOWN_R
        elif st == LOADING:
            prev = s[S_MIN_VZ + side]
            s[S_MIN_VZ + side] = v2 if v2 < prev else prev  # min(prev, v2) as Python's min
            if not contact and s[S_STATE_TIME + side] > 0.03:
                _on_takeoff(s, p, side, t_s, v2)
            elif (v2 >= 0.0 and s[S_MIN_VZ + side] < -0.05) or (
                    s[S_STATE_TIME + side] > p[P_LOADING_MAX_S]):
                s[S_STATE + side] = THRUST
                s[S_STATE_TIME + side] = 0.0
        elif st == THRUST and not contact:
            _on_takeoff(s, p, side, t_s, v2)
    # The gait phase; before the first right touch-down it is held at 0.
    if s[S_CYCLE_COUNT] < 0:
        s[S_CYCLE_U] = 0.0
    else:
        frac = (t_s - s[S_LAST_RIGHT_TD]) / s[S_CYCLE_S]
        frac = 0.999 if frac > 0.999 else frac  # min(frac, 0.999) as Python's min
        s[S_CYCLE_U] = s[S_CYCLE_COUNT] + frac
    cycle_u = s[S_CYCLE_U]

    # The arms' phase-indexed swing (arm_targets_rad's sinusoids), right arm then left.
    c_arm = math.cos(2.0 * math.pi * (cycle_u % 1.0) + p[P_ARM_PHASE_RAD])
    for arm in range(2):
        a = I_ARM_ACTS + 3 * arm
        b = F_ARM_AMPS + 3 * arm
        ctrl[ids[a]] = p[P_SHOULDER_ABDUCTION_RAD] + f[b] * c_arm
        ctrl[ids[a + 1]] = p[P_SHOULDER_OFFSET_RAD] + f[b + 1] * c_arm
        ctrl[ids[a + 2]] = p[P_ELBOW_RAD] + f[b + 2] * c_arm
    n_refs = ids[I_N_ARM_REFS]
    if n_refs > 0:
        # ... blended toward the clips' cycle (arm_targets_rad's reference terms).
        w_ref = p[P_ARM_REFERENCE]
        n = arm_curves.shape[1]
        x_ref = ((cycle_u + p[P_ARM_LEAD_CYCLES]) % 1.0) * n
        k_ref = int(x_ref)
        f_ref = x_ref - k_ref
        for r in range(n_refs):
            aid = ids[I_ARM_REF_ACTS + r]
            q = F_ARM_REFS + 5 * r
            value = (arm_curves[r, k_ref % n] * (1.0 - f_ref)
                     + arm_curves[r, (k_ref + 1) % n] * f_ref)
            own = f[q + 1] if f[q] > 0.5 else ctrl[aid]
            mean = f[q + 2]
            ctrl[aid] = (1.0 - w_ref) * own + w_ref * (mean + f[q + 3] * (value - mean) + f[q + 4])

    # The gains depend on the legs' states and back-swings only: set when they change.
    back_l = back_r = False
    if p[P_BACKSWING_S] > 0.0:
        nl = s[S_NEXT_LEG]
        back_l = (s[S_STATE] == SWING and nl != 0.0
                  and t_s - s[S_TAKEOFF_AT] < p[P_BACKSWING_S])
        back_r = (s[S_STATE + 1] == SWING and nl != 1.0
                  and t_s - s[S_TAKEOFF_AT + 1] < p[P_BACKSWING_S])
    need_gains = not (s[S_GAINS_KEY] == s[S_STATE] and s[S_GAINS_KEY + 1] == s[S_STATE + 1]
                      and s[S_GAINS_KEY + 2] == (1.0 if back_l else 0.0)
                      and s[S_GAINS_KEY + 3] == (1.0 if back_r else 0.0))
    if need_gains:
        kp[:] = kp0
        kd[:] = kd0
        s[S_GAINS_KEY] = s[S_STATE]
        s[S_GAINS_KEY + 1] = s[S_STATE + 1]
        s[S_GAINS_KEY + 2] = 1.0 if back_l else 0.0
        s[S_GAINS_KEY + 3] = 1.0 if back_r else 0.0
        events |= NEED_GAINS

    # Pelvis attitude reference and measured pitch/roll in the heading frame.
    pitch = math.atan2(xm2 * ch + xm5 * sh, xm8)
    roll = math.atan2(-(-sh * xm2 + ch * xm5), xm8)
    wgt = p[P_HIP_FRAME_WEIGHT]
    pitch_ref = wgt * pitch + (1 - wgt) * p[P_LEAN_RAD]
    roll_ref = wgt * roll

    n_stance = 0
    for side in range(2):
        if s[S_STATE + side] != SWING:
            n_stance += 1
    length = f[F_LEG_LENGTH]
    heading = s[S_HEADING]
    for side in range(2):
        sgn = 1.0 if side == 0 else -1.0
        st = s[S_STATE + side]
        legs = I_LEG_ACTS + 5 * side
        hz, hx, hy, kn, ay = ids[legs], ids[legs + 1], ids[legs + 2], ids[legs + 3], ids[legs + 4]
        backswing = back_l if side == 0 else back_r
        if st == SWING:
            since = t_s - s[S_TAKEOFF_AT + side]
            landing = s[S_NEXT_LEG] == side
            final_flight = s[S_STATE + 1 - side] == SWING
            if landing:
                x_f = v_fwd * s[S_STANCE_TIME] / 2 + p[P_K_V_S] * (v_fwd - p[P_SPEED_M_S])
                if p[P_K_V_INT] > 0.0:
                    x_f += s[S_PLACEMENT_INT]
                phi = math.asin(_clip(x_f / length, -0.8, 0.8))
                if not final_flight:
                    phi += p[P_SWING_HIP_OVERSHOOT_RAD]
            elif backswing:
                phi = p[P_BACKSWING_HIP_RAD]
            else:
                phi = p[P_TRAIL_HIP_RAD]
            y_f = v_lat * s[S_STANCE_TIME] / 2 + p[P_K_Y_S] * v_lat
            phi_y = math.asin(_clip(y_f / length, -0.5, 0.5))
            ctrl[hy] = phi + pitch_ref
            ctrl[hx] = sgn * (phi_y - roll_ref) + p[P_STEP_WIDTH_RAD]
            ctrl[hz] = sgn * (heading - yaw)
            # The knee stays tucked until the final flight before this leg's landing (the
            # other foot has taken off), and at least swing_tuck_time_s after take-off.
            wait = p[P_TUCK_UNTIL_FINAL_FLIGHT] > 0.5 and not final_flight
            tuck = (not landing) or wait or since < p[P_SWING_TUCK_TIME_S]
            if t_s - s[S_LANDING_FROM + side] < p[P_SWING_KNEE_HOLD_S]:
                tuck = True
            ctrl[kn] = p[P_SWING_KNEE_TUCK_RAD] if tuck else p[P_SWING_KNEE_LAND_RAD]
            if since < p[P_SWING_KNEE_DELAY_S]:
                ctrl[kn] = p[P_THRUST_KNEE_RAD] - 0.5 * s[S_THRUST_OFFSET]
            ctrl[ay] = _ankle_for_foot_pitch(p, ids, xmat, qpos, side, p[P_SWING_ANKLE_RAD])
            if need_gains:
                kp[hy] = p[P_SWING_HIP_KP]
                kp[hx] = p[P_SWING_HIP_KP]
                kd[hy] = p[P_SWING_HIP_KD]
                kd[hx] = p[P_SWING_HIP_KD]
                if backswing:
                    # Gains of 0 leave the swing leg's own.
                    if p[P_BACKSWING_KP] > 0.0:
                        kp[hy], kd[hy] = p[P_BACKSWING_KP], p[P_BACKSWING_KD]
                    if p[P_BACKSWING_KNEE_KP] > 0.0:
                        kp[kn], kd[kn] = p[P_BACKSWING_KNEE_KP], p[P_BACKSWING_KNEE_KD]
                    if p[P_BACKSWING_ANKLE_KP] > 0.0:
                        kp[ay] = p[P_BACKSWING_ANKLE_KP]
        else:
            # The stance hip's three entries are torques, written below.
            if st == LOADING:
                ctrl[kn] = p[P_LOAD_KNEE_RAD]
                ctrl[ay] = _ankle_for_foot_pitch(p, ids, xmat, qpos, side, p[P_LOAD_ANKLE_RAD])
                if need_gains:
                    kp[kn], kd[kn] = p[P_LOAD_KNEE_KP], p[P_LOAD_KNEE_KD]
                    kp[ay] = p[P_LOAD_ANKLE_KP]
            else:
                ctrl[kn] = p[P_THRUST_KNEE_RAD] - 0.5 * s[S_THRUST_OFFSET]
                ctrl[ay] = p[P_THRUST_ANKLE_RAD] - s[S_THRUST_OFFSET]
                if need_gains:
                    kp[kn] = p[P_THRUST_KNEE_KP]
                    kp[ay] = p[P_THRUST_ANKLE_KP]
        if p[P_SWING_KNEE_S_PER_RAD] > 0.0:
            prev = s[S_KNEE_RULE + side]
            if st == SWING and not math.isnan(prev):
                dq = dt / p[P_SWING_KNEE_S_PER_RAD]
                ctrl[kn] = _clip(ctrl[kn], prev - dq, prev + dq)
            s[S_KNEE_RULE + side] = ctrl[kn]
        if st == SWING and p[P_KNEE_THIGH_WEIGHT] > 0.0:
            # A person's swing knee follows the thigh: it flexes as the thigh swings forward
            # from behind, peaks near the vertical and extends as the thigh reaches forward. The
            # thigh's most forward angle so far indexes the curve, so that the landing leg's
            # retraction does not flex the knee again.
            thigh = qpos[ids[I_HIP_Y_QADR + side]] - pitch
            reach = thigh if thigh > s[S_THIGH_REACH + side] else s[S_THIGH_REACH + side]
            s[S_THIGH_REACH + side] = reach
            d = reach - p[P_KNEE_THIGH_PEAK_RAD]
            width = p[P_KNEE_THIGH_BACK_RAD] if d < 0.0 else p[P_KNEE_THIGH_FRONT_RAD]
            bump = math.exp(-0.5 * (d / width) ** 2)
            land, tuck = p[P_SWING_KNEE_LAND_RAD], p[P_SWING_KNEE_TUCK_RAD]
            w_thigh = p[P_KNEE_THIGH_WEIGHT]
            ctrl[kn] = (1.0 - w_thigh) * ctrl[kn] + w_thigh * (land + (tuck - land) * bump)
        # The phase is defined from the first right touchdown on (before it, no blend).
        if ids[I_HAS_KNEE_REFS] > 0 and s[S_CYCLE_COUNT] >= 0:
            w_knee = p[P_KNEE_REFERENCE_SWING] if st == SWING else p[P_KNEE_REFERENCE_STANCE]
            gain = p[P_KNEE_REF_GAIN]
            ramp = p[P_KNEE_REF_RAMP_CYCLES]
            if ramp > 0.0 and cycle_u < ramp:
                frac_ramp = cycle_u / ramp
                gain = p[P_KNEE_REF_START_GAIN] + (gain - p[P_KNEE_REF_START_GAIN]) * frac_ramp
                if st == SWING:
                    w0 = p[P_KNEE_REF_START_WEIGHT]
                    w_knee = w0 + (w_knee - w0) * frac_ramp
            if w_knee > 0.0:
                n = knee_curves.shape[1]
                x_ref = ((cycle_u + p[P_KNEE_LEAD_CYCLES]) % 1.0) * n
                k_ref = int(x_ref)
                f_ref = x_ref - k_ref
                value = (knee_curves[side, k_ref % n] * (1.0 - f_ref)
                         + knee_curves[side, (k_ref + 1) % n] * f_ref)
                mean = f[F_KNEE_MEANS + side]
                target = mean + gain * (value - mean) + p[P_KNEE_REF_OFFSET_RAD]
                ctrl[kn] = (1.0 - w_knee) * ctrl[kn] + w_knee * target

    s[S_TORQUE_MODE] = 0.0
    s[S_TORQUE_MODE + 1] = 0.0
    if n_stance > 0:
        _stance_hip_torque(s, p, ids, f, ctrl, xaxis, actuator_force, n_stance,
                           xm0, xm1, xm2, xm3, xm4, xm5, xm6, xm7, xm8,
                           w_world0, w_world1, w_world2)
    return events


@njit(cache=True)
def _stance_hip_torque(s: np.ndarray, p: np.ndarray, ids: np.ndarray, f: np.ndarray,
                       ctrl: np.ndarray, xaxis: np.ndarray, actuator_force: np.ndarray,
                       n_stance: int, r00: float, r01: float, r02: float, r10: float, r11: float,
                       r12: float, r20: float, r21: float, r22: float, w0: float, w1: float,
                       w2: float) -> None:
    """The stance hips' torques into ctrl (SIMBICON's stance-hip rule in 3D; their servos are in
    torque mode): the pelvis attitude PD, less the swing hip's torque on the pelvis."""
    c, sn = math.cos(s[S_HEADING]), math.sin(s[S_HEADING])
    cl, sl = f[F_LEAN_COS], f[F_LEAN_SIN]
    # Desired pelvis orientation Rz(heading) Ry(lean), rows.
    d00, d01, d02 = c * cl, -sn, c * sl
    d10, d11, d12 = sn * cl, c, sn * sl
    d20, d21, d22 = -sl, 0.0, cl
    # E = Rd R^T; the rotation vector of E (world frame) is the attitude error.
    e00 = 0 + d00 * r00 + d01 * r01 + d02 * r02
    e01 = 0 + d00 * r10 + d01 * r11 + d02 * r12
    e02 = 0 + d00 * r20 + d01 * r21 + d02 * r22
    e10 = 0 + d10 * r00 + d11 * r01 + d12 * r02
    e11 = 0 + d10 * r10 + d11 * r11 + d12 * r12
    e12 = 0 + d10 * r20 + d11 * r21 + d12 * r22
    e20 = 0 + d20 * r00 + d21 * r01 + d22 * r02
    e21 = 0 + d20 * r10 + d21 * r11 + d22 * r12
    e22 = 0 + d20 * r20 + d21 * r21 + d22 * r22
    v0, v1, v2 = 0.5 * (e21 - e12), 0.5 * (e02 - e20), 0.5 * (e10 - e01)
    sin_a = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    if sin_a > 1e-9:
        k = math.atan2(sin_a, 0.5 * (e00 + e11 + e22 - 1.0)) / sin_a
        v0, v1, v2 = k * v0, k * v1, k * v2
    # Gains in the heading frame (x roll, y pitch, z yaw): rotate by -heading about z.
    ex, ey, ez = c * v0 + sn * v1, -sn * v0 + c * v1, v2
    wx, wy, wz = c * w0 + sn * w1, -sn * w0 + c * w1, w2
    tx = p[P_TORSO_KP_ROLL] * ex - p[P_TORSO_KD_ROLL] * wx
    ty = p[P_TORSO_KP_PITCH] * ey - p[P_TORSO_KD_PITCH] * wy
    t0, t1 = c * tx - sn * ty, sn * tx + c * ty
    t2 = p[P_TORSO_KP_YAW] * ez - p[P_TORSO_KD_YAW] * wz
    # The swing hip's torque acts on the pelvis too: the stance hip supplies the remainder.
    for sw in range(2):
        if s[S_STATE + sw] != SWING:
            continue
        legs = I_LEG_ACTS + 5 * sw
        joints = I_HIP_JIDS + 3 * sw
        # The three hinges (z, x, y) one after the other, each torque along its axis.
        for h in range(3):
            force = actuator_force[ids[legs + h]]
            j = ids[joints + h]
            t0 = t0 + force * xaxis[j, 0]
            t1 = t1 + force * xaxis[j, 1]
            t2 = t2 + force * xaxis[j, 2]
    share = -1.0 / n_stance
    b0, b1, b2 = share * t0, share * t1, share * t2
    for side in range(2):
        if s[S_STATE + side] == SWING:
            continue
        # The hip torque tau on the thigh pushes the pelvis with -sum(tau_j a_j): solve
        # sum(tau_j a_j) = b for the three hinges by Cramer's rule.
        joints = I_HIP_JIDS + 3 * side
        ja, jc, je = ids[joints], ids[joints + 1], ids[joints + 2]
        a0, a1, a2 = xaxis[ja, 0], xaxis[ja, 1], xaxis[ja, 2]
        c0, c1, c2 = xaxis[jc, 0], xaxis[jc, 1], xaxis[jc, 2]
        g0, g1, g2 = xaxis[je, 0], xaxis[je, 1], xaxis[je, 2]
        x0, x1, x2 = c1 * g2 - c2 * g1, c2 * g0 - c0 * g2, c0 * g1 - c1 * g0  # c x g
        y0, y1, y2 = g1 * a2 - g2 * a1, g2 * a0 - g0 * a2, g0 * a1 - g1 * a0  # g x a
        z0, z1, z2 = a1 * c2 - a2 * c1, a2 * c0 - a0 * c2, a0 * c1 - a1 * c0  # a x c
        det = a0 * x0 + a1 * x1 + a2 * x2
        legs = I_LEG_ACTS + 5 * side
        hz, hx, hy = ids[legs], ids[legs + 1], ids[legs + 2]
        if abs(det) < 1e-9:
            ctrl[hz] = 0.0
            ctrl[hx] = 0.0
            ctrl[hy] = 0.0
        else:
            ctrl[hz] = (b0 * x0 + b1 * x1 + b2 * x2) / det
            ctrl[hx] = (b0 * y0 + b1 * y1 + b2 * y2) / det
            ctrl[hy] = (b0 * z0 + b1 * z1 + b2 * z2) / det
        s[S_TORQUE_MODE + side] = 1.0
