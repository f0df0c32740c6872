"""The controller: arm swing in opposition, the gait phase, the perturbation channels."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from simulation.core.dofs import ARM_NOISE_DOFS
from simulation.runner.controller import ControllerParams, arm_targets_rad
from simulation.runner.simulate import ARM_DESIRED_DOFS, simulate


def test_arm_targets_oppose_legs_and_each_other():
    p = ControllerParams()
    at0 = arm_targets_rad(p, 0.0)
    at_half = arm_targets_rad(p, 0.5)
    # Right touch-down (u = 0): right thigh forward, so the right arm is back, the left forward.
    assert at0["shoulder_r_y"] < at0["shoulder_l_y"]
    assert at_half["shoulder_r_y"] > at_half["shoulder_l_y"]
    assert at0["shoulder_r_y"] - at_half["shoulder_r_y"] == pytest.approx(
        -2 * p.shoulder_swing_amp_rad
    )


def test_unknown_parameter_is_named():
    with pytest.raises(ValueError, match="no_such_gain"):
        ControllerParams.from_dict({"no_such_gain": 1.0})


class _Constant:
    def __init__(self, injection: str, value: float) -> None:
        self.injection = injection
        self.dofs = ARM_NOISE_DOFS
        self.value = value
        self.calls: list[float] = []

    def __call__(self, t_s: float, cycle_u: float) -> np.ndarray:
        self.calls.append(t_s)
        return np.full(len(self.dofs), self.value if t_s >= 0 else 0.0)


def test_sensor_perturbation_shifts_the_servo_reference():
    kw = dict(duration_s=0.3, warmup_s=0.2, record_arm_desired=True)
    clean = simulate("male", rng=np.random.default_rng(4), **kw)
    pert = _Constant("sensor", 0.1)
    noisy = simulate("male", rng=np.random.default_rng(4), perturbation=pert, **kw)
    assert min(pert.calls) < 0 <= max(pert.calls)
    warm = clean.times_s < 0
    # Identical during the warm-up, different after it.
    np.testing.assert_array_equal(clean.qpos[warm], noisy.qpos[warm])
    n = min(clean.n_steps, noisy.n_steps)
    j = ARM_DESIRED_DOFS.index("shoulder_r_y")
    after = clean.times_s[:n] >= 0.01
    assert not np.allclose(clean.qpos[:n][after], noisy.qpos[:n][after])
    # The recorded desired angle is the controller's nominal: the noise only enters the servo.
    assert np.isfinite(noisy.arm_desired_rad[:, j]).all()


def test_torque_perturbation_is_a_torque():
    kw = dict(duration_s=0.2, warmup_s=0.0)
    a = simulate("male", rng=np.random.default_rng(4), perturbation=_Constant("torque", 5.0), **kw)
    b = simulate("male", rng=np.random.default_rng(4), perturbation=_Constant("torque", 0.0), **kw)
    c = simulate("male", rng=np.random.default_rng(4), **kw)
    assert b.qpos.tobytes() == c.qpos.tobytes()
    assert a.qpos.tobytes() != c.qpos.tobytes()


def test_cycle_u_is_zero_at_right_touchdown():
    tr = simulate("male", duration_s=1.5, warmup_s=0.0, rng=np.random.default_rng(2))
    rights = [t for t, s in tr.touchdowns if s == "r"]
    assert rights, "no right touch-down"
    for t in rights[1:]:
        i = int(np.searchsorted(tr.times_s, t))
        assert tr.cycle_u[i] % 1.0 < 0.02
    assert np.all(np.diff(tr.cycle_u) >= 0)
    assert np.all(tr.cycle_u % 1.0 < 1.0)


def test_thrust_ankle_torque_cap_holds_the_push_below_the_limit():
    import mujoco

    from simulation.bodies.humanoid import torque_limit_nm
    from simulation.runner.simulate import load_params

    limit = torque_limit_nm("female", "ankle_l_y")
    base = load_params("female").controller

    def peak_push(frac: float) -> tuple[float, float]:
        from dataclasses import replace

        seen: list[float] = []
        ranges: list[float] = []

        def hook(model: mujoco.MjModel, data: mujoco.MjData) -> None:
            a = model.actuator("ankle_l_y").id
            ranges.append(float(model.actuator_forcerange[a, 1]))
            seen.append(-float(data.actuator_force[a]))  # plantarflexion is negative

        params = replace(base, thrust_ankle_torque_frac=frac)
        simulate("female", duration_s=1.5, warmup_s=0.5, rng=np.random.default_rng(3),
                 params=params, step_hook=hook)  # fmt: skip
        # The hook sees the force of the step before, made under the range of that step.
        pushes = [f for r, f in zip(ranges[:-1], seen[1:], strict=True)
                  if r < limit or frac == 1.0]  # fmt: skip
        return max(pushes), min(ranges)

    free_push, free_range = peak_push(1.0)
    capped_push, capped_range = peak_push(0.8)
    assert free_range == pytest.approx(limit) and free_push == pytest.approx(limit)
    assert capped_range == pytest.approx(0.8 * limit)
    # The force is computed before the step, under the range written at the last control step.
    assert capped_push == pytest.approx(0.8 * limit) and capped_push < free_push


@pytest.mark.parametrize("runner", ["male", "female"])
def test_a_warm_up_does_not_change_the_control(runner):
    # simulate() starts a run with a warm-up at t = -warmup_s: the controller must act on
    # differences of times only. It once took a negative take-off time for "never took off",
    # so during a warm-up the swing leg never tucked on time and the gait was another one.
    warm = simulate(runner, duration_s=1.0, warmup_s=2.0, rng=np.random.default_rng(3))
    cold = simulate(runner, duration_s=3.0, warmup_s=0.0, rng=np.random.default_rng(3))
    assert not warm.fell and not cold.fell
    n = min(warm.n_steps, cold.n_steps)
    # Only the rounding of the shifted clock differs (measured: under 1e-12 m or rad).
    np.testing.assert_allclose(warm.qpos[:n], cold.qpos[:n], rtol=0, atol=1e-9)
    assert [s for _, s in warm.touchdowns] == [s for _, s in cold.touchdowns]


def test_thrust_ankle_cap_waits_for_its_delay():
    import mujoco

    from simulation.bodies.humanoid import TIMESTEP_S, torque_limit_nm
    from simulation.runner.simulate import load_params

    limit = torque_limit_nm("female", "ankle_l_y")
    base = load_params("female").controller
    from dataclasses import replace

    params = replace(base, thrust_ankle_torque_frac=0.8, thrust_ankle_cap_delay_s=0.8)
    ranges: list[float] = []

    def hook(model: mujoco.MjModel, data: mujoco.MjData) -> None:
        ranges.append(float(model.actuator_forcerange[model.actuator("ankle_l_y").id, 1]))

    # With a warm-up, the delay counts from the start of the run, not from t = 0.
    simulate("female", duration_s=1.0, warmup_s=0.5, rng=np.random.default_rng(3),
             params=params, step_hook=hook)  # fmt: skip
    since_start_s = np.arange(len(ranges)) * TIMESTEP_S
    early = np.array(ranges)[since_start_s < 0.8]
    late = np.array(ranges)[since_start_s >= 0.8]
    assert early.min() == pytest.approx(limit)  # no cap before the delay, though legs thrust
    assert late.min() == pytest.approx(0.8 * limit)  # capped in thrust after it
    assert late.max() == pytest.approx(limit)  # and only in thrust


def test_backswing_holds_the_trailing_hip_back_after_take_off():
    import mujoco

    from simulation.bodies.humanoid import TIMESTEP_S
    from simulation.runner.simulate import load_params

    base = load_params("female").controller
    # hip_frame_weight 0: the swing-hip target is phi + lean_rad exactly, phi the back-swing's.
    params = replace(base, hip_frame_weight=0.0, backswing_s=0.06, backswing_hip_rad=-0.35,
                     backswing_kp=777.0, backswing_kd=33.0)  # fmt: skip
    rows: list[tuple[float, float, float, float]] = []

    def hook(model: mujoco.MjModel, data: mujoco.MjData) -> None:
        a = model.actuator("hip_l_y").id
        touch = data.sensordata[model.sensor_adr[model.sensor("touch_l").id]]
        rows.append((float(model.actuator_gainprm[a, 0]), float(-model.actuator_biasprm[a, 2]),
                     float(data.ctrl[a]), float(touch)))  # fmt: skip

    simulate("female", duration_s=1.5, warmup_s=0.0, rng=np.random.default_rng(3), params=params,
             step_hook=hook)  # fmt: skip
    kp, kd, ctrl, touch = (np.array(c) for c in zip(*rows, strict=True))
    inside = kp == 777.0
    assert inside.any(), "no back-swing after any left take-off"
    assert np.all(kd[inside] == 33.0)
    np.testing.assert_allclose(ctrl[inside], -0.35 + params.lean_rad, atol=1e-12)
    # Each back-swing starts at a take-off (the foot just left the ground) and lasts backswing_s,
    # to within one control period.
    edges = np.diff(np.concatenate([[0], inside.astype(int), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    assert len(starts) >= 2
    period = params.control_every_steps
    # The run starts just after a left take-off: its first back-swing starts at once.
    assert starts[0] <= params.control_every_steps
    for s in starts[1:]:
        assert touch[s] < params.touch_threshold_n
        assert touch[max(0, s - 2 * period):s].max() > params.touch_threshold_n
    for s, e in zip(starts[1:], ends[1:], strict=True):
        if e == len(inside):
            continue  # cut by the end of the run
        assert abs((e - s) * TIMESTEP_S - 0.06) <= period * TIMESTEP_S + 1e-9


def test_backswing_needs_a_duration():
    from simulation.runner.simulate import load_params

    assert ControllerParams().backswing_s == 0.0
    male = replace(load_params("male").controller, backswing_s=0.0)
    plain = simulate("male", duration_s=0.5, warmup_s=0.0, rng=np.random.default_rng(5),
                     params=male)  # fmt: skip
    # Its gains and angle alone change nothing: without a duration there is no back-swing.
    idle = replace(male, backswing_kp=777.0, backswing_kd=33.0, backswing_hip_rad=-0.6)
    same = simulate("male", duration_s=0.5, warmup_s=0.0, rng=np.random.default_rng(5),
                    params=idle)  # fmt: skip
    np.testing.assert_array_equal(plain.qpos, same.qpos)


def _held_still(params: ControllerParams, v_fwd_m_s: float, steps: int) -> list[float]:
    """A controller stepped `steps` times on a body held at one state moving at v_fwd_m_s:
    the placement integral after each step."""
    import mujoco

    from simulation.bodies.humanoid import build_spec
    from simulation.runner.controller import Controller
    from simulation.runner.simulate import initial_state

    model = build_spec("female").compile()
    data = mujoco.MjData(model)
    initial_state(model, data, params, params.speed_m_s, np.random.default_rng(0))
    data.qvel[0:3] = [v_fwd_m_s, 0.0, 0.0]
    data.qpos[1] = 0.0  # on the track: heading 0, so v_fwd is qvel[0]
    mujoco.mj_forward(model, data)
    ctrl = Controller("female", model, params)
    out = []
    for k in range(steps):
        ctrl.step(model, data, k * ctrl.dt_s)
        out.append(ctrl.placement_int_m)
    return out


def test_speed_integral_accumulates_the_speed_error_within_its_limit():
    p = replace(ControllerParams(), k_v_int=0.5, k_v_int_limit_m=0.03)
    fast = _held_still(p, p.speed_m_s + 1.0, 200)
    slow = _held_still(p, p.speed_m_s - 1.0, 200)
    dt = p.control_every_steps / 900.0
    # Each period adds k_v_int * (v - v_d) * dt metres, until the limit holds it.
    assert fast[0] == pytest.approx(0.5 * 1.0 * dt)
    assert fast[9] == pytest.approx(10 * 0.5 * 1.0 * dt)
    assert slow[9] == pytest.approx(-10 * 0.5 * 1.0 * dt)
    assert max(fast) == pytest.approx(0.03) and fast[-1] == pytest.approx(0.03)
    assert min(slow) == pytest.approx(-0.03) and slow[-1] == pytest.approx(-0.03)
    assert all(b >= a for a, b in zip(fast, fast[1:], strict=False))
    # Off by default, and then it never moves.
    assert ControllerParams().k_v_int == 0.0
    assert set(_held_still(ControllerParams(), 5.0, 20)) == {0.0}


def test_speed_integral_moves_the_landing_foot_forward_when_too_fast():
    import math

    import mujoco

    from simulation.bodies.humanoid import build_spec, geometry
    from simulation.runner.controller import Controller
    from simulation.runner.simulate import initial_state

    geo = geometry("female")
    leg_m = geo.thigh_m + geo.shank_m
    targets = {}
    for k in (0.0, 0.5):
        p = replace(ControllerParams(), k_v_int=k, k_v_int_limit_m=0.04, hip_frame_weight=0.0)
        model = build_spec("female").compile()
        data = mujoco.MjData(model)
        initial_state(model, data, p, p.speed_m_s, np.random.default_rng(0))
        data.qvel[0:3] = [p.speed_m_s + 0.5, 0.0, 0.0]
        data.qpos[1] = 0.0
        mujoco.mj_forward(model, data)
        c = Controller("female", model, p)
        for n in range(300):
            c.step(model, data, n * c.dt_s)
        # In the initial flight the right leg lands next: its hip target is the placement angle
        # (plus the retraction overshoot while the other foot is down; it is not here).
        assert c.next_leg == "r" and c.state == {"l": 0, "r": 0}
        targets[k] = (float(data.ctrl[model.actuator("hip_r_y").id]), c.placement_int_m)
    (plain, i0), (integral, i1) = targets[0.0], targets[0.5]
    assert i0 == 0.0 and i1 == pytest.approx(0.04)
    x_plain = math.sin(plain - ControllerParams().lean_rad) * leg_m
    x_int = math.sin(integral - ControllerParams().lean_rad) * leg_m
    assert x_int - x_plain == pytest.approx(0.04, abs=1e-9)


def test_backswing_knee_and_ankle_gains_hold_only_during_the_back_swing():
    import mujoco

    from simulation.runner.simulate import load_params

    base = load_params("female").controller
    params = replace(base, backswing_s=0.05, backswing_kp=1.5, backswing_kd=3.0,
                     backswing_knee_kp=7.0, backswing_knee_kd=2.5,
                     backswing_ankle_kp=21.0)  # fmt: skip
    rows: list[tuple[float, float, float, float, float]] = []

    def hook(model: mujoco.MjModel, data: mujoco.MjData) -> None:
        hip, knee, ankle = (model.actuator(f"{j}_l_y").id for j in ("hip", "knee", "ankle"))
        touch = data.sensordata[model.sensor_adr[model.sensor("touch_l").id]]
        rows.append((float(model.actuator_gainprm[hip, 0]), float(model.actuator_gainprm[knee, 0]),
                     float(-model.actuator_biasprm[knee, 2]),
                     float(model.actuator_gainprm[ankle, 0]), float(touch)))  # fmt: skip

    simulate("female", duration_s=1.5, warmup_s=0.0, rng=np.random.default_rng(3), params=params,
             step_hook=hook)  # fmt: skip
    hip_kp, knee_kp, knee_kd, ankle_kp, touch = (np.array(c) for c in zip(*rows, strict=True))
    inside = hip_kp == 1.5
    assert inside.sum() >= 2 * round(0.05 * 900) - 2 * params.control_every_steps
    np.testing.assert_array_equal(knee_kp[inside], 7.0)
    np.testing.assert_array_equal(knee_kd[inside], 2.5)
    np.testing.assert_array_equal(ankle_kp[inside], 21.0)
    # Outside it the knee and ankle have their usual gains (never the back-swing's).
    assert not np.any(knee_kp[~inside] == 7.0) and not np.any(ankle_kp[~inside] == 21.0)
    starts = np.flatnonzero(np.diff(inside.astype(int)) == 1) + 1
    assert len(starts) >= 2 and np.all(touch[starts] < params.touch_threshold_n)


def test_shoulder_x_swings_in_phase_with_shoulder_y_when_asked():
    p = ControllerParams()
    assert p.shoulder_abduction_swing_amp_rad == 0.0
    u = np.linspace(0.0, 1.0, 50, endpoint=False)
    flat = [arm_targets_rad(p, x) for x in u]
    assert {t["shoulder_r_x"] for t in flat} == {p.shoulder_abduction_rad}
    swing = replace(p, shoulder_abduction_swing_amp_rad=0.1)
    for side in "lr":
        x = np.array([arm_targets_rad(swing, v)[f"shoulder_{side}_x"] for v in u])
        y = np.array([arm_targets_rad(swing, v)[f"shoulder_{side}_y"] for v in u])
        assert np.ptp(x) == pytest.approx(0.2)
        assert x.mean() == pytest.approx(p.shoulder_abduction_rad)
        assert np.corrcoef(x, y)[0, 1] == pytest.approx(1.0)
    # The controller writes the same targets (the recorded desired angles).
    from simulation.runner.simulate import load_params

    # The sinusoidal swing alone (the male's params blend in the clips' arm cycle).
    male = replace(load_params("male").controller, shoulder_abduction_swing_amp_rad=0.1,
                   arm_reference=0.0)  # fmt: skip
    tr = simulate("male", duration_s=1.0, warmup_s=0.0, rng=np.random.default_rng(2), params=male,
                  record_arm_desired=True)  # fmt: skip
    xr = tr.arm_desired_rad[:, ARM_DESIRED_DOFS.index("shoulder_r_x")]
    yr = tr.arm_desired_rad[:, ARM_DESIRED_DOFS.index("shoulder_r_y")]
    expected = [arm_targets_rad(male, u % 1.0)["shoulder_r_x"] for u in tr.cycle_u]
    np.testing.assert_allclose(xr, expected, atol=1e-12)
    assert np.ptp(xr) > 0.15 and np.corrcoef(xr, yr)[0, 1] > 0.99


def test_arm_reference_follows_the_clips_cycle_and_blends_with_the_sinusoids():
    from simulation.runner.reference import load_reference

    ref = load_reference()
    sine = ControllerParams()
    full = ControllerParams.from_dict({"arm_reference": 1.0, "arm_lead_cycles": 0.1,
                                       "arm_ref_gain_shoulder_y": 0.8,
                                       "arm_ref_offset_elbow_rad": 0.2})  # fmt: skip
    half = replace(full, arm_reference=0.5)
    for u in (0.0, 0.3, 0.77):
        got = arm_targets_rad(full, u)
        # Shoulder z moves with the clips (the sinusoids hold it).
        assert got["shoulder_r_z"] == pytest.approx(ref.value("shoulder_r_z", u + 0.1))
        mean = ref.mean("shoulder_l_y")
        assert got["shoulder_l_y"] == pytest.approx(
            mean + 0.8 * (ref.value("shoulder_l_y", u + 0.1) - mean))
        assert got["elbow_r_y"] == pytest.approx(ref.value("elbow_r_y", u + 0.1) + 0.2)
        own, blended = arm_targets_rad(sine, u), arm_targets_rad(half, u)
        for dof in ("shoulder_r_x", "shoulder_l_y", "shoulder_r_z", "elbow_l_y"):
            assert blended[dof] == pytest.approx(0.5 * (own[dof] + got[dof]))


def test_the_controllers_inlined_arm_targets_match_arm_targets_rad():
    p = ControllerParams.from_dict({"arm_reference": 0.7, "arm_lead_cycles": 0.05})
    tr = simulate("male", duration_s=0.4, warmup_s=0.3, rng=np.random.default_rng(2), params=p,
                  record_arm_desired=True)  # fmt: skip
    # Every recorded step holds the targets its control step wrote for its gait phase.
    for k in range(0, tr.n_steps, 7):
        want = arm_targets_rad(p, float(tr.cycle_u[k]) % 1.0)
        got = dict(zip(ARM_DESIRED_DOFS, tr.arm_desired_rad[k], strict=True))
        assert all(got[d] == pytest.approx(want[d], abs=1e-12) for d in ARM_DESIRED_DOFS), k


def _knee_targets(p: ControllerParams, phase_known: bool) -> dict[str, float]:
    """The knee targets one control step writes from the same initial state (both legs in
    flight), with the gait phase defined (2.3 cycles) or not yet (before a right touchdown)."""
    import mujoco

    from simulation.bodies.humanoid import Contact, build_spec
    from simulation.runner.controller import Controller
    from simulation.runner.simulate import initial_state

    model = build_spec("male", Contact()).compile()
    data = mujoco.MjData(model)
    initial_state(model, data, p, p.speed_m_s, np.random.default_rng(0))
    mujoco.mj_forward(model, data)
    ctl = Controller("male", model, p)
    if phase_known:
        ctl.started = True
        ctl.takeoff_at_s = {"l": -0.1, "r": -0.4}
        ctl.cycle_count, ctl.last_right_td_s, ctl.cycle_s = 2, -0.21, 0.7
    ctl.step(model, data, 0.0)
    return {s: float(data.ctrl[ctl.act[f"knee_{s}_y"]]) for s in "lr"}


def test_knee_reference_blends_the_clips_knee_cycle_into_the_swing_target():
    from simulation.runner.reference import load_reference

    ref = load_reference()
    base = ControllerParams()
    full = replace(base, knee_reference_swing=1.0, knee_lead_cycles=0.05, knee_ref_gain=0.8,
                   knee_ref_offset_rad=0.1)  # fmt: skip
    half = replace(full, knee_reference_swing=0.5)
    u = 2.0 + 0.21 / 0.7
    rule, got, blended = (_knee_targets(p, True) for p in (base, full, half))
    for s in "lr":
        mean = ref.mean(f"knee_{s}_y")
        want = mean + 0.8 * (ref.value(f"knee_{s}_y", u + 0.05) - mean) + 0.1
        assert got[s] == pytest.approx(want)
        assert blended[s] == pytest.approx(0.5 * (rule[s] + want))
        assert abs(got[s] - rule[s]) > 0.05  # the reference does change the target
    # Both legs are in swing: the stance weight changes nothing; nor does any weight before
    # the phase is defined.
    assert _knee_targets(replace(base, knee_reference_stance=1.0), True) == rule
    assert _knee_targets(full, False) == _knee_targets(base, False)


def test_knee_reference_ramp_moves_weight_and_gain_from_their_start_values():
    from simulation.runner.reference import load_reference

    ref = load_reference()
    base = ControllerParams()
    full = replace(base, knee_reference_swing=0.9, knee_ref_gain=1.4, knee_ref_offset_rad=0.1)
    ramped = replace(full, knee_ref_ramp_cycles=6.0, knee_ref_start_weight=0.3,
                     knee_ref_start_gain=0.6)  # fmt: skip
    u = 2.0 + 0.21 / 0.7  # the phase _knee_targets sets: 0.383 of the way through the ramp
    frac = u / 6.0
    rule, got = _knee_targets(base, True), _knee_targets(ramped, True)
    for s in "lr":
        mean = ref.mean(f"knee_{s}_y")
        gain = 0.6 + (1.4 - 0.6) * frac
        weight = 0.3 + (0.9 - 0.3) * frac
        target = mean + gain * (ref.value(f"knee_{s}_y", u) - mean) + 0.1
        assert got[s] == pytest.approx((1.0 - weight) * rule[s] + weight * target)
    # Past its end the ramp changes nothing, and a ramp of 0 cycles is none.
    assert _knee_targets(replace(ramped, knee_ref_ramp_cycles=2.0), True) == _knee_targets(
        full, True)
    assert _knee_targets(replace(ramped, knee_ref_ramp_cycles=0.0), True) == _knee_targets(
        full, True)
    assert _knee_targets(ramped, True) != _knee_targets(full, True)


def _landing_step(p: ControllerParams, since_other_touchdown_s: float,
                  last_rule_rad: float | None = None,
                  thigh_reach_rad: float | None = None) -> tuple[float, object]:  # fmt: skip
    """The left (landing) knee's target one control step after a right touch-down
    `since_other_touchdown_s` ago, the left foot airborne for 0.3 s (past its least tuck), its
    rule target at the previous control step `last_rule_rad` (None: none yet), its thigh's most
    forward pitch since take-off `thigh_reach_rad` (None: none yet); and the Controller."""
    import mujoco

    from simulation.bodies.humanoid import Contact, build_spec
    from simulation.runner.controller import Controller
    from simulation.runner.simulate import initial_state

    model = build_spec("male", Contact()).compile()
    data = mujoco.MjData(model)
    initial_state(model, data, p, p.speed_m_s, np.random.default_rng(0))
    mujoco.mj_forward(model, data)
    ctl = Controller("male", model, p)
    ctl.started = True
    ctl.takeoff_at_s = {"l": -0.3, "r": -0.5}
    ctl._on_touchdown("r", -since_other_touchdown_s)
    ctl.knee_rule_rad["l"] = last_rule_rad
    if thigh_reach_rad is not None:
        ctl.thigh_reach_rad["l"] = thigh_reach_rad
    ctl.step(model, data, 0.0)
    return float(data.ctrl[ctl.act["knee_l_y"]]), ctl


def _landing_knee_target(p: ControllerParams, since_other_touchdown_s: float,
                         last_rule_rad: float | None = None) -> float:  # fmt: skip
    return _landing_step(p, since_other_touchdown_s, last_rule_rad)[0]


def test_swing_knee_hold_keeps_the_tuck_after_the_other_foot_lands():
    base = ControllerParams()
    assert base.swing_knee_hold_s == 0.0
    # Off (the default): the landing knee extends as soon as the other foot is down.
    assert _landing_knee_target(base, 0.05) == pytest.approx(base.swing_knee_land_rad)
    held = replace(base, swing_knee_hold_s=0.1)
    assert _landing_knee_target(held, 0.05) == pytest.approx(base.swing_knee_tuck_rad)
    # ... for swing_knee_hold_s from that touch-down, then it extends.
    assert _landing_knee_target(held, 0.12) == pytest.approx(base.swing_knee_land_rad)


def test_swing_knee_ramp_limits_how_fast_the_swing_knee_target_moves():
    from simulation.bodies.humanoid import TIMESTEP_S

    base = replace(ControllerParams(), swing_knee_hold_s=0.1)  # the left knee's rule: the tuck
    assert base.swing_knee_s_per_rad == 0.0
    # Off (the default): the target steps to the tuck whatever it was.
    assert _landing_knee_target(base, 0.05, 0.3) == pytest.approx(base.swing_knee_tuck_rad)
    ramp = replace(base, swing_knee_s_per_rad=0.2)
    dq = base.control_every_steps * TIMESTEP_S / 0.2
    assert _landing_knee_target(ramp, 0.05, 0.3) == pytest.approx(0.3 + dq)
    # ... and down toward the landing extension alike; within reach it is the rule's own.
    assert _landing_knee_target(ramp, 0.12, 1.2) == pytest.approx(1.2 - dq)
    near = base.swing_knee_land_rad + 0.5 * dq
    assert _landing_knee_target(ramp, 0.12, near) == pytest.approx(base.swing_knee_land_rad)
    # No previous target (the first control step): nothing to ramp from.
    assert _landing_knee_target(ramp, 0.05) == pytest.approx(base.swing_knee_tuck_rad)


def _thigh_knee_target(p: ControllerParams, reach_rad: float) -> tuple[float, float]:
    """The landing knee's target 0.05 s after the other foot's touch-down, its thigh's most
    forward pitch since take-off `reach_rad`; and that reach after the step."""
    target, ctl = _landing_step(p, 0.05, thigh_reach_rad=reach_rad)
    return target, ctl.thigh_reach_rad["l"]


def test_thigh_indexed_swing_knee_peaks_at_its_thigh_angle_and_extends_past_it():
    base = ControllerParams()
    assert base.knee_thigh_weight == 0.0
    land, tuck = base.swing_knee_land_rad, base.swing_knee_tuck_rad
    # Off (the default): the rule's target (the landing knee extends).
    assert _thigh_knee_target(base, 0.5)[0] == pytest.approx(land)
    on = replace(base, knee_thigh_weight=1.0, knee_thigh_peak_rad=0.1, knee_thigh_back_rad=0.4,
                 knee_thigh_front_rad=0.1)  # fmt: skip
    # The initial pose's left thigh is behind the vertical: a reach set ahead of it holds.
    target, reach = _thigh_knee_target(on, 0.1)
    assert reach == 0.1 and target == pytest.approx(tuck)
    target, _ = _thigh_knee_target(on, 0.3)  # past the peak: the narrow front side
    assert target == pytest.approx(land + (tuck - land) * math.exp(-0.5 * (0.2 / 0.1) ** 2))
    target, _ = _thigh_knee_target(on, -0.3)  # before it: the wide back side
    assert target == pytest.approx(land + (tuck - land) * math.exp(-0.5 * (0.4 / 0.4) ** 2))
    half, _ = _thigh_knee_target(replace(on, knee_thigh_weight=0.5), 0.3)
    assert half == pytest.approx(0.5 * (land + _thigh_knee_target(on, 0.3)[0]))
    # Just after take-off (no reach yet) the thigh's own pitch is the reach.
    target, reach = _thigh_knee_target(on, -math.pi)
    assert -1.0 < reach < 0.0 and land < target < tuck


def test_the_compiled_steps_parameter_layout_is_the_params_field_order():
    """control_step reads the parameters by index: P_<NAME> must be each field's position."""
    from dataclasses import fields

    from simulation.runner import control_step

    for i, field in enumerate(fields(ControllerParams)):
        assert getattr(control_step, f"P_{field.name.upper()}") == i, field.name
    assert len(fields(ControllerParams)) == 83  # the range the constants unpack


def test_controller_state_reads_and_writes_through_its_views():
    from simulation.bodies.humanoid import build_spec
    from simulation.runner.controller import Controller

    model = build_spec("male").compile()
    ctl = Controller("male", model, ControllerParams())
    assert ctl.state == {"l": 0, "r": 0} and ctl.next_leg == "r" and ctl.cycle_count == -1
    assert ctl.knee_rule_rad["l"] is None
    ctl.knee_rule_rad["l"] = 0.4
    ctl.takeoff_at_s = {"l": -0.3, "r": -0.5}
    assert ctl.knee_rule_rad == {"l": 0.4, "r": None}
    assert ctl.takeoff_at_s["r"] == -0.5 and not ctl.started
    ctl._on_touchdown("r", 0.2)
    assert ctl.touchdowns == [(0.2, "r")] and ctl.state["r"] == 1 and ctl.next_leg == "l"
    assert ctl.cycle_count == 0 and ctl.last_right_td_s == 0.2 and ctl.landing_from_s["l"] == 0.2
