"""The stability limit: the largest noise amplitude a simulated runner tolerates (paper section 4).

For one runner, noise type, injection and resample rate, survival over seeds (default 20 seeds,
10 s counted after the warm-up) is measured on a grid of 13 amplitudes from 0 to twice the
reference DOF's nominal peak-to-peak range and 8 more inside the cells where it drops; the
survival curve is fitted monotonically and the limit is the amplitude at 90% survival, with a
bootstrap 95% CI over the seeds (`simulation.limits.survival`). A runner whose fit never drops
below 90% on the grid has its limit reported as "above the grid" (the grid's top, a lower bound);
one that already fails without noise as "below the grid" (limit 0).

The curve logic (`measure_curve`) is pure and takes a survival oracle, so it is tested with
synthetic oracles; `measure_limit` is the oracle that simulates, one task per (amplitude, seed),
on a spawn process pool or a Dask cluster. The kinematic bound (`simulation.limits.kinematic_bound`)
keeps the grid-and-bisection search of `simulation.limits.search`: its answer is deterministic.

A seed means what it means for a stimulus set with that seed: the same initial state
(`simulation.pipeline.simulation_rng`), the same unperturbed run, the same scale table and
in-phase knots, the same noise draws (`NoisePerturbation`). So a set whose seed is one of the
stability seeds has, at each amplitude, exactly the run the search simulated.

Amplitude units: for `sensor` injection rad peak-to-peak on the reference DOF (scale 1.0), the other
DOFs scaled by the runner's own scale table. For `torque` injection N m peak-to-peak on the
reference DOF, scaled the same way (what the precompute's `NoisePerturbation` applies); its grid and
tolerance are the sensor ones times the reference servo's proportional gain k (N m / rad), so the
two injections are searched over the same equivalent range (tau_p = -k theta_p is sensor noise).

The store the results go to: `simulation.core.limits` (schema) and `simulation.limits.store`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from simulation.bodies.humanoid import DEFAULT_GAINS, TIMESTEP_S, joint_kind
from simulation.core.amplitude import pct_of_nominal
from simulation.core.dofs import ARM_NOISE_DOFS
from simulation.core.executor import Executor
from simulation.core.limits import DEFAULT_RESAMPLE_HZ
from simulation.core.paths import mocap_dir
from simulation.core.vocabulary import NOISE_TYPES, RUNNERS, VIDEO_FPS_HZ
from simulation.core.vocabulary import RUNNER_INJECTIONS as INJECTIONS
from simulation.limits.search import (
    DEFAULT_CRITERION,
    N_GRID,
    TOLERANCE_RAD,
    StabilityError,
    Survivals,
    grid_amplitudes,
    required_survivors,
)
from simulation.limits.survival import (
    BOOTSTRAP_RESAMPLES,
    N_COARSE,
    N_FINE,
    SurvivalCurve,
    measure_curve,
)
from simulation.mocap.variability import deviation_model
from simulation.noise.injection import NoisePerturbation, noise_setup, simulation_rng
from simulation.noise.signals import NoiseSpec
from simulation.runner.simulate import load_params, simulate

HORIZON_S = 10.0
DEFAULT_N_SEEDS = 20
DEFAULT_SEEDS: tuple[int, ...] = tuple(range(DEFAULT_N_SEEDS))
GRID_TOP_FACTOR = 2.0  # the grid spans 0 .. twice the reference DOF's nominal range


# ----------------------------------------------------------------------------------------------
# The pure search


# ----------------------------------------------------------------------------------------------
# Running tasks: in this process, on a spawn pool, or on Dask


# ----------------------------------------------------------------------------------------------
# The simulation oracle


@dataclass(frozen=True)
class StabilityConfig:
    runner: str
    noise: str
    injection: str = "sensor"
    resample_hz: float = DEFAULT_RESAMPLE_HZ
    seeds: tuple[int, ...] = DEFAULT_SEEDS
    horizon_s: float = HORIZON_S
    criterion: float = DEFAULT_CRITERION
    n_grid: int = N_GRID
    tolerance_rad: float = TOLERANCE_RAD  # the kinematic bound's bisection
    n_coarse: int = N_COARSE
    n_fine: int = N_FINE
    resamples: int = BOOTSTRAP_RESAMPLES
    bootstrap_seed: int = 0  # seeds the bootstrap's numpy Generator
    warmup_s: float | None = None  # None: simulate()'s default
    # A candidate params file (e.g. from `stridelab tune`) instead of simulation/params/<runner>.
    params_path: str | None = None

    def __post_init__(self) -> None:
        if self.runner not in RUNNERS:
            raise StabilityError(f"runner: one of {', '.join(RUNNERS)}, got {self.runner!r}")
        if self.noise not in NOISE_TYPES:
            raise StabilityError(f"noise: one of {', '.join(NOISE_TYPES)}, got {self.noise!r}")
        if self.injection not in INJECTIONS:
            raise StabilityError(
                f"injection: one of {', '.join(INJECTIONS)}, got {self.injection!r}"
            )
        if not (
            isinstance(self.resample_hz, int | float)
            and math.isfinite(self.resample_hz)
            and self.resample_hz > 0
        ):
            raise StabilityError(f"resample_hz: a positive rate, got {self.resample_hz!r}")
        seeds = tuple(self.seeds)
        if not seeds or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds):
            raise StabilityError(f"seeds: non-negative integers, got {self.seeds!r}")
        if len(set(seeds)) != len(seeds):
            raise StabilityError("seeds: contains duplicates")
        object.__setattr__(self, "seeds", seeds)
        object.__setattr__(self, "resample_hz", float(self.resample_hz))
        if not (isinstance(self.horizon_s, int | float) and self.horizon_s > 0):
            raise StabilityError(f"horizon_s: must be > 0, got {self.horizon_s!r}")
        required_survivors(len(seeds), self.criterion)
        grid_amplitudes(1.0, self.n_grid)
        if not (self.tolerance_rad > 0):
            raise StabilityError(f"tolerance_rad: must be > 0, got {self.tolerance_rad!r}")
        if not (isinstance(self.n_coarse, int) and self.n_coarse >= 12):
            raise StabilityError(f"n_coarse: at least 12 amplitudes, got {self.n_coarse!r}")
        if not (isinstance(self.n_fine, int) and self.n_fine >= 0):
            raise StabilityError(f"n_fine: a count >= 0, got {self.n_fine!r}")
        if not (isinstance(self.resamples, int) and self.resamples >= 0):
            raise StabilityError(f"resamples: a count >= 0, got {self.resamples!r}")
        if not (0.0 < self.criterion < 1.0):
            raise StabilityError(
                f"criterion: a survival fraction in (0, 1), got {self.criterion!r}"
            )

    def criterion_text(self) -> str:
        return (f"the monotone fit of survival over {len(self.seeds)} seeds stays at or above "
                f"{self.criterion:.0%} for {self.horizon_s:g} s")  # fmt: skip


def reference_gain_nm_per_rad(dof: str) -> float:
    """The proportional gain k of an arm servo (N m / rad): the controller holds the arm servos at
    their default gains in every state (only leg gains are scheduled), so tau_p = -k theta_p."""
    return float(DEFAULT_GAINS[joint_kind(dof)][0])


@dataclass(frozen=True)
class SeedSetup:
    """One seed's unperturbed run and the noise a set with this seed would get."""
    seed: int
    nominal_fell: bool
    noise: Any | None  # simulation.pipeline.NoiseSetup; None when the unperturbed run fell
    reference_dof: str | None
    reference_p2p_rad: float | None
    scale: dict[str, float] = field(default_factory=dict)
    sim_s: float = 0.0
    # The unperturbed run at 30 fps over the horizon, for the kinematic bound: qpos (F, nq), time
    # (s), the controller's cycle coordinate and the arm servos' desired angles (rad, F x 8 in
    # `simulation.runner.simulate.ARM_DESIRED_DOFS` order).
    frames_qpos: np.ndarray | None = None
    frames_t_s: np.ndarray | None = None
    frames_cycle_u: np.ndarray | None = None
    frames_arm_desired_rad: np.ndarray | None = None
    params_sha256: str | None = None  # of the params file the unperturbed run used


def _spec(config: StabilityConfig, seed: int) -> Any:
    return NoiseSpec(
        type=config.noise, dofs=ARM_NOISE_DOFS, seed=seed, resample_hz=config.resample_hz
    )


def run_seed(config: StabilityConfig, seed: int, perturbation: Any, *, record: bool = False) -> Any:
    params = runner_params(config.runner, config.params_path)
    # A redraw faster than the control rate (white torque noise every physics step) needs the
    # perturbation evaluated every physics step; slower ones are exact at the control rate.
    control_hz = 1.0 / (TIMESTEP_S * params.controller.control_every_steps)
    rate = "physics" if config.resample_hz > control_hz * (1 + 1e-9) else "control"
    # Recording the desired angles only copies ctrl: the run is bit-identical either way.
    return simulate(
        config.runner,
        duration_s=config.horizon_s,
        rng=simulation_rng(seed),
        perturbation=perturbation,
        warmup_s=config.warmup_s,
        record_arm_desired=record,
        params=params,
        perturbation_rate=rate,
    )


def runner_params(runner: str, params_path: str | None = None) -> Any:
    """The runner's params (its own file, or `params_path`). Read at every run (a millisecond
    against a second of simulation); measure_limit checks the file did not change meanwhile."""
    return load_params(runner, None if params_path is None else Path(params_path))


def seed_setup(task: tuple[StabilityConfig, int]) -> SeedSetup:
    """The unperturbed run of one seed, its scale table and in-phase knots (a pool task)."""
    config, seed = task
    trajectory = run_seed(config, seed, None, record=True)
    sim_s = float(trajectory.times_s[-1] + trajectory.warmup_s)
    if trajectory.fell:
        return SeedSetup(seed, True, None, None, None, sim_s=sim_s)
    motion = trajectory.video_motion(VIDEO_FPS_HZ)
    try:
        model = deviation_model(mocap_dir()) if config.noise == "data_driven" else None
        setup, table = noise_setup(_spec(config, seed), motion, config.horizon_s,
                                   data_model=model)
    except ValueError as exc:
        raise StabilityError(
            f"seed {seed}: the unperturbed run gives no noise setup ({exc})"
        ) from None
    idx = trajectory.video_indices(VIDEO_FPS_HZ)
    return SeedSetup(
        seed,
        False,
        setup,
        table.reference_dof,
        float(table.reference_p2p_rad),
        dict(table.scale),
        sim_s,
        frames_qpos=trajectory.qpos[idx].copy(),
        frames_t_s=trajectory.times_s[idx].copy(),
        frames_cycle_u=trajectory.cycle_u[idx].copy(),
        frames_arm_desired_rad=trajectory.arm_desired_rad[idx].copy(),
        params_sha256=trajectory.params_sha256,
    )


@dataclass(frozen=True)
class Trial:
    config: StabilityConfig
    setup: SeedSetup
    amplitude: float  # rad (sensor) or N m (torque) p2p on the reference DOF


def run_trial(trial: Trial) -> tuple[bool, float]:
    """(survived, simulated seconds) of one seed at one amplitude (a pool task)."""
    setup = trial.setup
    if setup.nominal_fell or setup.noise is None:
        return False, 0.0  # it falls without noise: noise cannot be what keeps it up
    if trial.amplitude == 0.0:
        return True, 0.0  # zero noise is the unperturbed run, which survived (bit-identical)
    perturbation = NoisePerturbation(setup.noise, trial.config.injection, trial.amplitude)
    trajectory = run_seed(trial.config, setup.seed, perturbation)
    if trajectory.params_sha256 != setup.params_sha256:
        raise StabilityError(
            f"params: the {trial.config.runner} params file changed during the search; rerun it"
        )
    return (not trajectory.fell), float(trajectory.times_s[-1] + trajectory.warmup_s)


@dataclass(frozen=True)
class StabilityResult:
    config: StabilityConfig
    search: SurvivalCurve
    units: str  # "rad" or "N m"
    reference_dof: str
    reference_p2p_rad: float
    reference_gain_nm_per_rad: float
    nominal_fell_seeds: tuple[int, ...]
    params_sha256: str | None
    wall_s: float
    sim_s: float

    @property
    def limit_rad_equivalent(self) -> float:
        """The limit in rad on the reference DOF (torque: divided by the servo's gain)."""
        if self.units == "rad":
            return self.search.limit
        return self.search.limit / self.reference_gain_nm_per_rad

    @property
    def limit_pct(self) -> float:
        return pct_of_nominal(self.limit_rad_equivalent, self.reference_p2p_rad)

    @property
    def ci95_rad_equivalent(self) -> tuple[float, float]:
        lo, hi = self.search.ci95
        return lo / self.unit_factor, hi / self.unit_factor

    @property
    def unit_factor(self) -> float:
        """Amplitude units per rad on the reference DOF (1 for sensor, k for torque)."""
        return 1.0 if self.units == "rad" else self.reference_gain_nm_per_rad


Progress = Callable[[str], None]


def search_executor(*, workers: int | None = None, dask: str | None = None) -> Executor:
    """An executor for the search's tasks, failing with StabilityError."""
    return Executor(workers=workers, dask=dask, error=StabilityError)


def prepare_seeds(
    config: StabilityConfig,
    *,
    workers: int | None = None,
    dask: str | None = None,
    executor: Executor | None = None,
) -> list[SeedSetup]:
    """Every seed's unperturbed run and noise setup."""
    tasks = [(config, s) for s in config.seeds]
    if executor is not None:
        return executor.map(seed_setup, tasks)
    with search_executor(workers=workers, dask=dask) as own:
        return own.map(seed_setup, tasks)


def grid_top(setups: Sequence[SeedSetup], injection: str) -> tuple[float, str, float, float]:
    """(grid top in amplitude units, reference DOF, mean reference range rad, servo gain)."""
    standing = [s for s in setups if not s.nominal_fell]
    if not standing:
        raise StabilityError(
            "runner: every seed falls without noise, so there is no stability limit to search; "
            "the controller needs tuning first"
        )
    refs = {s.reference_dof for s in standing}
    ref_dof = sorted(refs)[0] if len(refs) > 1 else next(iter(refs))
    ref_p2p = float(np.mean([s.reference_p2p_rad for s in standing]))
    gain = reference_gain_nm_per_rad(ref_dof)
    factor = 1.0 if injection == "sensor" else gain
    return GRID_TOP_FACTOR * ref_p2p * factor, ref_dof, ref_p2p, gain


def _one_sha(setups: Sequence[SeedSetup], config: StabilityConfig) -> str | None:
    shas = {s.params_sha256 for s in setups if not s.nominal_fell}
    shas.add(runner_params(config.runner, config.params_path).sha256)
    if len(shas) > 1:
        raise StabilityError(
            f"params: the {config.runner} params file changed during the search; rerun it"
        )
    return shas.pop()


def measure_limit(
    config: StabilityConfig,
    *,
    workers: int | None = None,
    dask: str | None = None,
    progress: Progress | None = None,
    setups: list[SeedSetup] | None = None,
    started: float | None = None,
    executor: Executor | None = None,
) -> StabilityResult:
    """The stability limit of `config`, simulated: the survival curve over the config's seeds
    (`setups`: their unperturbed runs, when the caller made them; `started`: its perf_counter)."""
    if executor is None:
        with search_executor(workers=workers, dask=dask) as own:
            return measure_limit(
                config, progress=progress, setups=setups, started=started, executor=own
            )
    say = progress or (lambda _msg: None)
    start = time.perf_counter() if started is None else started
    if setups is None:
        setups = prepare_seeds(config, executor=executor)
    sim_s = sum(s.sim_s for s in setups)
    top, ref_dof, ref_p2p, gain = grid_top(setups, config.injection)
    fell0 = tuple(s.seed for s in setups if s.nominal_fell)
    say(
        f"{config.runner} {config.noise} {config.injection}: reference {ref_dof} "
        f"{ref_p2p:.3f} rad p2p; seeds falling without noise: {list(fell0) or 'none'}"
    )
    totals = {"sim_s": sim_s}

    def oracle(amplitudes: Sequence[float]) -> list[Survivals]:
        trials = [Trial(config, s, float(a)) for a in amplitudes for s in setups]
        out = executor.map(run_trial, trials)
        totals["sim_s"] += sum(x[1] for x in out)
        n = len(setups)
        rows = [tuple(x[0] for x in out[i * n : (i + 1) * n]) for i in range(len(amplitudes))]
        for a, r in zip(amplitudes, rows, strict=True):
            say(f"  amplitude {a:.4f}: {sum(r)}/{n} survive")
        return rows

    search = measure_curve(
        oracle,
        top=top,
        n_seeds=len(setups),
        rng=np.random.default_rng(np.random.SeedSequence(config.bootstrap_seed)),
        criterion=config.criterion,
        n_coarse=config.n_coarse,
        n_fine=config.n_fine,
        resamples=config.resamples,
    )
    return StabilityResult(
        config=config,
        search=search,
        units="rad" if config.injection == "sensor" else "N m",
        reference_dof=ref_dof,
        reference_p2p_rad=ref_p2p,
        reference_gain_nm_per_rad=gain,
        nominal_fell_seeds=fell0,
        params_sha256=_one_sha(setups, config),
        wall_s=time.perf_counter() - start,
        sim_s=totals["sim_s"],
    )


# ----------------------------------------------------------------------------------------------
# limits.toml


def recheck_grid_point(
    runner: str, noise: str, injection: str, entry: dict[str, Any], *, n_seeds: int = 2
) -> tuple[float, list[tuple[int, bool, bool]]]:
    """Re-simulate one grid point of a limits.toml entry with its first `n_seeds` seeds:
    (amplitude, [(seed, recorded survived, survived now)]).

    The point is one where every recorded seed agreed (the highest all-survive grid amplitude
    above 0, else the lowest all-fall one): at a mixed point a seed's fate is chaotic, and
    another CPU's last-bit rounding could flip it without anything being wrong."""
    amps = list(entry["curve_amplitude"])
    fell = entry["curve_fell_seeds"]
    seeds = [int(x) for x in entry["seeds"]]
    grid = [amps.index(a) for a in entry["grid_amplitude"] if a > 0]
    up = [i for i in grid if not fell[i]]
    down = [i for i in grid if len(fell[i]) == len(seeds)]
    if not up and not down:
        raise StabilityError("limits: no grid point where every seed agreed")
    i = up[-1] if up else down[0]
    chosen = tuple(seeds[:n_seeds])
    config = StabilityConfig(
        runner=runner,
        noise=noise,
        injection=injection,
        seeds=chosen,
        horizon_s=float(entry["horizon_s"]),
        warmup_s=float(entry["warmup_s"]),
        resample_hz=float(entry["resample_hz"]),
    )
    out = []
    for seed in chosen:
        survived, _ = run_trial(Trial(config, seed_setup((config, seed)), float(amps[i])))
        out.append((seed, seed not in fell[i], survived))
    return float(amps[i]), out


def with_config(config: StabilityConfig, **changes: Any) -> StabilityConfig:
    return replace(config, **changes)


