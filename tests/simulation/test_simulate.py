"""simulate(): reproducibility, no external help, the fall criteria, the Trajectory interface."""

from __future__ import annotations

import math
from dataclasses import replace

import mujoco
import numpy as np
import pytest

from research.validate_runners import held_out_seed
from simulation.bodies.humanoid import TIMESTEP_S, geometry
from simulation.core.dofs import DOF_NAMES
from simulation.core.paths import params_path
from simulation.core.vocabulary import RUNNERS
from simulation.noise.injection import NoisePerturbation
from simulation.noise.scaling import scale_table
from simulation.noise.signals import NoiseSpec, knot_phases_from_nominal, unit_signals
from simulation.runner.gait import gait_summary, stances, travel_heading_rad
from simulation.runner.simulate import MujocoVersionError, SimulationError, load_params, simulate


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


@pytest.mark.parametrize("runner", RUNNERS)
def test_bare_controller_params_run_on_the_runners_own_contact(runner):
    from simulation.runner.controller import ControllerParams

    own = load_params(runner)
    bare = simulate(runner, duration_s=TIMESTEP_S, warmup_s=0.0, rng=np.random.default_rng(1),
                    params=ControllerParams.from_dict(own.controller.to_dict()))  # fmt: skip
    filed = simulate(runner, duration_s=TIMESTEP_S, warmup_s=0.0, rng=np.random.default_rng(1))
    assert bare.model_xml == filed.model_xml
    # An explicit contact still wins (the tuner runs its candidates on the start file's).
    other = replace(own.contact, leg_collisions=not own.contact.leg_collisions)
    forced = simulate(runner, duration_s=TIMESTEP_S, warmup_s=0.0, rng=np.random.default_rng(1),
                      params=own.controller, contact=other)  # fmt: skip
    assert forced.model_xml != filed.model_xml


def test_initial_state_is_jittered_within_bounds():
    a = simulate("male", duration_s=TIMESTEP_S, warmup_s=0.0, rng=np.random.default_rng(1))
    b = simulate("male", duration_s=TIMESTEP_S, warmup_s=0.0, rng=np.random.default_rng(2))
    diff = np.abs(a.angles_rad()[0] - b.angles_rad()[0])
    assert diff.max() <= 0.04 + 1e-12 and diff.max() > 0
    assert np.abs(a.qvel[0, :3] - b.qvel[0, :3]).max() <= 0.2 + 1e-12


def test_falls_are_detected_and_stop_the_run():
    from simulation.runner.controller import ControllerParams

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


def test_stances_and_heading_from_synthetic_records():
    dt = 0.01
    t = np.arange(100) * dt
    contact = np.zeros((100, 2), dtype=bool)
    contact[10:30, 0] = True  # left stance 0.10 to 0.29 s
    contact[45:60, 1] = True  # right stance 0.45 to 0.59 s
    force = np.ones(100)
    st = stances(t, contact, force)
    assert [(s.side, s.start_s) for s in st] == [("l", 0.10), ("r", 0.45)]
    assert st[0].end_s == pytest.approx(0.29)
    pos = np.stack([t * 3.0, t * 3.0 * math.tan(0.1), np.zeros_like(t)], axis=1)
    assert travel_heading_rad(t, pos, 0.0) == pytest.approx(0.1, abs=1e-9)


# Issue 6's short targets for every runner (the long ones are in `make validate`): 100 s without
# noise from one held-out seed, and in-phase-sine arm noise of 0.65 rad peak-to-peak on shoulder y
# (other arm DOFs by the runner's own scale table) surviving 10 s on 5 held-out seeds.


@pytest.mark.parametrize("runner", RUNNERS)
def test_runs_100_s_with_flight(runner):
    tr = simulate(runner, duration_s=100.0, rng=np.random.default_rng(held_out_seed(0)))
    assert not tr.fell, f"fell at {tr.fell_at_s} s: {tr.fall_reason}"
    g = gait_summary(tr, geometry(runner).mass_kg, skip_s=0.0)
    assert g.frac_steps_with_flight > 0.95
    assert g.duty_factor < 0.45


@pytest.mark.parametrize("runner", RUNNERS)
def test_in_phase_arm_noise_headroom(runner):
    nominal = simulate(runner, duration_s=10.0, rng=np.random.default_rng(held_out_seed(100)))
    assert not nominal.fell, f"nominal run fell at {nominal.fell_at_s} s"
    motion = nominal.video_motion(30.0)
    table = scale_table(motion)
    knots = {d: knot_phases_from_nominal(motion.cycle_u, motion.dof(d)) for d in table.dofs}
    scale = {d: table.scale[d] / table.scale["shoulder_r_y"] for d in table.dofs}
    fell = []
    for k in range(5):
        spec = NoiseSpec(type="in_phase_sine", seed=held_out_seed(1000 + k))
        signals = unit_signals(spec, duration_s=10.0, knot_phases=knots)
        pert = NoisePerturbation.from_signals(signals, spec.dofs, 0.65, scale)
        tr = simulate(runner, duration_s=10.0, rng=np.random.default_rng(held_out_seed(1000 + k)),
                      perturbation=pert)  # fmt: skip
        if tr.fell:
            fell.append((k, tr.fell_at_s))
    assert not fell, f"fell (seed index, time): {fell}"


def test_validating_one_runner_keeps_the_other_runners_figures(tmp_path, monkeypatch):
    import research.validate_runners as vr

    doc = tmp_path / "runners.md"
    doc.write_text(
        f"# Runners\n\nprose\n\n{vr.BEGIN}\nMeasured by old stamp.\n\n### male runner\n\n"
        f"| a | old male |\n\n### female runner\n\n| a | old female |\n{vr.END}\nafter\n"
    )
    monkeypatch.setattr(vr, "DOC", doc)
    vr.write_doc({"male": "### male runner\n\nMeasured by new stamp.\n\n| a | new male |\n"})
    text = doc.read_text()
    assert "new male" in text and "old male" not in text
    female = vr.runner_sections(text.split(vr.BEGIN)[1].split(vr.END)[0])["female"]
    # The kept section keeps the stamp it was measured under.
    assert "old female" in female and "Measured by old stamp." in female
    assert text.startswith("# Runners\n\nprose\n\n") and text.endswith(f"{vr.END}\nafter\n")
    assert text.index("### male runner") < text.index("### female runner")


def test_validate_runners_refuses_a_bad_candidate_params_file(tmp_path, capsys):
    from research.validate_runners import main
    from simulation.runner.simulate import SimulationError, load_params

    broken = tmp_path / "broken.toml"
    broken.write_text("[meta\nmujoco_version = ")
    with pytest.raises(SimulationError, match="not a readable params TOML"):
        load_params("male", broken)
    assert main(["--runner", "male", "--params", str(broken)]) == 2
    assert "not a readable params TOML" in capsys.readouterr().err
    assert main(["--runner", "male", "--params", str(tmp_path / "missing.toml")]) == 2
    assert "missing" in capsys.readouterr().err
    assert main(["--params", str(broken)]) == 2
    assert "exactly one --runner" in capsys.readouterr().err
