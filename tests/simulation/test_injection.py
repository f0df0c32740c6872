"""Sensor and torque injection: tau_p = -k theta_p reproduces sensor injection (so the comparison
is about waveforms), and the comparison's measures (jerk, RMS deviation, matching)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from research.injection_compare import (
    match_amplitude,
    mean_squared_jerk,
    phase_aligned_rms,
    phase_profile,
)
from simulation.limits.search import StabilityError
from simulation.limits.trials import reference_gain_nm_per_rad

ARM = ("shoulder_l_x", "shoulder_l_y", "shoulder_l_z", "elbow_l_y",
       "shoulder_r_x", "shoulder_r_y", "shoulder_r_z", "elbow_r_y")  # fmt: skip


class _Wave:
    """theta_p(t) (rad) per arm DOF: a different sine per DOF; or -k theta_p as a torque."""

    def __init__(self, injection: str, amplitude_rad: float = 0.3, as_torque: bool = False):
        self.injection = injection
        self.dofs = ARM
        self.amplitude = amplitude_rad
        self.k = np.array([reference_gain_nm_per_rad(d) for d in ARM]) if as_torque else None

    def __call__(self, t_s: float, cycle_u: float) -> np.ndarray:
        if t_s < 0:
            return np.zeros(len(ARM))
        theta = (
            0.5
            * self.amplitude
            * np.sin(2 * np.pi * (1.3 + 0.4 * np.arange(len(ARM))) * t_s + np.arange(len(ARM)))
        )
        return theta if self.k is None else -self.k * theta


def _run(perturbation, gains: list | None = None, rate: str = "control"):
    from simulation.runner.simulate import simulate

    hook = None
    if gains is not None:

        def hook(model, data):
            gains.append(model.actuator_gainprm[[model.actuator(d).id for d in ARM], 0].copy())

    return simulate(
        "male",
        duration_s=0.5,
        warmup_s=0.2,
        rng=np.random.default_rng(7),
        perturbation=perturbation,
        step_hook=hook,
        perturbation_rate=rate,
    )


def test_torque_minus_k_theta_reproduces_sensor_injection_to_1e_9():
    gains: list = []
    sensor = _run(_Wave("sensor"), gains)
    torque = _run(_Wave("torque", as_torque=True))
    # The arm servos keep their default gain k in every state: the conversion uses the right k.
    expected = np.array([reference_gain_nm_per_rad(d) for d in ARM])
    assert np.all(np.array(gains) == expected)
    assert sensor.n_steps == torque.n_steps
    assert np.max(np.abs(sensor.qpos - torque.qpos)) < 1e-9
    assert np.max(np.abs(sensor.qvel - torque.qvel)) < 1e-9
    # The check can fail: without the -k factor (a torque of theta_p N m) the run differs.
    plain = _run(_Wave("torque", as_torque=False))
    assert np.max(np.abs(plain.qpos[-1] - sensor.qpos[-1])) > 1e-4
    # And the perturbation does act on the arms (the runs are not all the unperturbed one).
    none = _run(None)
    assert np.max(np.abs(none.qpos[-1] - sensor.qpos[-1])) > 1e-4


def test_mean_squared_jerk_of_a_cubic_is_its_constant_third_derivative():
    dt = 0.01
    t = np.arange(50) * dt
    a = np.stack([2.0 * t**3, -0.5 * t**3 + t], axis=1)  # jerk 12 and -3
    assert mean_squared_jerk(a, dt) == pytest.approx((144 + 9) / 2, rel=1e-6)
    assert mean_squared_jerk(np.stack([t, t], axis=1), dt) == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(StabilityError, match="angles_rad"):
        mean_squared_jerk(np.zeros((3, 2)), dt)


def test_phase_aligned_deviation_ignores_drift_in_time_and_sees_noise():
    t = np.arange(0, 10, 1 / 900)
    u = t / 0.7
    swing = np.stack([0.5 * np.sin(2 * np.pi * u), 1.4 + 0.1 * np.cos(2 * np.pi * u)], axis=1)
    profile = phase_profile(u, swing)
    # The same swing with its gait running 3% slower: far off in time, on the profile in phase.
    u_slow = t / 0.721
    slow = np.stack(
        [0.5 * np.sin(2 * np.pi * u_slow), 1.4 + 0.1 * np.cos(2 * np.pi * u_slow)], axis=1
    )
    assert np.sqrt(np.mean((slow - swing) ** 2)) > 0.1
    assert phase_aligned_rms(u_slow, slow, profile) < 0.01
    noisy = slow + np.random.default_rng(0).uniform(-0.1, 0.1, size=slow.shape)
    assert phase_aligned_rms(u_slow, noisy, profile) == pytest.approx(0.1 / np.sqrt(3), rel=0.1)


def test_match_amplitude_on_a_monotone_deviation_with_falls_above():
    def deviation(amp: float) -> float:
        return math.inf if amp > 50.0 else 0.002 * amp**0.8

    target = 0.002 * 7.0**0.8
    amp, dev = match_amplitude(deviation, target, lo=0.1, hi=1000.0, rel_tol=0.01)
    assert abs(dev / target - 1) <= 0.01 and amp == pytest.approx(7.0, rel=0.02)
    with pytest.raises(StabilityError, match="match"):
        match_amplitude(lambda a: 1e-6 * a, 1.0, lo=0.1, hi=10.0)


class _Counting(_Wave):
    """_Wave that records the times it is called at (after the warm-up)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.times: list[float] = []

    def __call__(self, t_s: float, cycle_u: float) -> np.ndarray:
        if t_s >= 0:
            self.times.append(t_s)
        return super().__call__(t_s, cycle_u)


def test_physics_rate_evaluates_the_perturbation_before_every_physics_step():
    from simulation.bodies.humanoid import TIMESTEP_S
    from simulation.runner.simulate import load_params

    every = load_params("male").controller.control_every_steps
    per_step = _Counting("torque", as_torque=True)
    physics = _run(per_step, rate="physics")
    held = _Counting("torque", as_torque=True)
    control = _run(held, rate="control")
    steps = round(0.5 / TIMESTEP_S)
    # Every physics step after the warm-up (the last recorded state is not stepped from).
    assert len(per_step.times) == steps
    assert np.allclose(np.diff(per_step.times), TIMESTEP_S)
    assert len(held.times) == steps // every + 1
    # A waveform that changes within a control period gives a different run when evaluated
    # every step than when held, so the option does something.
    assert np.max(np.abs(physics.qpos[-1] - control.qpos[-1])) > 1e-6


def test_physics_rate_torque_minus_k_theta_still_reproduces_sensor_injection():
    sensor = _run(_Wave("sensor"), rate="physics")
    torque = _run(_Wave("torque", as_torque=True), rate="physics")
    assert np.max(np.abs(sensor.qpos - torque.qpos)) < 1e-9


def test_unknown_perturbation_rate_is_refused():
    from simulation.runner.simulate import SimulationError

    with pytest.raises(SimulationError, match="perturbation_rate must be 'control' or 'physics'"):
        _run(_Wave("sensor"), rate="video")
