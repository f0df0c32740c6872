"""The kinematic bound: hand-in-torso and joint-range checks at the desired angles, the noise's
shift of the servo target per injection, and the bound's search on a synthetic unperturbed run."""

from __future__ import annotations

import numpy as np
import pytest

from simulation.core.dofs import ARM_NOISE_DOFS
from simulation.limits.kinematic_bound import (
    PoseChecker,
    desired_offsets,
    measure_bound,
    seed_violation,
)
from simulation.limits.trials import SeedSetup, StabilityConfig, reference_gain_nm_per_rad
from simulation.noise.injection import NoiseSetup
from simulation.noise.signals import NoiseSpec
from simulation.runner.controller import ControllerParams, arm_targets_rad
from simulation.runner.simulate import ARM_DESIRED_DOFS

SCALE = {d: (1.0 if d.endswith("_y") and d.startswith("shoulder") else 0.2)
         for d in ARM_NOISE_DOFS}


@pytest.fixture(scope="module")
def checker() -> PoseChecker:
    return PoseChecker("male")


def _desired(n_frames: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The controller's nominal arm targets over 3 s of a 0.7 s gait cycle at 30 fps."""
    t = np.arange(n_frames) / 30.0
    u = t / 0.7
    p = ControllerParams()
    rows = [[arm_targets_rad(p, x % 1.0)[d] for d in ARM_DESIRED_DOFS] for x in u]
    return t, u, np.array(rows)


def _setup(checker: PoseChecker, seed: int, n_frames: int = 90) -> SeedSetup:
    t, u, desired = _desired(n_frames)
    qpos = np.tile(checker.model.qpos0, (n_frames, 1))
    spec = NoiseSpec(type="white", dofs=ARM_NOISE_DOFS, seed=seed)
    noise = NoiseSetup(spec=spec, knot_phases=None, scale=SCALE, duration_s=3.0)
    return SeedSetup(seed, False, noise, "shoulder_l_y", 1.1, dict(SCALE), 0.0,
                     frames_qpos=qpos, frames_t_s=t, frames_cycle_u=u,
                     frames_arm_desired_rad=desired)


def test_nominal_swing_is_human_and_a_hand_across_the_chest_is_not(checker):
    _t, _u, desired = _desired(30)
    q = np.tile(checker.model.qpos0, (30, 1))
    assert checker.hand_in_torso(q, desired) is None
    assert checker.range_violation(desired, ARM_DESIRED_DOFS) is None
    inside = desired.copy()
    # Internal rotation, adduction and a bent elbow bring the left hand into the chest.
    inside[:, :4] = [-1.5, -0.4, 0.0, 2.6]
    why = checker.hand_in_torso(q, inside)
    assert why is not None and why.startswith("hand_l_geom")


def test_range_violation_names_the_dof(checker):
    _t, _u, desired = _desired(10)
    out = checker.targets(desired, {"elbow_r_y": np.full(10, -2.0)})
    why = checker.range_violation(out, ARM_DESIRED_DOFS)
    assert why is not None and why.startswith("elbow_r_y")
    # A DOF that gets no noise is not held to its range by the noise check.
    assert checker.range_violation(out, ("shoulder_l_y",)) is None


def test_offsets_are_minus_theta_for_sensor_and_tau_over_k_for_torque(checker):
    setup = _setup(checker, 0, 30)
    sensor = desired_offsets(setup, "sensor", 0.5)
    torque = desired_offsets(setup, "torque", 0.5)
    for dof in ARM_NOISE_DOFS:
        assert np.max(np.abs(sensor[dof])) <= 0.25 * SCALE[dof] + 1e-12
        k = reference_gain_nm_per_rad(dof)
        np.testing.assert_allclose(torque[dof], -sensor[dof] / k, rtol=1e-12)


def test_bound_search_on_a_synthetic_run(checker):
    setups = [_setup(checker, s) for s in range(4)]
    config = StabilityConfig(runner="male", noise="white", seeds=(0, 1, 2, 3), criterion=0.75)
    result = measure_bound(config, setups, checker=checker)
    s = result.search
    assert s.status == "bracketed" and 0.0 < s.limit < 2.2
    # The desired shoulder y swings over [-0.5, 0.6] rad; its range starts at -1.1 rad, so a
    # uniform offset of half-width A / 2 cannot leave the range below A = 1.2 rad on that DOF.
    assert s.limit >= 1.2
    # ... and the hanging arms meet the torso only beyond that, so the range sets this bound.
    assert all("shoulder" in why for r in result.reasons.values() for why in r.values())
    survivors = sum(seed_violation(checker, x, "sensor", s.limit) is None for x in setups)
    assert survivors >= 3
    lo, hi = s.bracket
    assert lo <= s.limit < hi
    assert result.reasons  # why the failing amplitudes failed is recorded
