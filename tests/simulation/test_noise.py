"""Properties of the noise generators (simulation/noise/signals.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from simulation.core.dofs import ARM_NOISE_DOFS
from simulation.core.manifest import NoiseInfo
from simulation.core.vocabulary import IN_PHASE_TYPES
from simulation.core.vocabulary import SYNTHETIC_NOISE_TYPES as NOISE_TYPES
from simulation.noise.scaling import full_cycles
from simulation.noise.signals import (
    NoiseError,
    NoiseSpec,
    knot_phases_from_nominal,
    noise_rad,
    unit_signals,
)

FAST = settings(
    max_examples=12,
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
seeds = st.integers(min_value=0, max_value=2**63 - 1)
phase_pairs = st.tuples(
    st.floats(min_value=0.0, max_value=0.99), st.floats(min_value=0.05, max_value=0.95)
).map(lambda p: (p[0], (p[0] + p[1]) % 1.0))


def _signals(noise_type: str, seed: int, phases=(0.3, 0.8), **kw):
    spec = NoiseSpec(noise_type, seed=seed, **kw)
    knot_phases = {d: phases for d in spec.dofs} if noise_type in IN_PHASE_TYPES else None
    return spec, unit_signals(spec, duration_s=10.0, knot_phases=knot_phases)


def _grid(domain: str, x_max: float, n: int) -> np.ndarray:
    return np.linspace(0.0, x_max, n)


# ---------------------------------------------------------------------------------- bounds, mean


@FAST
@given(seed=seeds, noise_type=st.sampled_from(NOISE_TYPES), interpolate=st.booleans())
def test_unit_signals_stay_within_half_unit(seed, noise_type, interpolate):
    _, signals = _signals(noise_type, seed, interpolate=interpolate)
    x = _grid("", 40.0, 20001)
    for signal in signals.values():
        values = signal(x)
        assert np.all(np.abs(values) <= 0.5)


@pytest.mark.parametrize("noise_type", ["white", *IN_PHASE_TYPES])
def test_iid_draws_have_mean_near_zero_and_fill_the_range(noise_type):
    _, signals = _signals(noise_type, seed=11)
    x_max = 20000 / 30 if noise_type == "white" else 10000.0
    for signal in signals.values():
        _, draws = signal.knots(x_max)
        n = draws.size
        assert n >= 20000
        # Uniform on [-1/2, 1/2]: sd 1 / sqrt(12); four standard errors of the mean.
        assert abs(draws.mean()) < 4 / math.sqrt(12 * n)
        assert draws.min() < -0.49 and draws.max() > 0.49
        assert abs(draws.var() - 1 / 12) < 0.005


def test_sinusoidal_mean_near_zero_and_reaches_its_envelope():
    _, signals = _signals("sinusoidal", seed=5)
    t = np.arange(0.0, 2000.0, 0.01)
    for signal in signals.values():
        values = signal(t)
        assert abs(values.mean()) < 0.01
        assert np.abs(values).max() > 0.45


# ------------------------------------------------------------------------------- reproducibility


@FAST
@given(seed=seeds, other=seeds, noise_type=st.sampled_from(NOISE_TYPES))
def test_same_seed_same_noise_other_seed_other_noise(seed, other, noise_type):
    x = _grid("", 12.0, 1201)
    _, first = _signals(noise_type, seed)
    _, again = _signals(noise_type, seed)
    for dof in first:
        assert np.array_equal(first[dof](x), again[dof](x))
    if other != seed:
        _, different = _signals(noise_type, other)
        for dof in first:
            assert not np.allclose(first[dof](x), different[dof](x))


@pytest.mark.parametrize("noise_type", NOISE_TYPES)
def test_values_do_not_depend_on_duration_hint_or_query_order(noise_type):
    spec = NoiseSpec(noise_type, seed=3)
    phases = {d: (0.2, 0.7) for d in spec.dofs}
    short = unit_signals(spec, duration_s=0.5, knot_phases=phases)
    long = unit_signals(spec, duration_s=500.0, knot_phases=phases)
    x = np.linspace(0.0, 60.0, 3001)
    for dof in spec.dofs:
        late_first = short[dof](np.array([59.0]))  # extends the draws out of order
        assert np.array_equal(short[dof](x), long[dof](x))
        assert late_first[0] == long[dof](59.0)


@pytest.mark.parametrize("noise_type", NOISE_TYPES)
def test_dofs_are_keyed_by_name_and_independent(noise_type):
    x = np.linspace(0.0, 300.0, 30001)
    phases = {d: (0.2, 0.7) for d in ARM_NOISE_DOFS}
    full = unit_signals(NoiseSpec(noise_type, seed=9), duration_s=10, knot_phases=phases)
    subset = ("elbow_r_y", "shoulder_l_x")
    fewer = unit_signals(
        NoiseSpec(noise_type, seed=9, dofs=subset), duration_s=10, knot_phases=phases
    )
    for dof in subset:
        assert np.array_equal(full[dof](x), fewer[dof](x))
    a, b = full["shoulder_l_y"](x), full["shoulder_r_y"](x)
    assert abs(np.corrcoef(a, b)[0, 1]) < 0.2


@pytest.mark.parametrize("noise_type", NOISE_TYPES)
@pytest.mark.parametrize("interpolate", [False, True])
def test_scalar_calls_match_array_calls(noise_type, interpolate):
    _, signals = _signals(noise_type, seed=1, interpolate=interpolate)
    signal = signals["shoulder_r_y"]
    # Includes draw boundaries (k / 30) and points beyond the first batch of draws.
    x = np.concatenate([np.linspace(0.0, 25.0, 1001), np.arange(200) / 30])
    scalars = [signal(float(v)) for v in x]
    assert all(isinstance(v, float) for v in scalars)
    assert np.allclose(np.array(scalars), signal(x), rtol=0, atol=1e-12)
    assert isinstance(signal(np.float64(1.5)), float)
    with pytest.raises(NoiseError):
        signal(-1)
    with pytest.raises(NoiseError):
        signal(float("nan"))


# ------------------------------------------------------------------------------------------ white


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_white_draws_are_uncorrelated_at_lags_1_to_10(seed):
    _, signals = _signals("white", seed)
    for signal in signals.values():
        _, draws = signal.knots(8192 / 30)
        n = draws.size
        assert n >= 4096
        centred = draws - draws.mean()
        denom = np.dot(centred, centred)
        for lag in range(1, 11):
            r = np.dot(centred[:-lag], centred[lag:]) / denom
            assert abs(r) < 3 / math.sqrt(n), (signal.dof, lag, r)


@FAST
@given(seed=seeds, rate=st.floats(min_value=1.0, max_value=240.0))
def test_white_is_held_between_draws_and_frames_see_their_own_draw(seed, rate):
    _, signals = _signals("white", seed, resample_hz=rate)
    signal = signals["shoulder_r_y"]
    times, draws = signal.knots(20.0)
    assert np.array_equal(times, np.arange(draws.size) / rate)
    # Exactly at each draw time (where t * rate may round below k) and just before the next one.
    assert np.array_equal(signal(times), draws)
    assert np.array_equal(signal(times[:-1] + 0.999 / rate), draws[:-1])


@FAST
@given(seed=seeds, rate=st.floats(min_value=1.0, max_value=240.0))
def test_interpolated_white_is_continuous_and_passes_through_its_draws(seed, rate):
    _, signals = _signals("white", seed, resample_hz=rate, interpolate=True)
    signal = signals["elbow_l_y"]
    assert signal.continuous
    times, draws = signal.knots(10.0)
    assert np.allclose(signal(times), draws, atol=1e-6)
    dt = 1e-3 / rate
    t = np.arange(0.0, 3.0, dt)
    # Draws differ by at most 1, so the slope is at most `rate`.
    assert np.abs(np.diff(signal(t))).max() <= rate * dt * (1 + 1e-6) + 1e-12


# ------------------------------------------------------------------------------------- sinusoidal


@FAST
@given(
    seed=seeds,
    f_min=st.floats(min_value=0.2, max_value=2.0),
    width=st.floats(min_value=0.0, max_value=3.0),
    key_hz=st.floats(min_value=0.25, max_value=4.0),
)
def test_sinusoidal_frequency_stays_in_its_band(seed, f_min, width, key_hz):
    f_max = f_min + width
    _, signals = _signals(
        "sinusoidal", seed, sine_freq_min_hz=f_min, sine_freq_max_hz=f_max, sine_key_hz=key_hz
    )
    dt = 0.0005
    t = np.arange(0.0, 60.0, dt)
    for signal in list(signals.values())[:3]:
        values = signal(t)
        crossings = t[np.flatnonzero(np.signbit(values[:-1]) != np.signbit(values[1:]))]
        gaps = np.diff(crossings)
        # Between zero crossings phi advances by pi: half a cycle at a frequency within the band.
        assert gaps.min() >= 0.5 / f_max - 2 * dt
        assert gaps.max() <= 0.5 / f_min + 2 * dt
        # Continuous: |d/dt a sin phi| <= |a'| + a phi', a' <= (pi / 2) * 0.5 * key_hz.
        slope = 0.5 * (math.pi / 2) * key_hz + 0.5 * 2 * math.pi * f_max
        assert np.abs(np.diff(values)).max() <= slope * dt * 1.001


def test_sinusoidal_default_band_is_the_issues():
    spec = NoiseSpec("sinusoidal")
    assert (spec.sine_freq_min_hz, spec.sine_freq_max_hz, spec.sine_key_hz) == (0.5, 3.0, 1.0)
    _, amp_keys = unit_signals(spec, duration_s=10)["shoulder_r_y"].knots(5000.0)
    assert amp_keys.min() >= 0.0 and amp_keys.max() <= 0.5 and amp_keys.max() > 0.49


# --------------------------------------------------------------------------------------- in phase


def _nominal(phase_max: float, n_cycles: int, per_cycle: int):
    """A shoulder-like swing (rad): maximum at `phase_max`, minimum half a cycle later."""
    # Samples sit half a sample off the cycle boundaries, so no extremum is ambiguous between
    # two cycles.
    u = (np.arange(n_cycles * per_cycle + 1) + 0.5) / per_cycle + 0.37
    return u, 0.75 * np.cos(2 * np.pi * (u - phase_max)) + 0.1


@FAST
@given(
    seed=seeds,
    noise_type=st.sampled_from(IN_PHASE_TYPES),
    k_max=st.integers(min_value=0, max_value=99),
)
def test_in_phase_knots_sit_exactly_at_the_nominal_extrema(seed, noise_type, k_max):
    per_cycle = 100
    u, nominal = _nominal((k_max + 0.5) / per_cycle + 0.37, n_cycles=12, per_cycle=per_cycle)
    phases = knot_phases_from_nominal(u, nominal)
    spec = NoiseSpec(noise_type, seed=seed, dofs=("shoulder_r_y",))
    signal = unit_signals(spec, duration_s=10, knot_phases={"shoulder_r_y": phases})["shoulder_r_y"]
    positions, values = signal.knots(float(u[-1]))
    cycles = full_cycles(u)
    extrema = set()
    for idx in cycles:
        extrema |= {idx[np.argmax(nominal[idx])], idx[np.argmin(nominal[idx])]}
    half = 0.5 / per_cycle
    in_full = (positions > u[cycles[0][0]] - half) & (positions < u[cycles[-1][-1]] + half)
    positions, values = positions[in_full], values[in_full]
    nearest = np.abs(u[:, None] - positions[None, :]).argmin(axis=0)
    assert set(nearest) == extrema
    assert len(extrema) == 2 * len(cycles)
    assert np.allclose(signal(u[nearest]), values, atol=1e-9)
    # Monotone between knots: the perturbation's extremes fall on the knots, i.e. on the extrema
    # of the movement (the paper's "maximum amplitude at the extrema").
    sampled = signal(u)
    for a, b in zip(nearest[:-1], nearest[1:], strict=True):
        steps = np.diff(sampled[a : b + 1])
        assert np.all(steps >= -1e-12) or np.all(steps <= 1e-12)


@FAST
@given(seed=seeds, noise_type=st.sampled_from(IN_PHASE_TYPES), phases=phase_pairs)
def test_in_phase_is_continuous_with_bounded_slope(seed, noise_type, phases):
    assume_gap = min(abs(phases[0] - phases[1]), 1 - abs(phases[0] - phases[1]))
    _, signals = _signals(noise_type, seed, phases=phases)
    du = 1e-4
    u = np.arange(0.0, 8.0, du)
    factor = math.pi / 2 if noise_type == "in_phase_sine" else 1.0
    for signal in signals.values():
        assert signal.continuous and signal.domain == "cycle_u"
        # Knot values differ by at most 1 across a gap of at least `assume_gap` cycles.
        assert np.abs(np.diff(signal(u))).max() <= factor * du / assume_gap * 1.0001 + 1e-12


def test_in_phase_sine_is_flat_at_its_knots():
    _, signals = _signals("in_phase_sine", seed=2, phases=(0.25, 0.75))
    signal = signals["shoulder_l_y"]
    positions, _ = signal.knots(6.0)
    h = 1e-6
    for p in positions[1:-1]:
        left = (signal(p) - signal(p - h)) / h
        right = (signal(p + h) - signal(p)) / h
        assert abs(left) < 1e-4 and abs(right) < 1e-4


def test_knot_phases_average_on_the_circle():
    # Maxima alternating just before and just after phase 0 average to phase 0, not 0.5.
    per_cycle = 200
    u = np.arange(10 * per_cycle + 1) / per_cycle
    frac = u % 1.0
    shift = np.where(np.floor(u) % 2 == 0, 0.02, -0.02)
    nominal = np.cos(2 * np.pi * (frac - shift))
    phase_max, phase_min = knot_phases_from_nominal(u, nominal)
    assert min(phase_max, 1 - phase_max) < 1e-9
    assert abs(phase_min - 0.5) < 1e-9


def test_knot_phases_need_a_full_cycle_and_a_moving_dof():
    u = np.linspace(0.2, 0.9, 50)
    with pytest.raises(NoiseError, match="cycle_u"):
        knot_phases_from_nominal(u, np.sin(u))
    u = np.linspace(0.0, 3.0, 301)
    with pytest.raises(NoiseError, match="nominal_rad"):
        knot_phases_from_nominal(u, np.zeros_like(u))
    with pytest.raises(NoiseError, match="nominal_rad"):
        knot_phases_from_nominal(u, np.full_like(u, np.nan))


# ----------------------------------------------------------------------- common random numbers


@FAST
@given(
    seed=seeds,
    noise_type=st.sampled_from(NOISE_TYPES),
    a1=st.floats(min_value=0.01, max_value=1.0),
    a2=st.floats(min_value=0.01, max_value=1.0),
)
def test_levels_differ_only_in_amplitude(seed, noise_type, a1, a2):
    spec, signals = _signals(noise_type, seed)
    t = np.linspace(0.0, 10.0, 301)
    u = t / 0.7
    scale = {d: s for d, s in zip(spec.dofs, np.linspace(0.07, 1.0, len(spec.dofs)), strict=True)}
    first = noise_rad(signals, times_s=t, cycle_u=u, amplitude_rad_p2p=a1, scale=scale)
    second = noise_rad(signals, times_s=t, cycle_u=u, amplitude_rad_p2p=a2, scale=scale)
    assert np.allclose(first * a2, second * a1, rtol=1e-12, atol=1e-15)
    for j, dof in enumerate(spec.dofs):
        x = u if signals[dof].domain == "cycle_u" else t
        assert np.allclose(first[:, j], a1 * scale[dof] * signals[dof](x))
        assert np.abs(first[:, j]).max() <= a1 * scale[dof] / 2 + 1e-15


# ----------------------------------------------------------------------------------- bad input


def test_bad_settings_name_their_parameter():
    with pytest.raises(NoiseError, match="type"):
        NoiseSpec("pink")
    with pytest.raises(NoiseError, match="dofs.*wrist_q_y"):
        NoiseSpec("white", dofs=("wrist_q_y",))
    with pytest.raises(NoiseError, match="dofs"):
        NoiseSpec("white", dofs=())
    for bad in (0.0, -30.0, float("nan"), float("inf")):
        with pytest.raises(NoiseError, match="resample_hz"):
            NoiseSpec("white", resample_hz=bad)
    with pytest.raises(NoiseError, match="seed"):
        NoiseSpec("white", seed=-1)
    with pytest.raises(NoiseError, match="sine_freq_min_hz"):
        NoiseSpec("sinusoidal", sine_freq_min_hz=4.0, sine_freq_max_hz=3.0)
    with pytest.raises(NoiseError, match="duration_s"):
        unit_signals(NoiseSpec("white"), duration_s=float("nan"))
    with pytest.raises(NoiseError, match="knot_phases"):
        unit_signals(NoiseSpec("in_phase_sine"), duration_s=10)
    with pytest.raises(NoiseError, match="knot_phases"):
        unit_signals(
            NoiseSpec("in_phase_sine", dofs=("elbow_r_y",)),
            duration_s=10,
            knot_phases={"elbow_r_y": (0.4, 0.4)},
        )


def test_bad_amplitude_and_queries_name_their_parameter():
    spec, signals = _signals("white", seed=0)
    t = np.linspace(0, 1, 11)
    scale = dict.fromkeys(spec.dofs, 1.0)
    for bad in (-0.1, float("nan")):
        with pytest.raises(ValueError, match="amplitude_rad_p2p"):
            noise_rad(signals, times_s=t, cycle_u=None, amplitude_rad_p2p=bad, scale=scale)
    with pytest.raises(NoiseError, match="time_s"):
        signals["elbow_r_y"](-0.5)
    _, in_phase = _signals("in_phase_triangle", seed=0)
    with pytest.raises(NoiseError, match="cycle_u"):
        noise_rad(in_phase, times_s=t, cycle_u=None, amplitude_rad_p2p=0.1, scale=scale)


@pytest.mark.parametrize("noise_type", NOISE_TYPES)
def test_to_manifest_is_a_valid_noise_section(noise_type):
    spec = NoiseSpec(noise_type, seed=42, resample_hz=20.0)
    section = spec.to_manifest()
    info = NoiseInfo(injection="sensor", **section)
    assert info.type == noise_type and info.seed == 42 and info.dofs == list(spec.dofs)
    assert (info.resample_hz == 20.0) == (noise_type == "white")


def test_to_manifest_records_the_knot_phases_of_in_phase_noise():
    spec = NoiseSpec("in_phase_sine", dofs=("shoulder_r_y", "elbow_r_y"))
    phases = {"shoulder_r_y": (0.25, 0.75), "elbow_r_y": (0.1, 0.6)}
    section = spec.to_manifest(knot_phases=phases)
    assert section["parameters"]["knot_phases"]["elbow_r_y"] == {"max": 0.1, "min": 0.6}
    NoiseInfo(injection="kinematic", **section)
    assert "knot_phases" not in NoiseSpec("white").to_manifest(knot_phases=phases)["parameters"]
