"""The stability search on synthetic survival oracles, the set maximum's step-down rule, the
limits.toml schema (as the precompute reads it), the CLI's argument errors, and, once the runner
has measured limits, one recomputed grid point."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from simulation.core.executor import Executor
from simulation.core.limits import lookup, read_raw
from simulation.core.paths import LIMITS_TOML
from simulation.limits.record import measure_and_record
from simulation.limits.search import (
    StabilityError,
    grid_amplitudes,
    required_survivors,
    search_limit,
)
from simulation.limits.set_maximum import step_down
from simulation.limits.store import write_entry
from simulation.limits.trials import StabilityConfig
from tests.support.limits import full_entry

REPO = Path(__file__).resolve().parents[2]


def threshold_oracle(thresholds: list[float], calls: list[list[float]] | None = None):
    """Seed i survives amplitude a when a <= thresholds[i] (a monotone survival curve)."""

    def oracle(amplitudes):
        if calls is not None:
            calls.append(list(amplitudes))
        return [tuple(a <= t for t in thresholds) for a in amplitudes]

    return oracle


def test_required_survivors_is_nine_of_ten():
    assert required_survivors(10, 0.9) == 9
    assert required_survivors(2, 0.9) == 2
    assert required_survivors(40, 0.95) == 38
    with pytest.raises(StabilityError, match="criterion"):
        required_survivors(10, 0.0)
    with pytest.raises(StabilityError, match="seeds"):
        required_survivors(0, 0.9)


def test_grid_has_twelve_points_from_zero_to_top():
    g = grid_amplitudes(3.0)
    assert g.size == 12 and g[0] == 0.0 and g[-1] == 3.0
    assert np.allclose(np.diff(g), 3.0 / 11)
    with pytest.raises(StabilityError, match="grid top"):
        grid_amplitudes(0.0)


def test_monotone_oracle_finds_the_ninth_seed_threshold_to_tolerance():
    # Sorted thresholds: 9 of 10 survive while a <= the second smallest threshold.
    thresholds = [0.31, 0.667, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5, 2.5]
    calls: list[list[float]] = []
    result = search_limit(threshold_oracle(thresholds, calls), top=3.0, n_seeds=10)
    assert result.status == "bracketed"
    assert result.limit <= 0.667 < result.limit + 0.01
    lo, hi = result.bracket
    assert lo <= 0.667 < hi and math.isclose(hi - lo, 3.0 / 11)
    # One batch for the grid, then one amplitude per bisection step.
    assert len(calls[0]) == 12 and all(len(c) == 1 for c in calls[1:])
    assert len(calls) - 1 == math.ceil(math.log2((3.0 / 11) / 0.01))
    # Every bisection point lies inside the bracket, and the curve holds them all, sorted.
    amps = [p.amplitude for p in result.curve()]
    assert amps == sorted(amps) and len(amps) == 12 + len(result.bisection)


def test_non_monotone_oracle_uses_the_first_drop():
    # Survival dips below 9/10 in the grid cell around 0.5, then recovers above 1.0.
    def oracle(amplitudes):
        out = []
        for a in amplitudes:
            n = 8 if 0.45 <= a <= 0.75 else 10
            out.append(tuple(i < n for i in range(10)))
        return out

    result = search_limit(oracle, top=2.2, n_seeds=10)
    assert result.status == "bracketed"
    assert result.bracket == pytest.approx((0.4, 0.6))
    assert 0.44 <= result.limit < 0.45  # not the later recovery


def test_never_dropping_oracle_reports_above_the_grid():
    result = search_limit(threshold_oracle([10.0] * 10), top=3.0, n_seeds=10)
    assert result.status == "above_grid" and result.above_grid
    assert result.limit == 3.0 and result.bisection == ()


def test_failing_without_noise_reports_below_the_grid():
    result = search_limit(threshold_oracle([-1.0] * 10), top=3.0, n_seeds=10)
    assert result.status == "below_grid" and result.limit == 0.0


def test_oracle_with_the_wrong_seed_count_is_refused():
    with pytest.raises(StabilityError, match="oracle"):
        search_limit(lambda amps: [(True,)] * len(amps), top=1.0, n_seeds=2)


def _square(x: int) -> int:
    return x * x


def test_the_executor_keeps_order_in_process_and_on_a_spawn_pool():
    with Executor(workers=1, error=StabilityError) as here:
        assert here.map(_square, [3, 1, 2]) == [9, 1, 4]
    with Executor(workers=2, error=StabilityError) as pool:
        assert pool.map(_square, list(range(6))) == [0, 1, 4, 9, 16, 25]
        assert sorted(pool.completed(_square, [1, 2, 3])) == [1, 4, 9]
    with pytest.raises(StabilityError, match="workers"):
        Executor(workers=0, error=StabilityError)


def test_config_names_the_bad_parameter():
    with pytest.raises(StabilityError, match="runner"):
        StabilityConfig(runner="robot", noise="white")
    with pytest.raises(StabilityError, match="noise"):
        StabilityConfig(runner="male", noise="pink")
    with pytest.raises(StabilityError, match="injection"):
        StabilityConfig(runner="male", noise="white", injection="kinematic")
    with pytest.raises(StabilityError, match="seeds"):
        StabilityConfig(runner="male", noise="white", seeds=(1, 1))
    with pytest.raises(StabilityError, match="criterion"):
        StabilityConfig(runner="male", noise="white", criterion=1.0)
    with pytest.raises(StabilityError, match="n_coarse"):
        StabilityConfig(runner="male", noise="white", n_coarse=6)
    assert StabilityConfig(runner="male", noise="white").criterion_text() == (
        "the monotone fit of survival over 20 seeds stays at or above 90% for 10 s"
    )


# ---- the set's maximum ------------------------------------------------------------------------


def test_set_maximum_is_the_smaller_of_limit_and_bound():
    ok = step_down(
        0.65, 1.2, seed=1, stability_seeds=range(10), n_levels=10, level_survives=lambda a: True
    )
    assert ok.value == 0.65 and ok.won == "stability_limit" and ok.steps_down == 0
    ok = step_down(
        1.5, 1.2, seed=1, stability_seeds=range(10), n_levels=10, level_survives=lambda a: True
    )
    assert ok.value == 1.2 and ok.won == "kinematic_bound"


def test_set_maximum_steps_down_until_every_level_of_the_seed_survives():
    # This seed falls at 0.615 rad and above, and also at one isolated level amplitude.
    def survives(a: float) -> bool:
        return a < 0.615 and not math.isclose(a, 0.61 * 8 / 9)

    m = step_down(
        0.65, None, seed=3, stability_seeds=range(10), n_levels=10, level_survives=survives
    )
    assert m.won == "set_seed"
    assert m.steps_down == 5 and math.isclose(m.value, 0.60)
    assert m.fell_levels == (9,)
    assert all(survives(k / 9 * m.value) for k in range(1, 10))
    assert "stepped down 5" in m.how


def test_set_maximum_refuses_a_seed_outside_the_stability_seeds():
    with pytest.raises(StabilityError, match="seed"):
        step_down(
            0.65,
            None,
            seed=42,
            stability_seeds=range(10),
            n_levels=10,
            level_survives=lambda a: True,
        )


# ---- limits.toml ----------------------------------------------------------------------------


def _entry(limit: float) -> dict:
    return full_entry(limit_rad_p2p=limit, criterion="at least 2 of 2 seeds survive 10 s")


def test_limits_toml_round_trip_and_the_precompute_reads_it(tmp_path: Path):
    from simulation.pipeline.maximum import read_limit

    path = tmp_path / "limits.toml"
    write_entry(_entry(0.6), runner="male", noise="white", injection="sensor", path=path)
    write_entry(
        _entry(0.3), runner="male", noise="white", injection="sensor", resample_hz=60.0, path=path
    )
    write_entry(_entry(0.7), runner="female", noise="in_phase_sine", injection="sensor", path=path)
    # Rewriting the default rate keeps the other rate's sub-table.
    write_entry(_entry(0.61), runner="male", noise="white", injection="sensor", path=path)
    table = read_raw(path)
    assert table["schema"] == "stridelab.limits/2"
    assert lookup(table, "male", "white", "sensor")["limit_rad_p2p"] == 0.61
    assert lookup(table, "male", "white", "sensor", 60.0)["limit_rad_p2p"] == 0.3
    assert lookup(table, "male", "white", "sensor", 90.0) is None
    assert lookup(table, "female", "in_phase_sine", "sensor")["limit_rad_p2p"] == 0.7
    assert read_limit("male", "white", "sensor", path).limit_rad_p2p == 0.61


# ---- the CLI --------------------------------------------------------------------------------


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "app", "stability", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--runner", "robot", "--noise", "white"], "runner"),
        (["--runner", "male", "--noise", "pink"], "noise"),
        (["--runner", "male", "--noise", "white", "--seeds", "1"], "seeds"),
        (["--runner", "male", "--noise", "white", "--criterion", "1"], "criterion"),
        (["--runner", "male", "--noise", "white", "--resample-hz", "-3"], "resample"),
        (["--runner", "male", "--noise", "white", "--workers", "0"], "workers"),
    ],
)
def test_cli_rejects_bad_arguments_with_exit_2(args, needle):
    proc = _cli(*args)
    assert proc.returncode == 2, proc.stderr
    assert needle in proc.stderr and "Traceback" not in proc.stderr


# ---- one grid point against the measured limits ---------------------------------------------


def _measured_entry():
    table = read_raw(LIMITS_TOML) if LIMITS_TOML.is_file() else {}
    for runner in ("male", "female"):
        entry = lookup(table, runner, "in_phase_sine", "sensor")
        if entry and entry.get("curve_amplitude"):
            return runner, entry
    return None, None


def test_one_grid_point_with_two_seeds_matches_limits_toml():
    from simulation.limits.trials import recheck_grid_point
    from simulation.runner.simulate import load_params

    runner, entry = _measured_entry()
    # A committed runner whose limit is missing or was measured on other params would publish a
    # limit that is not its own: in CI that fails rather than skips.
    stale = None
    if entry is None:
        stale = "limits.toml has no measured in_phase_sine sensor limit"
    elif entry["params_sha256"] != load_params(runner).sha256:
        stale = f"{runner}'s params changed since its limit was measured: rerun the search"
    if stale:
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(stale)
        pytest.skip(stale)
    amplitude, outcomes = recheck_grid_point(runner, "in_phase_sine", "sensor", entry)
    assert len(outcomes) == 2
    for seed, recorded, now in outcomes:
        assert now == recorded, (seed, amplitude)


# ---- the pipeline on a synthetic simulation ---------------------------------------------------


def _synthetic_run(config, seed, perturbation, *, record=False):
    """A stand-in for simulate(): a kinematic arm swing of 0.7 s cycles (shoulder y 1.1 rad p2p)
    that "falls" when the reference DOF's perturbation ever exceeds 0.1 + 0.02 * seed rad."""
    import simulation.limits.trials as stability
    from simulation.bodies.humanoid import TIMESTEP_S, build_spec
    from simulation.core.dofs import DOF_NAMES
    from simulation.runner.simulate import ARM_DESIRED_DOFS, Trajectory

    model = build_spec(config.runner).compile()
    warmup_s = 0.7 if config.warmup_s is None else config.warmup_s
    warm = round(warmup_s / TIMESTEP_S)
    n = warm + round(config.horizon_s / TIMESTEP_S) + 1
    t = (np.arange(n) - warm) * TIMESTEP_S
    u = (t + warmup_s) / 0.7
    qadr = {d: int(model.jnt_qposadr[model.joint(d).id]) for d in DOF_NAMES}
    vadr = {d: int(model.jnt_dofadr[model.joint(d).id]) for d in DOF_NAMES}
    qpos = np.tile(model.qpos0, (n, 1))
    swing = {
        "shoulder_l_y": 0.55,
        "shoulder_r_y": -0.55,
        "shoulder_l_x": 0.1,
        "shoulder_r_x": 0.1,
        "shoulder_l_z": 0.04,
        "shoulder_r_z": 0.04,
        "elbow_l_y": 0.08,
        "elbow_r_y": -0.08,
    }
    for d, a in swing.items():
        qpos[:, qadr[d]] = a * np.cos(2 * np.pi * u) + (1.4 if d.startswith("elbow") else 0.1)
    fell_at = None
    if perturbation is not None:
        from scipy.signal import lfilter

        # The servo's target shift (rad), held between control steps, followed through a
        # first-order lag of 0.05 s; a fall when the reference DOF's shift passes the threshold.
        k = np.array([stability.reference_gain_nm_per_rad(d) for d in perturbation.dofs])
        shift = np.zeros((n, len(perturbation.dofs)))
        for i in range(warm, n, 3):
            v = np.asarray(perturbation(t[i], u[i]))
            shift[i : i + 3] = -v if perturbation.injection == "sensor" else v / k
        a = TIMESTEP_S / 0.05
        lagged = lfilter([a], [1.0, a - 1.0], shift, axis=0)
        j = perturbation.dofs.index("shoulder_l_y")
        over = np.flatnonzero(np.abs(lagged[:, j]) > 0.1 + 0.02 * seed)
        fell_at = int(over[0]) if over.size else None
        for c, d in enumerate(perturbation.dofs):
            qpos[:, qadr[d]] += lagged[:, c]
    m = n if fell_at is None else fell_at + 1
    arm = qpos[:, [qadr[d] for d in ARM_DESIRED_DOFS]]
    return Trajectory(
        runner=config.runner,
        timestep_s=TIMESTEP_S,
        warmup_s=warm * TIMESTEP_S,
        times_s=t[:m],
        qpos=qpos[:m],
        qvel=np.zeros((m, model.nv)),
        foot_force_n=np.zeros((m, 2)),
        cycle_u=u[:m],
        fell=fell_at is not None,
        fell_at_s=None if fell_at is None else t[m - 1],
        fall_reason=None,
        touchdowns=[],
        model_xml="",
        params_sha256=stability.runner_params(config.runner, config.params_path).sha256,
        command_speed_m_s=3.5,
        qpos_adr=qadr,
        qvel_adr=vadr,
        arm_desired_rad=arm[:m] if record else None,
    )


def test_pipeline_on_a_synthetic_simulation(tmp_path: Path, monkeypatch):
    import simulation.limits.trials as stability
    from research.validate_stability import write_docs
    from simulation.limits.set_maximum import set_maximum_for
    from simulation.pipeline.maximum import read_limit

    monkeypatch.setattr(stability, "run_seed", _synthetic_run)
    path = tmp_path / "limits.toml"
    config = StabilityConfig(
        runner="male",
        noise="in_phase_sine",
        seeds=(0, 1, 2, 3),
        criterion=0.75,
        horizon_s=3.0,
        warmup_s=0.7,
        resamples=200,
    )
    m = measure_and_record(config, workers=1, path=path)
    s = m.result.search
    assert m.result.reference_dof == "shoulder_l_y"
    assert m.result.reference_p2p_rad == pytest.approx(1.1, rel=0.02)  # 30 fps samples
    assert s.status == "estimated" and 0.2 <= s.limit <= 0.45
    # |theta_p| <= A / 2, so every seed survives 0.2 rad; the fit crosses 75% just above.
    survivors = dict(zip(s.amplitudes, s.survivors, strict=True))
    assert all(n == 4 for a, n in survivors.items() if a <= 0.2)
    assert s.ci95[0] <= s.limit <= s.ci95[1]
    entry = read_limit("male", "in_phase_sine", "sensor", path)
    assert entry.limit_rad_p2p == s.limit
    assert entry.limit_ci95 == list(s.ci95) and entry.bootstrap_resamples == 200
    assert entry.kinematic_bound_rad_p2p == m.bound.search.limit
    assert entry.seeds == [0, 1, 2, 3] and len(entry.grid_amplitude) == 13
    assert set(entry.grid_amplitude) <= set(entry.curve_amplitude)
    assert len(entry.curve_amplitude) > 13  # the finer steps near the drop
    assert entry.curve_survivors == s.survivors
    assert entry.curve_fit == list(s.fit) and entry.status == "estimated"
    # The set's maximum for seed 3 (the most robust) is the limit; it never exceeds the bound.
    sm = set_maximum_for("male", "in_phase_sine", "sensor", 3, path=path)
    assert sm.value <= min(s.limit, m.bound.search.limit) + 1e-12
    # A limit measured with other params is refused, not used.
    stale = entry.model_copy(update={"params_sha256": "0" * 64}).to_toml()
    write_entry(
        stale,
        runner="male",
        noise="in_phase_sine",
        injection="sensor",
        path=tmp_path / "stale.toml",
    )
    with pytest.raises(StabilityError, match="other params"):
        set_maximum_for("male", "in_phase_sine", "sensor", 3, path=tmp_path / "stale.toml")
    # The make-test recheck agrees with what was recorded, and sees a doctored record.
    from simulation.limits.trials import recheck_grid_point

    amp, outcomes = recheck_grid_point("male", "in_phase_sine", "sensor", entry.to_toml())
    assert amp > 0 and all(rec == now for _s, rec, now in outcomes)
    i = entry.curve_amplitude.index(amp)
    doctored = entry.to_toml()
    doctored["curve_fell_seeds"][i] = [] if entry.curve_fell_seeds[i] else [0, 1, 2, 3]
    _amp, bad = recheck_grid_point("male", "in_phase_sine", "sensor", doctored)
    assert any(rec != now for _s, rec, now in bad)
    docs = tmp_path / "stability.md"
    write_docs(path, docs, figures=tmp_path / "figures")
    text = docs.read_text()
    assert (tmp_path / "figures" / "stability-male-sensor.png").is_file()
    assert "![male sensor](figures/stability-male-sensor.png)" in text
    lo, hi = s.ci95
    assert f"| male | in_phase_sine | sensor | {s.limit:.3f} | {lo:.3f} to {hi:.3f} | rad |" in text


def test_cli_measures_and_writes_the_entry(tmp_path: Path, monkeypatch, capsys):
    import simulation.limits.trials as stability
    from app.cli import main

    monkeypatch.setattr(stability, "run_seed", _synthetic_run)
    path = tmp_path / "limits.toml"
    status = main(
        [
            "stability",
            "--runner",
            "female",
            "--noise",
            "white",
            "--seeds",
            "4",
            "--criterion",
            "0.75",
            "--horizon-s",
            "3",
            "--workers",
            "1",
            "--limits",
            str(path),
        ]
    )
    out = capsys.readouterr().out
    assert status == 0
    entry = lookup(read_raw(path), "female", "white", "sensor")
    assert f"stability limit: {entry['limit_rad_p2p']:.4f} rad p2p on shoulder_l_y" in out
    assert "95% CI" in out and entry["limit_ci95"][0] <= entry["limit_rad_p2p"]
    assert "kinematic bound:" in out and f"written to {path}" in out


def test_injection_comparison_on_a_synthetic_simulation(monkeypatch):
    import simulation.limits.trials as stability
    from research import injection_compare
    from research.injection_compare import compare_injections
    from simulation.bodies.humanoid import TIMESTEP_S

    monkeypatch.setattr(stability, "run_seed", _synthetic_run)
    monkeypatch.setattr(injection_compare, "run_seed", _synthetic_run)
    c = compare_injections(
        "male", seeds=(0, 1), horizon_s=3.0, workers=1, sensor_amplitude_rad=0.05
    )
    assert c.sensor_amplitude_rad == 0.05
    # Torque noise is redrawn every physics step (the paper's), not held for a control period.
    assert c.torque_resample_hz == pytest.approx(1.0 / TIMESTEP_S)
    assert c.fell == {"sensor": 0, "torque": 0}
    assert c.matched
    assert abs(c.rms_deviation_torque_rad / c.rms_deviation_sensor_rad - 1) <= 0.03
    assert c.jerk_video["nominal"] < c.jerk_video["sensor"]
    assert c.torque_amplitude_nm > 0 and c.videos == {}
    # At the paper's preferred level this stand-in falls before white torque noise disturbs the
    # arms as much: the comparison says so instead of reporting an unmatched pair as matched.
    c = compare_injections("male", seeds=(0, 1), horizon_s=3.0, workers=1)
    assert c.sensor_amplitude_rad == pytest.approx(0.17 * c.reference_p2p_rad)
    assert not c.matched and c.note.startswith("not matched")


@pytest.mark.parametrize(("resample_hz", "expected"), [(30.0, "control"), (900.0, "physics")])
def test_a_redraw_faster_than_the_control_rate_is_evaluated_every_physics_step(
    monkeypatch, resample_hz, expected
):
    import simulation.limits.trials as stability

    seen = {}

    def fake_simulate(runner, **kwargs):
        seen["rate"] = kwargs["perturbation_rate"]
        return None

    monkeypatch.setattr(stability, "simulate", fake_simulate)
    config = stability.StabilityConfig(runner="male", noise="white", injection="torque",
                                       seeds=(0,), resample_hz=resample_hz)  # fmt: skip
    stability.run_seed(config, 0, None)
    assert seen["rate"] == expected


def test_validate_selection_by_runner_and_cell():
    from research.validate_stability import NOISES, selected_combos
    from simulation.core.vocabulary import RUNNER_INJECTIONS as INJECTIONS

    every = selected_combos(None, None)
    assert len(every) == 2 * len(NOISES) * len(INJECTIONS)
    assert every[0] == ("male", "in_phase_sine", "sensor")  # the paper's cell first
    male = selected_combos(None, ["male"])
    assert {c[0] for c in male} == {"male"} and len(male) == len(NOISES) * len(INJECTIONS)
    both = selected_combos(["female:white:torque"], ["male"])
    assert ("female", "white", "torque") in both and len(both) == len(male) + 1
    with pytest.raises(SystemExit, match="runner:noise:injection"):
        selected_combos(["male:white"], None)
    again = selected_combos(["male:white:torque"], ["male"])
    assert len(again) == len(male) and set(again) == set(male)  # measured once


def test_a_schema_1_bisection_entry_still_reads(tmp_path: Path):
    from simulation.core.limits import read_limits

    path = tmp_path / "limits.toml"
    path.write_text('schema = "stridelab.limits/1"\n' + __import__("tomli_w").dumps(
        {"male": {"white": {"sensor": full_entry(status="bracketed", tolerance=0.01,
                                                 bracket=[0.4, 0.6])}}}))  # fmt: skip
    entry = read_limits(path).entry("male", "white", "sensor")
    assert entry.status == "bracketed" and entry.tolerance == 0.01
    assert entry.limit_ci95 == [] and entry.curve_fit == []
