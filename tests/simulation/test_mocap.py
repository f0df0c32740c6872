"""Clip conversion to our DOF layout: forward kinematics against bvhio, variants of the clips,
kinematic noise, the kinematic amplitude limit and retargeting onto the runners' bodies."""

from __future__ import annotations

import dataclasses
import functools
import math
from pathlib import Path

import numpy as np
import pytest

from simulation.bodies.clip import clip_body_spec
from simulation.core.dofs import DOF_NAMES
from simulation.core.paths import mocap_dir
from simulation.mocap.bvh import format_bvh, read_bvh, scaled, subsampled, with_rotation_order
from simulation.mocap.clips import Clip, load_clip
from simulation.mocap.convert import CMU_JOINTS, CMU_UNIT_M, ClipError
from simulation.mocap.kinematic_limit import hand_torso_clearance_m, kinematic_limit
from simulation.mocap.retarget import retarget_error_cm
from simulation.noise.injection import apply_kinematic_noise

CLIPS = mocap_dir()
CLIP_PATHS = sorted(CLIPS.glob("*.bvh"))
FK_POINTS = [f"{p}_{s}" for p in ("knee", "ankle", "elbow", "wrist") for s in ("l", "r")]


@functools.cache
def clip(name: str) -> Clip:
    return load_clip(CLIPS / f"{name}.bvh")


def _rms_cm(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=-1)))) * 100.0


@pytest.mark.parametrize("path", CLIP_PATHS, ids=lambda p: p.stem)
def test_every_clip_imports(path: Path) -> None:
    c = clip(path.stem)
    m = c.motion
    assert m.dof_names == DOF_NAMES
    assert np.all(np.isfinite(m.angles_rad)) and np.all(np.isfinite(m.root_pos_m))
    assert c.dropped_leading_frames >= 1  # CMU's calibration pose opens every file
    assert 120 <= m.n_frames <= 166
    # the unit found from the leg length is the database's declared unit (1/0.45 inch)
    assert c.unit_m == pytest.approx(CMU_UNIT_M, rel=0.01)
    # running forward: the root advances along +x at about 3.5 m/s
    speed = (m.root_pos_m[-1, 0] - m.root_pos_m[0, 0]) / c.duration_s
    assert 3.2 < speed < 3.9
    assert np.all(np.diff(m.cycle_u) > 0) and 0 <= m.cycle_u[0] < 1


@pytest.mark.parametrize("path", CLIP_PATHS, ids=lambda p: p.stem)
def test_clip_body_matches_the_bvh_forward_kinematics_within_1_cm(path: Path) -> None:
    """MuJoCo FK of the clip-proportioned body against bvhio's FK of the file itself."""
    import bvhio
    import mujoco

    c = clip(path.stem)
    model = clip_body_spec(c).compile()
    data = mujoco.MjData(model)
    root = bvhio.readAsHierarchy(str(path))
    frames = range(0, c.motion.n_frames, 3)
    ours = {p: [] for p in FK_POINTS}
    ref = {p: [] for p in FK_POINTS}
    names = {"knee": "Leg", "ankle": "Foot", "elbow": "ForeArm", "wrist": "Hand"}
    for k in frames:
        data.qpos[:3] = c.motion.root_pos_m[k]
        data.qpos[3:7] = c.motion.root_quat_wxyz[k]
        for j, dof in enumerate(DOF_NAMES):
            data.qpos[model.jnt_qposadr[model.joint(dof).id]] = c.motion.angles_rad[k, j]
        mujoco.mj_kinematics(model, data)
        root.loadPose(k + c.dropped_leading_frames)
        for point in FK_POINTS:
            kind, side = point.split("_")
            ours[point].append(data.site(f"site_{point}").xpos.copy())
            bvh_name = ("Left" if side == "l" else "Right") + names[kind]
            world = np.array(root.filter(bvh_name, isEqual=True)[0].PositionWorld)
            ref[point].append(c.axes @ world * c.unit_m)
    for point in FK_POINTS:
        assert _rms_cm(np.array(ours[point]), np.array(ref[point])) < 1.0, point


def test_numpy_and_mujoco_forward_kinematics_agree() -> None:
    import mujoco

    c = clip("09_04")
    model = clip_body_spec(c).compile()
    data = mujoco.MjData(model)
    points = c.points_fk()
    for k in (0, 40, 80):
        data.qpos[:3] = c.motion.root_pos_m[k]
        data.qpos[3:7] = c.motion.root_quat_wxyz[k]
        for j, dof in enumerate(DOF_NAMES):
            data.qpos[model.jnt_qposadr[model.joint(dof).id]] = c.motion.angles_rad[k, j]
        mujoco.mj_kinematics(model, data)
        for name in ("knee_l", "wrist_r", "toe_l", "head_top", "hand_tip_r"):
            np.testing.assert_allclose(data.site(f"site_{name}").xpos, points[name][k], atol=1e-9)


def test_signs_follow_the_dof_conventions() -> None:
    """Running: knees and elbows flexed, the arms swing forward and back, feet near flat."""
    m = clip("09_06").motion
    for side in ("l", "r"):
        assert m.dof(f"knee_{side}_y").min() > -0.05 and m.dof(f"knee_{side}_y").max() > 1.5
        assert m.dof(f"elbow_{side}_y").min() > 0.8
        assert np.ptp(m.dof(f"hip_{side}_y")) > 0.9 and m.dof(f"hip_{side}_y").max() > 0.6
        assert np.ptp(m.dof(f"shoulder_{side}_y")) > 0.4
        assert abs(np.median(m.dof(f"ankle_{side}_x"))) < math.radians(12)
    # left hip flexes when the right shoulder swings forward (arms opposite the legs)
    corr = np.corrcoef(m.dof("hip_l_y"), m.dof("shoulder_r_y"))[0, 1]
    assert corr > 0.5


def _variant_clip(tmp_path: Path, name: str, text: str) -> Clip:
    path = tmp_path / f"{name}.bvh"
    path.write_text(text)
    return load_clip(path)


def _angle_rms_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(float(np.sqrt(np.mean((a - b) ** 2))))


@pytest.mark.parametrize("name", ["09_01", "09_07", "09_10"])
def test_variants_give_the_same_joint_angles(tmp_path: Path, name: str) -> None:
    base = clip(name)
    bvh = read_bvh(CLIPS / f"{name}.bvh")
    # other channel orders
    for order in ("XYZ", "YZX"):
        other = _variant_clip(
            tmp_path, f"{name}_{order}", format_bvh(with_rotation_order(bvh, order))
        )
        assert other.dropped_leading_frames == base.dropped_leading_frames
        assert _angle_rms_deg(other.motion.angles_rad, base.motion.angles_rad) < 1.0
    # metres instead of the database's unit: same angles, same root path in metres
    metres = _variant_clip(tmp_path, f"{name}_m", format_bvh(scaled(bvh, CMU_UNIT_M)))
    assert _angle_rms_deg(metres.motion.angles_rad, base.motion.angles_rad) < 1.0
    assert metres.unit_m == pytest.approx(base.unit_m / CMU_UNIT_M, rel=1e-6)
    np.testing.assert_allclose(metres.motion.root_pos_m, base.motion.root_pos_m, atol=1e-5)
    # 60 and 30 Hz: the same angles at the same times
    for step in (2, 4):
        low = _variant_clip(tmp_path, f"{name}_{step}", format_bvh(subsampled(bvh, step)))
        assert low.frame_rate_hz == pytest.approx(120 / step, rel=1e-3)
        # the calibration pose is dropped at the lower rates too (its jump is no longer 4 times
        # the 99th-percentile step at 30 Hz)
        assert low.dropped_leading_frames * step >= base.dropped_leading_frames
        original = (low.dropped_leading_frames + np.arange(low.motion.n_frames)) * step
        index = original - base.dropped_leading_frames
        keep = (index >= 0) & (index < base.motion.n_frames)
        assert keep.sum() > 20
        assert (
            _angle_rms_deg(low.motion.angles_rad[keep], base.motion.angles_rad[index[keep]]) < 1.0
        )


def test_missing_joint_and_bad_files_are_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(ClipError, match="no joint 'Pelvis' for our 'pelvis'"):
        load_clip(CLIP_PATHS[0], joints={**CMU_JOINTS, "pelvis": "Pelvis"})
    with pytest.raises(ClipError, match="no such file"):
        load_clip(tmp_path / "none.bvh")
    bad = tmp_path / "bad.bvh"
    bad.write_text(CLIP_PATHS[0].read_text().replace("Frames: 149", "Frames: 150"))
    with pytest.raises(ValueError, match=r"bad.bvh, line \d+: MOTION block is truncated"):
        load_clip(bad)
    with pytest.raises(ClipError, match="leg_length_m"):
        load_clip(CLIP_PATHS[0], leg_length_m=-1.0)


class _Ramp:
    """A test signal: x / 10 - 0.5 clipped to [-0.5, 0.5], in time or in the cycle coordinate."""

    def __init__(self, domain: str) -> None:
        self.domain = domain

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return np.clip(np.asarray(x) / 10.0 - 0.5, -0.5, 0.5)


def test_kinematic_noise_adds_amplitude_times_scale_times_signal() -> None:
    m = clip("09_02").motion
    signals = {"shoulder_l_y": _Ramp("time_s"), "elbow_r_y": _Ramp("cycle_u")}
    scale = {"shoulder_l_y": 1.0, "elbow_r_y": 0.25}
    noisy = apply_kinematic_noise(m, signals, 0.4, scale)
    delta = noisy.angles_rad - m.angles_rad
    np.testing.assert_allclose(delta[:, DOF_NAMES.index("shoulder_l_y")],
                               0.4 * _Ramp("t")(m.times_s))  # fmt: skip
    np.testing.assert_allclose(delta[:, DOF_NAMES.index("elbow_r_y")],
                               0.1 * _Ramp("u")(m.cycle_u))  # fmt: skip
    others = [i for i, d in enumerate(DOF_NAMES) if d not in signals]
    assert np.all(delta[:, others] == 0)
    assert noisy.meta["injection"] == "kinematic"
    np.testing.assert_array_equal(apply_kinematic_noise(m, signals, 0.0, scale).angles_rad,
                                  m.angles_rad)  # fmt: skip
    with pytest.raises(ValueError, match="amplitude"):
        apply_kinematic_noise(m, signals, -1.0, scale)


@pytest.mark.parametrize("noise_type", ["sinusoidal", "in_phase_sine"])
def test_noise_generators_on_a_looped_clip(noise_type: str) -> None:
    from simulation.mocap.looping import loop_clip
    from simulation.noise.scaling import scale_table
    from simulation.noise.signals import NoiseSpec, knot_phases_from_nominal, unit_signals

    c = clip("09_05")
    loop = loop_clip(c, 10.0, 30.0).motion
    table = scale_table(loop)
    spec = NoiseSpec(type=noise_type, seed=11)
    phases = {d: knot_phases_from_nominal(loop.cycle_u, loop.dof(d)) for d in spec.dofs}
    signals = unit_signals(spec, duration_s=10.0, knot_phases=phases)
    low = apply_kinematic_noise(loop, signals, 0.1, table.scale)
    high = apply_kinematic_noise(loop, signals, 0.3, table.scale)
    d_low, d_high = low.angles_rad - loop.angles_rad, high.angles_rad - loop.angles_rad
    np.testing.assert_allclose(d_high, 3.0 * d_low, atol=1e-12)  # common random numbers
    for dof in spec.dofs:
        j = DOF_NAMES.index(dof)
        assert np.ptp(d_high[:, j]) <= 0.3 * table.scale[dof] + 1e-12
        assert np.ptp(d_high[:, j]) > 0.1 * table.scale[dof]

    limit = kinematic_limit(c.skeleton, loop, signals, table.scale)
    assert 0 < limit["rad_p2p"] < 3.0 and limit["criterion"] in ("joint range", "hand in torso")

    def violated(amplitude: float) -> bool:
        from simulation.core.dofs import JOINT_RANGES_RAD

        noisy = apply_kinematic_noise(loop, signals, amplitude, table.scale)
        for dof in spec.dofs:
            q, lo_hi = loop.dof(dof), JOINT_RANGES_RAD[dof]
            lo, hi = min(lo_hi[0], q.min()), max(lo_hi[1], q.max())
            if noisy.dof(dof).min() < lo - 1e-9 or noisy.dof(dof).max() > hi + 1e-9:
                return True
        base = hand_torso_clearance_m(c.skeleton, loop) >= 0
        return bool(np.any(base & (hand_torso_clearance_m(c.skeleton, noisy) < 0)))

    assert not violated(limit["rad_p2p"])
    assert violated(limit["rad_p2p"] + 0.02)


@pytest.mark.parametrize("runner", ["male", "female"])
@pytest.mark.parametrize("path", CLIP_PATHS, ids=lambda p: p.stem)
def test_retargeting_onto_the_runners(path: Path, runner: str) -> None:
    errors = retarget_error_cm(clip(path.stem), runner)
    # legs are scaled by the leg ratio: their joints land close to the clip's
    for kind in ("hip", "knee", "ankle"):
        assert errors[kind] < 5.0, (kind, errors)
    assert all(math.isfinite(v) for v in errors.values())
    assert 0.8 < errors["leg_ratio"] < 1.2


def test_clip_is_a_frozen_value() -> None:
    c = clip("09_08")
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.name = "other"  # type: ignore[misc]
    assert set(c.bone_lengths_m) >= {"thigh_l", "shank_r", "upperarm_l", "forearm_r"}
    assert 0.35 < c.bone_lengths_m["thigh_l"] < 0.5


def test_reference_table(capsys: pytest.CaptureFixture[str]) -> None:
    from types import SimpleNamespace

    from research.mocap_report import main

    assert main(SimpleNamespace(clips=CLIPS, json=True)) == 0
    import json

    rows = json.loads(capsys.readouterr().out)
    assert [r["clip"] for r in rows] == [p.stem for p in CLIP_PATHS] + ["mean", "sd"]
    mean = rows[-2]
    assert 2.4 < mean["step_frequency_hz"] < 3.2  # running: about 2.7 steps per second
    assert 0.15 < mean["duty_factor"] < 0.45
    assert 3.3 < mean["speed_m_s"] < 3.8
    assert mean["knee_y_p2p_deg"] > mean["hip_y_p2p_deg"] > mean["shoulder_y_p2p_deg"]
    assert main(SimpleNamespace(clips=CLIPS)) == 0
    assert "mean" in capsys.readouterr().out


def test_table_mocap_cli_errors() -> None:
    from app.cli import main

    assert main(["table", "mocap", "--clips", "/nonexistent-folder"]) == 2


def _z_up(bvh):  # noqa: ANN001, ANN202
    """The same recording in a Z-up file: every vector v -> M v, every rotation R -> M R M^T."""
    from simulation.mocap.bvh import POSITION_CHANNELS, euler_from_matrix, local_transforms

    m = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # y up -> z up
    local_rot, _ = local_transforms(bvh)
    frames = bvh.frames.copy()
    joints = []
    for index, joint in enumerate(bvh.joints):
        values = bvh.channel_values(index)
        cols = [c for c in joint.channels if c in POSITION_CHANNELS]
        if cols:
            pos = np.zeros((bvh.n_frames, 3))
            for c in cols:
                pos[:, "XYZ".index(c[0])] = values[:, joint.channels.index(c)]
            pos = pos @ m.T
            for c in cols:
                frames[:, joint.channel_start + joint.channels.index(c)] = pos[:, "XYZ".index(c[0])]
        order = joint.rotation_order
        if order:
            angles = np.degrees(euler_from_matrix(m @ local_rot[:, index] @ m.T, order))
            for k, letter in enumerate(order):
                frames[:, joint.channel_start + joint.channels.index(f"{letter}rotation")] = angles[
                    :, k
                ]
        end = None if joint.end_site is None else m @ joint.end_site
        joints.append(dataclasses.replace(joint, offset=m @ joint.offset, end_site=end))
    return dataclasses.replace(bvh, joints=tuple(joints), frames=frames)


def test_a_z_up_file_gives_the_same_joint_angles(tmp_path: Path) -> None:
    base = clip("09_02")
    variant = _variant_clip(tmp_path, "zup", format_bvh(_z_up(read_bvh(CLIPS / "09_02.bvh"))))
    np.testing.assert_allclose(variant.axes[2], [0, 0, 1])  # up found on the file's z
    assert _angle_rms_deg(variant.motion.angles_rad, base.motion.angles_rad) < 1.0
    np.testing.assert_allclose(variant.motion.root_pos_m, base.motion.root_pos_m, atol=1e-4)


def test_a_clip_without_touchdowns_still_loads(monkeypatch: pytest.MonkeyPatch) -> None:
    """Where no foot touches down (not a gait), the cycle comes from the joint angles' period."""
    import simulation.mocap.clips as looping
    from simulation.mocap.contacts import LoopError

    def no_touchdown(*_args: object) -> np.ndarray:
        raise LoopError("no foot touchdown found")

    assert clip("09_05").motion.meta["cycle_u_from"] == "right-foot touchdowns"
    monkeypatch.setattr(looping, "clip_cycle_u", no_touchdown)
    c = load_clip(CLIPS / "09_05.bvh")
    assert c.motion.meta["cycle_u_from"] == "joint-angle periodicity"
    assert c.motion.cycle_u[0] == 0.0 and np.all(np.diff(c.motion.cycle_u) > 0)
    # the period found from the angles is the gait cycle (about 0.75 s at 120 Hz)
    period_s = 1.0 / (np.diff(c.motion.cycle_u)[0] * c.frame_rate_hz)
    assert 0.65 < period_s < 0.85
