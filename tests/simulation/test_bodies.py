"""The runners' bodies: DOF layout, signs, anthropometry, contacts."""

from __future__ import annotations

import re

import mujoco
import numpy as np
import pytest

from simulation.bodies.humanoid import (
    BODY_MASS_KG,
    DE_LEVA_1996,
    TIMESTEP_S,
    UnknownRunnerError,
    build_spec,
    foot_geom_names,
    torque_limit_nm,
)
from simulation.core.dofs import ARM_NOISE_DOFS, DOF_NAMES, JOINT_RANGES_RAD, mirror
from simulation.core.paths import PARAMS_DIR as REPO_PARAMS
from simulation.core.vocabulary import RUNNERS


@pytest.fixture(scope="module", params=RUNNERS)
def built(request):
    model = build_spec(request.param).compile()
    return request.param, model


def test_dof_names_are_the_interface_list():
    assert len(DOF_NAMES) == 29 and len(set(DOF_NAMES)) == 29
    assert DOF_NAMES[:5] == ("waist_z", "waist_x", "waist_y", "neck_x", "neck_y")
    assert set(ARM_NOISE_DOFS) <= set(DOF_NAMES)
    assert mirror("hip_l_y") == "hip_r_y" and mirror("waist_z") == "waist_z"


def test_de_leva_masses_sum_to_the_body(built):
    runner, model = built
    pct = sum(row[0] * (2 if seg in ("upperarm", "forearm", "hand", "thigh", "shank", "foot")
                         else 1) for seg, row in DE_LEVA_1996[runner].items())  # fmt: skip
    assert pct == pytest.approx(100.0, abs=0.1)
    assert mujoco.mj_getTotalmass(model) == pytest.approx(BODY_MASS_KG[runner], rel=2e-3)


def test_joints_actuators_and_step(built):
    runner, model = built
    hinges = [model.joint(i).name for i in range(model.njnt)
              if model.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE]  # fmt: skip
    assert sorted(hinges) == sorted(DOF_NAMES)
    assert model.nu == len(DOF_NAMES)
    for name in DOF_NAMES:
        j = model.joint(name).id
        np.testing.assert_allclose(model.jnt_range[j], JOINT_RANGES_RAD[name])
        a = model.actuator(name)
        assert model.actuator_trnid[a.id, 0] == j
        assert model.actuator_forcerange[a.id, 1] == pytest.approx(torque_limit_nm(runner, name))
    # The physics step divides a 30 fps frame exactly.
    assert round(1 / 30 / TIMESTEP_S) * TIMESTEP_S == pytest.approx(1 / 30, abs=1e-12)
    assert model.opt.timestep == TIMESTEP_S


def test_shoulder_zxy_order_from_the_parent(built):
    _, model = built
    for side in ("l", "r"):
        ids = [model.joint(f"shoulder_{side}_{a}").id for a in "zxy"]
        assert ids == sorted(ids)
        assert len({model.jnt_bodyid[i] for i in ids}) == 1


def _point_after(model, dof, angle, body):
    data = mujoco.MjData(model)
    data.qpos[model.jnt_qposadr[model.joint(dof).id]] = angle
    mujoco.mj_kinematics(model, data)
    return data.xpos[model.body(body).id].copy()


@pytest.mark.parametrize("side", ["l", "r"])
def test_sign_conventions(built, side):
    _, model = built
    rest = {b: _point_after(model, "waist_z", 0.0, b) for b in
            (f"hand_{side}", f"foot_{side}", f"forearm_{side}")}  # fmt: skip
    s = 1.0 if side == "l" else -1.0
    # Positive shoulder y swings the arm forward; hip flexion moves the foot forward.
    assert (
        _point_after(model, f"shoulder_{side}_y", 0.5, f"hand_{side}")[0]
        > rest[f"hand_{side}"][0] + 0.1
    )
    assert (
        _point_after(model, f"hip_{side}_y", 0.5, f"foot_{side}")[0] > rest[f"foot_{side}"][0] + 0.1
    )
    # Knee flexion moves the foot backward; elbow flexion the hand forward.
    assert (
        _point_after(model, f"knee_{side}_y", 0.5, f"foot_{side}")[0]
        < rest[f"foot_{side}"][0] - 0.1
    )
    assert (
        _point_after(model, f"elbow_{side}_y", 0.5, f"hand_{side}")[0]
        > rest[f"hand_{side}"][0] + 0.05
    )
    # Abduction moves the limb away from the midline on both sides.
    assert (
        s * _point_after(model, f"shoulder_{side}_x", 0.5, f"hand_{side}")[1]
        > s * rest[f"hand_{side}"][1] + 0.1
    )
    assert (
        s * _point_after(model, f"hip_{side}_x", 0.3, f"foot_{side}")[1]
        > s * rest[f"foot_{side}"][1] + 0.1
    )  # noqa: E501


def test_feet_spheres_condim4_torsional_friction(built):
    _, model = built
    for side in ("l", "r"):
        for name in foot_geom_names(side):
            g = model.geom(name).id
            assert model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
            assert model.geom_condim[g] == 4
            assert model.geom_friction[g, 1] > 0


def test_hand_collides_with_torso():
    model = build_spec("male").compile()
    data = mujoco.MjData(model)
    # Swing the left arm across the body: the forearm and hand must meet the torso.
    for dof, value in (("shoulder_l_x", -0.4), ("shoulder_l_y", 0.9), ("elbow_l_y", 2.0),
                       ("shoulder_l_z", -1.2)):  # fmt: skip
        data.qpos[model.jnt_qposadr[model.joint(dof).id]] = value
    mujoco.mj_forward(model, data)
    pairs = {frozenset((model.geom(c.geom1).name, model.geom(c.geom2).name))
             for c in data.contact[: data.ncon]}  # fmt: skip
    touching = {name for pair in pairs for name in pair}
    assert touching & {"hand_l_geom", "forearm_l_geom"}
    assert touching & {"torso_geom", "pelvis_geom", "thigh_l_geom", "thigh_r_geom"}


def test_unknown_runner_is_a_clear_error():
    with pytest.raises(UnknownRunnerError, match="runner must be one of"):
        build_spec("robot")


def test_no_drawn_part_of_a_foot_reaches_below_its_contact_spheres(built):
    """The drawn foot is the spheres' hull: under any pitch and roll of the ankle its lowest
    point is the lowest sphere's (so feet resting on their spheres look like resting)."""
    from simulation.pipeline.render import lowest_sole_m

    _, model = built
    data = mujoco.MjData(model)
    spheres = [model.geom(n).id for s in ("l", "r") for n in foot_geom_names(s)]
    rng = np.random.default_rng(3)
    for _ in range(40):
        mujoco.mj_resetData(model, data)
        for side in ("l", "r"):
            for axis, (lo, hi) in (("y", JOINT_RANGES_RAD[f"ankle_{side}_y"]),
                                   ("x", JOINT_RANGES_RAD[f"ankle_{side}_x"])):  # fmt: skip
                adr = model.jnt_qposadr[model.joint(f"ankle_{side}_{axis}").id]
                data.qpos[adr] = rng.uniform(lo, hi)
        mujoco.mj_kinematics(model, data)
        lowest_sphere = min(data.geom_xpos[g, 2] - model.geom_size[g, 0] for g in spheres)
        assert lowest_sole_m(model, data.qpos[None, :]) == pytest.approx(lowest_sphere, abs=1e-9)


def test_with_leg_collisions_the_legs_meet_instead_of_passing_through(built):
    from simulation.bodies.humanoid import FIRM_FOOT_CONTACT_SOLREF, Contact

    runner, _ = built
    model = build_spec(runner, Contact(FIRM_FOOT_CONTACT_SOLREF, leg_collisions=True)).compile()
    data = mujoco.MjData(model)
    # Cross the left leg over the right: the thighs or shanks meet.
    data.qpos[model.jnt_qposadr[model.joint("hip_l_x").id]] = -0.5
    mujoco.mj_forward(model, data)
    pairs = {frozenset((model.geom(c.geom1).name, model.geom(c.geom2).name))
             for c in data.contact[: data.ncon]}  # fmt: skip
    legs = {f"{part}_{s}_geom" for part in ("thigh", "shank") for s in ("l", "r")}
    assert any(len(pair & legs) == 2 for pair in pairs)
    for name in foot_geom_names("l"):
        np.testing.assert_allclose(model.geom_solref[model.geom(name).id],
                                   FIRM_FOOT_CONTACT_SOLREF)  # fmt: skip
    np.testing.assert_allclose(model.geom_solref[model.geom("floor").id], FIRM_FOOT_CONTACT_SOLREF)


def test_contact_settings_come_from_the_params_and_are_checked(tmp_path):
    from simulation.bodies.humanoid import FIRM_FOOT_CONTACT_SOLREF, Contact
    from simulation.runner.simulate import SimulationError, load_params

    default = build_spec("male").compile()
    firm = build_spec("male", Contact(FIRM_FOOT_CONTACT_SOLREF, leg_collisions=True)).compile()
    for model, solref in ((default, (0.02, 1.0)), (firm, FIRM_FOOT_CONTACT_SOLREF)):
        np.testing.assert_allclose(model.geom_solref[model.geom("foot_l_heel_in").id], solref)
    assert not default.geom_contype[default.geom("thigh_l_geom").id] & 4
    assert firm.geom_contype[firm.geom("thigh_l_geom").id] & 4
    path = tmp_path / "male.toml"
    # The male's own file without its [body] table (the last table before [controller]).
    text = re.sub(r"\n\[body\]\n(?:[^\[].*\n|\n)*?(?=\[controller\])", "\n",
                  (REPO_PARAMS / "male.toml").read_text())
    assert "[body]" not in text and load_params("male", None).contact.leg_collisions
    path.write_text(text + '\n[body]\nfoot_solref = [0.004, 2.0]\nleg_collisions = true\n')
    assert load_params("male", path).contact == Contact((0.004, 2.0), True)
    path.write_text(text + '\n[body]\nfoot_solref = [0.001, 1.0]\n')
    with pytest.raises(SimulationError, match="foot_solref"):
        load_params("male", path)
    path.write_text(text + '\n[body]\nsoftness = 1\n')
    with pytest.raises(SimulationError, match="softness"):
        load_params("male", path)
