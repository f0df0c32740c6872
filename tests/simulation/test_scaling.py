"""The scaling law (simulation/noise/scaling.py) on synthetic motions with known ranges."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from simulation.core.dofs import ARM_NOISE_DOFS, DOF_NAMES
from simulation.core.manifest import ScalingInfo
from simulation.core.motion import Motion
from simulation.noise.scaling import ScalingError, dof_type, full_cycles, scale_table

FAST = settings(max_examples=15, derandomize=True, deadline=None)
PER_CYCLE = 120


def synthetic_motion(
    p2p_rad: dict[str, float], *, n_cycles: float = 6.0, u0: float = 0.3, per_cycle_factor=None
) -> Motion:
    """A motion whose DOF d swings with peak-to-peak p2p_rad[d] in every cycle; the samples hit
    each cycle's extrema exactly (the extrema sit on sample phases)."""
    n = int(n_cycles * PER_CYCLE)
    # Half a sample off the boundaries: every sample belongs to one cycle unambiguously.
    u = u0 + (np.arange(n) + 0.5) / PER_CYCLE
    angles = np.zeros((n, len(DOF_NAMES)))
    for j, name in enumerate(DOF_NAMES):
        p2p = p2p_rad.get(name, 0.0)
        phase = ((j * 7 + 0.5) / PER_CYCLE + u0) % 1.0
        factor = 1.0 if per_cycle_factor is None else per_cycle_factor(np.floor(u))
        angles[:, j] = 0.2 * j + factor * 0.5 * p2p * np.cos(2 * np.pi * (u - phase))
    return Motion(
        times_s=u * 0.7,
        dof_names=DOF_NAMES,
        angles_rad=angles,
        root_pos_m=np.zeros((n, 3)),
        root_quat_wxyz=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
        cycle_u=u,
    )


ranges = st.floats(min_value=0.01, max_value=2.0)


@FAST
@given(
    left=st.lists(ranges, min_size=4, max_size=4), right=st.lists(ranges, min_size=4, max_size=4)
)
def test_scale_is_side_mean_range_over_largest(left, right):
    p2p = dict(zip(ARM_NOISE_DOFS, left + right, strict=True))
    table = scale_table(synthetic_motion(p2p))
    for dof in ARM_NOISE_DOFS:
        assert table.side_p2p_rad[dof] == pytest.approx(p2p[dof], rel=1e-9)
    types = {dof_type(d) for d in ARM_NOISE_DOFS}
    type_p2p = {t: np.mean([p2p[d] for d in ARM_NOISE_DOFS if dof_type(d) == t]) for t in types}
    largest = max(type_p2p.values())
    for dof in ARM_NOISE_DOFS:
        assert table.scale[dof] == pytest.approx(type_p2p[dof_type(dof)] / largest, rel=1e-9)
        assert 0 < table.scale[dof] <= 1.0
    assert table.scale[table.reference_dof] == 1.0
    assert table.reference_p2p_rad == pytest.approx(largest, rel=1e-9)
    section = ScalingInfo(**table.to_manifest())
    for dof in ARM_NOISE_DOFS:
        ratio = section.nominal_p2p_rad[dof] / section.nominal_p2p_rad[section.reference_dof]
        assert section.scale[dof] == pytest.approx(ratio, rel=1e-12)


def test_reproduces_a_table_1_like_motion():
    # The paper's male Table 1 with a 1.5 rad shoulder swing; the left side a little smaller and
    # the right a little larger, so the side mean is what is compared.
    paper = {"shoulder_x": 0.23, "shoulder_y": 1.00, "shoulder_z": 0.07, "elbow_y": 0.11}
    p2p = {}
    for dof in ARM_NOISE_DOFS:
        p2p[dof] = paper[dof_type(dof)] * 1.5 * (0.9 if "_l_" in dof else 1.1)
    table = scale_table(synthetic_motion(p2p))
    assert table.reference_dof == "shoulder_l_y"
    assert table.reference_p2p_rad == pytest.approx(1.5)
    for t, value in paper.items():
        assert table.type_scale[t] == pytest.approx(value)
    assert table.n_cycles == 5


def test_range_is_the_mean_over_full_cycles_only():
    p2p = dict.fromkeys(ARM_NOISE_DOFS, 0.4)
    p2p["shoulder_r_y"] = 1.0
    # Cycle c swings (c + 1) times as far: full cycles 1..5 average to factor 4.
    motion = synthetic_motion(p2p, per_cycle_factor=lambda c: c + 1.0)
    cycles = full_cycles(motion.cycle_u)
    assert len(cycles) == 5
    table = scale_table(motion)
    assert table.side_p2p_rad["shoulder_r_y"] == pytest.approx(4.0, rel=1e-9)
    assert table.side_p2p_rad["elbow_l_y"] == pytest.approx(1.6, rel=1e-9)


def test_configurable_dofs_and_reference_side():
    p2p = dict.fromkeys(DOF_NAMES, 0.1)
    p2p["wrist_r_x"] = 0.5
    p2p["wrist_l_x"] = 0.3
    table = scale_table(synthetic_motion(p2p), dofs=("elbow_r_y", "wrist_r_x", "wrist_l_x"))
    assert table.reference_dof == "wrist_r_x"
    assert table.type_p2p_rad["wrist_x"] == pytest.approx(0.4)
    assert table.scale["elbow_r_y"] == pytest.approx(0.25)


def test_bad_input_names_its_parameter():
    p2p = dict.fromkeys(ARM_NOISE_DOFS, 0.5)
    with pytest.raises(ScalingError, match="cycle_u: no full gait cycle"):
        scale_table(synthetic_motion(p2p, n_cycles=0.9))
    with pytest.raises(ScalingError, match="dofs: unknown DOF 'shoulder_x'"):
        scale_table(synthetic_motion(p2p), dofs=("shoulder_x",))
    with pytest.raises(ScalingError, match="dofs"):
        scale_table(synthetic_motion(p2p), dofs="shoulder_r_y")
    with pytest.raises(ScalingError, match="zero range"):
        scale_table(synthetic_motion({}))
    motion = synthetic_motion(p2p)
    short = Motion(
        times_s=motion.times_s,
        dof_names=("shoulder_r_y",),
        angles_rad=motion.angles_rad[:, :1],
        root_pos_m=motion.root_pos_m,
        root_quat_wxyz=motion.root_quat_wxyz,
        cycle_u=motion.cycle_u,
    )
    with pytest.raises(ScalingError, match="dofs: the motion has no DOF 'shoulder_l_x'"):
        scale_table(short)
    angles = motion.angles_rad.copy()
    angles[10, DOF_NAMES.index("elbow_r_y")] = np.nan
    bad = Motion(
        times_s=motion.times_s,
        dof_names=motion.dof_names,
        angles_rad=angles,
        root_pos_m=motion.root_pos_m,
        root_quat_wxyz=motion.root_quat_wxyz,
        cycle_u=motion.cycle_u,
    )
    with pytest.raises(ScalingError, match="elbow_r_y.*NaN"):
        scale_table(bad)
