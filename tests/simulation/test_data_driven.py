"""`data_driven` noise: the model fitted on the 11 CMU subject-09 cycles, its signals (seeded,
continuous with a continuous slope at cycle boundaries, bounded as documented, in units of the
reference DOF's mean per-cycle peak-to-peak), cross-correlations of resampled data inside the
clips' bootstrap intervals, and the noise on a clip set and on a simulated runner."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

os.environ.setdefault("MUJOCO_GL", "egl")

from simulation.core.dofs import ARM_NOISE_DOFS  # noqa: E402
from simulation.core.paths import mocap_dir  # noqa: E402
from simulation.mocap.variability import REFERENCE_DOF, clip_cycles, deviation_model  # noqa: E402
from simulation.noise.data_driven import (  # noqa: E402
    DataModelError,
    bootstrap_correlations,
    cycle_deviations,
    fit_deviation_model,
)
from simulation.noise.injection import NoisePerturbation, noise_setup  # noqa: E402
from simulation.noise.signals import NoiseError, NoiseSpec, unit_signals  # noqa: E402


@pytest.fixture(scope="module")
def model():  # noqa: ANN201
    return deviation_model(mocap_dir())


def _signals(model, seed: int):  # noqa: ANN001, ANN202
    return unit_signals(NoiseSpec("data_driven", seed=seed), duration_s=10.0, data_model=model)


def test_the_model_of_the_clips(model) -> None:  # noqa: ANN001
    cycles, names = clip_cycles(mocap_dir())
    assert cycles.shape == (11, 100, 8) and len(set(names)) == 11
    assert model.n_cycles == 11 and model.dofs == ARM_NOISE_DOFS
    assert model.explained.sum() >= 0.95 - 1e-9 and model.n_components <= 10
    assert np.all(np.diff(model.explained_all) <= 1e-12)  # largest first
    flat = model.components.reshape(model.n_components, -1)
    gram = flat @ flat.T
    assert np.allclose(gram - np.diag(np.diag(gram)), 0, atol=1e-10)  # orthogonal
    with pytest.raises(DataModelError, match="3 cycles"):
        fit_deviation_model(cycles[:2], ARM_NOISE_DOFS, REFERENCE_DOF)
    with pytest.raises(NoiseError, match="data_model"):
        unit_signals(NoiseSpec("data_driven"), duration_s=1.0)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_seeded_continuous_and_bounded(seed: int) -> None:
    model = deviation_model(mocap_dir())
    a, b = _signals(model, seed), _signals(model, seed)
    u = np.linspace(0.0, 12.0, 2401)
    for dof in ARM_NOISE_DOFS:
        assert np.array_equal(a[dof](u), b[dof](u))
        assert float(a[dof](3.37)) == pytest.approx(float(a[dof](np.array([3.37]))[0]))
        assert np.abs(a[dof](u)).max() <= model.bound()[dof]
        boundaries = np.arange(1.0, 12.0)
        eps = 1e-6
        left, right = a[dof](boundaries - eps), a[dof](boundaries + eps)
        assert np.abs(right - left).max() < 1e-3
        slope_l = (a[dof](boundaries - eps) - a[dof](boundaries - 2 * eps)) / eps
        slope_r = (a[dof](boundaries + 2 * eps) - a[dof](boundaries + eps)) / eps
        assert np.abs(slope_r - slope_l).max() < 1e-2 * max(1.0, np.abs(slope_l).max())
    other = _signals(model, seed + 1)
    assert not np.array_equal(a[REFERENCE_DOF](u), other[REFERENCE_DOF](u))


def test_the_amplitude_is_the_reference_dofs_mean_cycle_peak_to_peak(model) -> None:  # noqa: ANN001
    signal = _signals(model, seed=7)[REFERENCE_DOF]
    values = signal(np.arange(0, 3000, 0.01)).reshape(3000, 100)
    assert np.ptp(values, axis=1).mean() == pytest.approx(1.0, rel=0.03)


def test_resampled_cross_correlations_fall_in_the_clips_bootstrap_intervals(model) -> None:  # noqa: ANN001
    cycles, _ = clip_cycles(mocap_dir())
    r, low, high = bootstrap_correlations(cycle_deviations(cycles),
                                          np.random.Generator(np.random.PCG64(3)), n_boot=1000)
    signals = _signals(model, seed=11)
    u = np.arange(0, 2000, 0.01)
    sampled = np.stack([signals[d](u) for d in ARM_NOISE_DOFS], axis=1)
    got = np.corrcoef(sampled, rowvar=False)
    upper = np.triu_indices(len(ARM_NOISE_DOFS), 1)
    inside = (got[upper] >= low[upper]) & (got[upper] <= high[upper])
    assert inside.all(), [(i, j, got[i, j], low[i, j], high[i, j])
                          for i, j, ok in zip(*upper, inside, strict=True) if not ok]
    assert np.abs(r[upper]).max() > 0.3  # the DOFs are correlated: the test can fail


def test_a_runner_takes_it_through_its_servos(model) -> None:  # noqa: ANN001
    from simulation.runner.simulate import simulate

    nominal = simulate("male", duration_s=2.0, warmup_s=0.5, rng=np.random.default_rng(0))
    motion = nominal.video_motion(30.0)
    setup, table = noise_setup(NoiseSpec("data_driven", seed=2), motion, 2.0, data_model=model)
    assert set(setup.scale.values()) == {1.0} and table.reference_dof == REFERENCE_DOF
    noisy = simulate("male", duration_s=2.0, warmup_s=0.5, rng=np.random.default_rng(0),
                     perturbation=NoisePerturbation(setup, "sensor", 0.2))
    assert not noisy.fell
    moved = noisy.video_motion(30.0).dof(REFERENCE_DOF) - motion.dof(REFERENCE_DOF)
    assert np.abs(moved).max() > 0.01
    torque = NoisePerturbation(setup, "torque", 5.0)
    assert np.abs(torque(1.0, 1.3)).max() > 0


@pytest.mark.parametrize("runner", ["male", "female"])
@pytest.mark.parametrize("injection", ["sensor", "torque"])
def test_data_driven_limits_are_measured_on_the_runners_params(runner, injection):
    """The limits store holds a survival-curve limit with its CI for data_driven noise on both
    runners and both injections, measured on the committed params (a re-tune invalidates it)."""
    from simulation.core.limits import read_limits
    from simulation.core.manifest import sha256_file
    from simulation.core.paths import params_path

    entry = read_limits().entry(runner, "data_driven", injection)
    assert entry is not None, f"no data_driven {injection} limit for the {runner} runner"
    assert entry.params_sha256 == sha256_file(params_path(runner))
    assert entry.status == "estimated" and len(entry.seeds) >= 20
    assert len(entry.curve_amplitude) >= 12 and len(entry.limit_ci95) == 2
    limit = entry.limit_rad_p2p if injection == "sensor" else entry.limit_nm_p2p
    assert entry.limit_ci95[0] <= limit <= entry.limit_ci95[1]


def test_a_runner_set_with_data_driven_noise_builds_to_its_own_limit(tmp_path):
    """`--limit auto` takes the measured data_driven entry (the smaller of its stability limit
    and kinematic bound), stepped down for the set's own seed: a short set, end to end."""
    from simulation.core.limits import read_limits
    from simulation.core.manifest import verify_set
    from simulation.core.request import SetRequest
    from simulation.pipeline.build import build_set

    entry = read_limits().entry("male", "data_driven", "sensor")
    start = min(entry.limit_rad_p2p, entry.kinematic_bound_rad_p2p)
    request = SetRequest(runner="male", noise="data_driven", injection="sensor", seed=1,
                         levels=3, duration_s=1.5, fps=30, width=160, height=120, limit="auto")
    manifest = verify_set(build_set(request.validated(), tmp_path, workers=1))
    assert manifest.noise.type == "data_driven"
    assert 0 < manifest.maximum.rad_p2p <= start + 1e-12
    assert manifest.levels[-1].amplitude_rad_p2p == manifest.maximum.rad_p2p
    assert not any(level.fell for level in manifest.levels)
    assert manifest.stability.limit_rad_p2p == pytest.approx(entry.limit_rad_p2p)
