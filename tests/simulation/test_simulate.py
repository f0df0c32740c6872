"""simulate(): reproducibility, no external help, the fall criteria, the Trajectory interface."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from simulation.bodies import RUNNERS, TIMESTEP_S
from simulation.dofs import DOF_NAMES
from simulation.simulate import (
    MujocoVersionError,
    SimulationError,
    load_params,
    params_path,
    simulate,
)


@pytest.mark.parametrize("runner", RUNNERS)
def test_bit_identical_for_identical_inputs(runner):
    a = simulate(runner, duration_s=0.5, warmup_s=0.5, rng=np.random.default_rng(11))
    b = simulate(runner, duration_s=0.5, warmup_s=0.5, rng=np.random.default_rng(11))
    c = simulate(runner, duration_s=0.5, warmup_s=0.5, rng=np.random.default_rng(12))
    assert a.qpos.tobytes() == b.qpos.tobytes()
    assert a.qvel.tobytes() == b.qvel.tobytes()
    assert a.qpos[:50].tobytes() != c.qpos[:50].tobytes()


@pytest.mark.parametrize("runner", RUNNERS)
def test_no_external_help_on_any_step(runner):
    checked = []

    def hook(model: mujoco.MjModel, data: mujoco.MjData) -> None:
        assert not data.xfrc_applied.any()
        assert not data.qfrc_applied.any()
        if not checked:
            assert model.neq == 0
            assert not model.body_gravcomp.any()
            assert tuple(model.opt.gravity) == (0.0, 0.0, -9.81)
            free = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
            assert len(free) == 1
            assert all(model.actuator_trnid[a, 0] != free[0] for a in range(model.nu))
            assert all(model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
                       for a in range(model.nu))  # fmt: skip
        checked.append(1)

    tr = simulate(
        runner, duration_s=1.0, warmup_s=0.0, rng=np.random.default_rng(0), step_hook=hook
    )
    assert len(checked) == tr.n_steps - 1


def test_trajectory_rates_and_video_motion():
    tr = simulate("male", duration_s=1.0, warmup_s=0.5, rng=np.random.default_rng(3))
    assert tr.times_s[0] == pytest.approx(-0.5)
    assert np.isclose(np.diff(tr.times_s), TIMESTEP_S).all()
    motion = tr.video_motion(30.0)
    recorded = int(np.sum(tr.times_s >= -1e-9))
    # 30 physics steps per frame, from t = 0; a fall ends the record early.
    assert motion.n_frames == (31 if not tr.fell else len(range(0, recorded, 30)))
    assert motion.dof_names == DOF_NAMES
    if motion.n_frames:
        assert motion.times_s[0] == pytest.approx(0.0, abs=1e-12)
        assert 0 <= motion.cycle_u[0] < 1 and np.all(np.diff(motion.cycle_u) >= 0)
        np.testing.assert_array_equal(tr.qpos_at_video_rate(30.0)[:, 0], motion.root_pos_m[:, 0])
    if motion.n_frames > 1:
        np.testing.assert_allclose(np.diff(motion.times_s), 1 / 30, atol=1e-12)
    assert tr.physics_motion.n_frames == recorded
    with pytest.raises(SimulationError, match="fps"):
        tr.video_motion(29.0)
    assert tr.model().nu == len(DOF_NAMES)


def test_initial_state_is_jittered_within_bounds():
    a = simulate("male", duration_s=TIMESTEP_S, warmup_s=0.0, rng=np.random.default_rng(1))
    b = simulate("male", duration_s=TIMESTEP_S, warmup_s=0.0, rng=np.random.default_rng(2))
    diff = np.abs(a.angles_rad()[0] - b.angles_rad()[0])
    assert diff.max() <= 0.04 + 1e-12 and diff.max() > 0
    assert np.abs(a.qvel[0, :3] - b.qvel[0, :3]).max() <= 0.2 + 1e-12


def test_falls_are_detected_and_stop_the_run():
    from simulation.controller import ControllerParams

    # No torso control, no placement: the body collapses.
    limp = ControllerParams(torso_kp_pitch=0, torso_kd_pitch=0, torso_kp_roll=0, torso_kd_roll=0,
                            load_knee_kp=5, thrust_knee_kp=5, swing_hip_kp=5)  # fmt: skip
    tr = simulate("male", duration_s=5.0, warmup_s=0.0, rng=np.random.default_rng(0), params=limp)
    assert tr.fell and tr.fall_reason
    assert tr.fell_at_s is not None and tr.fell_at_s < 5.0
    assert tr.times_s[-1] == pytest.approx(tr.fell_at_s)


def test_other_mujoco_version_is_refused(tmp_path):
    text = params_path("male").read_text()
    bad = tmp_path / "male.toml"
    bad.write_text(text.replace(f'mujoco_version = "{mujoco.__version__}"',
                                'mujoco_version = "3.1.0"'))  # fmt: skip
    with pytest.raises(MujocoVersionError, match="3.1.0"):
        load_params("male", bad)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"duration_s": -1.0}, "duration_s"),
        ({"duration_s": math.nan}, "duration_s"),
        ({"duration_s": 1.0, "warmup_s": -2.0}, "warmup_s"),
        ({"duration_s": 1.0, "command_speed_m_s": 40.0}, "command_speed_m_s"),
    ],
)
def test_bad_arguments_name_the_parameter(kwargs, match):
    with pytest.raises(SimulationError, match=match):
        simulate("male", rng=np.random.default_rng(0), **kwargs)


def test_unknown_runner():
    with pytest.raises(ValueError, match="runner"):
        simulate("robot", duration_s=1.0, rng=np.random.default_rng(0))
