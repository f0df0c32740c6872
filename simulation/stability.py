"""The stability limit: the largest noise amplitude a simulated runner tolerates (paper section 4).

For one runner, noise type, injection and resample rate, the survival fraction over seeds (default
10 seeds, 10 s counted after the warm-up) is measured on a fixed grid of 12 amplitudes from 0 to
twice the reference DOF's nominal peak-to-peak range; in the bracket where the survival first drops
below the criterion (default: at least 9 of 10 seeds survive) the amplitude is bisected to 0.01 rad.
A runner that never drops below the criterion on the grid has its limit reported as "above the
grid" (the grid's top, a lower bound); one that already fails without noise as "below the grid"
(limit 0).

The search logic (`search_limit`) is pure and takes a survival oracle, so it is tested with
synthetic oracles; `measure_limit` is the oracle that simulates, one task per (amplitude, seed),
on a spawn process pool or a Dask cluster.

A seed means what it means for a stimulus set with that seed: the same initial state
(`simulation.precompute._simulation_rng`), the same unperturbed run, the same scale table and
in-phase knots, the same noise draws (`NoisePerturbation`). So a set whose seed is one of the
stability seeds has, at each amplitude, exactly the run the search simulated.

Amplitude units: for `sensor` injection rad peak-to-peak on the reference DOF (scale 1.0), the other
DOFs scaled by the runner's own scale table. For `torque` injection N m peak-to-peak on the
reference DOF, scaled the same way (what the precompute's `NoisePerturbation` applies); its grid and
tolerance are the sensor ones times the reference servo's proportional gain k (N m / rad), so the
two injections are searched over the same equivalent range (tau_p = -k theta_p is sensor noise).

## `simulation/results/limits.toml` (schema `stridelab.limits/1`)

Written by `stridelab stability` and `make validate` (`write_entry`), read by the precompute's
`--limit auto` (`simulation.precompute.read_limit`) and `simulation.set_maximum`. One table per
runner, noise type and injection, for the default resample rate (30 Hz):

    schema = "stridelab.limits/1"
    [male.in_phase_sine.sensor]
    units = "rad"                     # "N m" for torque injection
    limit_rad_p2p = 0.65              # sensor only: the limit on the reference DOF, rad p2p
    limit_nm_p2p = 78.0               # torque only: the limit on the reference DOF, N m p2p
    limit_rad_equivalent_p2p = 0.65   # torque only: limit_nm_p2p / reference_gain_nm_per_rad
    limit_pct_p2p = 43.3              # limit (rad or rad-equivalent) as % of reference_p2p_rad
    status = "bracketed"              # or "above_grid" (never dropped) or "below_grid"
    limit_above_grid = false
    bracket = [0.60, 0.66]            # the grid cell the bisection refined (units as above)
    reference_dof = "shoulder_l_y"
    reference_p2p_rad = 1.5           # mean over the seeds' unperturbed runs
    reference_gain_nm_per_rad = 120.0 # the reference servo's kp
    resample_hz = 30.0                # the white noise's draw rate (unused by the other types)
    horizon_s = 10.0
    warmup_s = 5.0
    seeds = [0, 1, ..., 9]
    criterion = "at least 9 of 10 seeds survive 10 s"
    criterion_fraction = 0.9
    tolerance = 0.01                  # bisection tolerance (units as above)
    method = "..."                    # a sentence
    grid_amplitude = [...]            # the 12 grid amplitudes
    curve_amplitude = [...]           # every amplitude simulated (grid and bisection), ascending
    curve_survivors = [...]           # seeds that survived there
    curve_fell_seeds = [[...], ...]   # which seeds fell there
    nominal_fell_seeds = []           # seeds that fell without noise
    kinematic_bound_rad_p2p = 1.2     # simulation.kinematic_bound (sensor; torque: ..._nm_p2p)
    kinematic_bound_above_grid = false
    kinematic_bound_reason = "..."    # one seed's violation just above the bound
    params_sha256 = "..."             # of simulation/params/<runner>.toml
    mujoco_version = "4.0.0"
    computed_utc = "2026-12-13T18:00:00Z"
    wall_s = 180.0
    sim_s = 2700.0                    # simulated seconds, warm-ups included

Another resample rate goes in a sub-table of that entry with the same keys:
`[male.white.sensor.by_resample_hz."60"]`.
"""

from __future__ import annotations

import math
import os
import time
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

SCHEMA = "stridelab.limits/1"
LIMITS_TOML = Path(__file__).resolve().parent / "results" / "limits.toml"
HORIZON_S = 10.0
N_GRID = 12
DEFAULT_N_SEEDS = 10
DEFAULT_SEEDS: tuple[int, ...] = tuple(range(DEFAULT_N_SEEDS))
DEFAULT_CRITERION = 0.9
TOLERANCE_RAD = 0.01
DEFAULT_RESAMPLE_HZ = 30.0
GRID_TOP_FACTOR = 2.0  # the grid spans 0 .. twice the reference DOF's nominal range
INJECTIONS: tuple[str, ...] = ("sensor", "torque")
STATUSES = ("bracketed", "above_grid", "below_grid")
RATES_KEY = "by_resample_hz"  # sub-tables of the entries measured at other resample rates

Survivals = tuple[bool, ...]
Oracle = Callable[[Sequence[float]], list[Survivals]]
"""oracle(amplitudes) -> for each amplitude, whether each seed survived (same seed order)."""


class StabilityError(ValueError):
    """A setting the stability search cannot use; the message names the parameter."""


# ----------------------------------------------------------------------------------------------
# The pure search


def required_survivors(n_seeds: int, criterion: float) -> int:
    """The fewest surviving seeds that meet the criterion (fraction of seeds, 0.9 = 9 of 10)."""
    if isinstance(n_seeds, bool) or not isinstance(n_seeds, int) or n_seeds < 1:
        raise StabilityError(f"seeds: need at least one seed, got {n_seeds!r}")
    if not (isinstance(criterion, int | float) and 0.0 < criterion <= 1.0):
        raise StabilityError(f"criterion: a fraction of seeds in (0, 1], got {criterion!r}")
    # The tolerance keeps 0.9 * 10 at 9 despite binary floating point.
    return max(1, math.ceil(criterion * n_seeds - 1e-9))


def grid_amplitudes(top: float, n_grid: int = N_GRID) -> np.ndarray:
    """The fixed grid: n_grid amplitudes evenly spaced from 0 to `top` inclusive."""
    if not (math.isfinite(top) and top > 0):
        raise StabilityError(f"grid top: must be a positive amplitude, got {top!r}")
    if isinstance(n_grid, bool) or not isinstance(n_grid, int) or n_grid < 2:
        raise StabilityError(f"n_grid: at least 2 grid points, got {n_grid!r}")
    return np.linspace(0.0, top, n_grid)


@dataclass(frozen=True)
class SurvivalPoint:
    amplitude: float
    survived: Survivals  # per seed, in the search's seed order

    @property
    def n_survived(self) -> int:
        return int(sum(self.survived))

    @property
    def fraction(self) -> float:
        return self.n_survived / len(self.survived)


@dataclass(frozen=True)
class LimitSearch:
    """What the search found. `limit` is the largest amplitude known to meet the criterion below
    the first failure (0 when the runner fails without noise; the grid top when it never fails)."""

    grid: tuple[SurvivalPoint, ...]
    bisection: tuple[SurvivalPoint, ...]
    limit: float
    status: str
    bracket: tuple[float, float] | None
    required: int
    n_seeds: int
    tolerance: float

    @property
    def above_grid(self) -> bool:
        return self.status == "above_grid"

    def curve(self) -> list[SurvivalPoint]:
        """Every amplitude evaluated, ascending (grid and bisection)."""
        return sorted((*self.grid, *self.bisection), key=lambda p: p.amplitude)


def _check_survivals(result: list[Survivals], n_amplitudes: int, n_seeds: int) -> list[Survivals]:
    if len(result) != n_amplitudes:
        raise StabilityError(
            f"oracle: returned {len(result)} results for {n_amplitudes} amplitudes"
        )
    out = []
    for row in result:
        row = tuple(bool(x) for x in row)
        if len(row) != n_seeds:
            raise StabilityError(f"oracle: returned {len(row)} seeds, expected {n_seeds}")
        out.append(row)
    return out


def search_limit(
    oracle: Oracle,
    *,
    top: float,
    n_seeds: int,
    criterion: float = DEFAULT_CRITERION,
    n_grid: int = N_GRID,
    tolerance: float = TOLERANCE_RAD,
) -> LimitSearch:
    """Grid, then bisection in the first grid cell where survival drops below the criterion.

    The bracket is the FIRST drop, so a non-monotone curve (survival recovering at a larger
    amplitude) does not lift the limit above an amplitude that already failed.
    """
    if not (math.isfinite(tolerance) and tolerance > 0):
        raise StabilityError(f"tolerance: must be > 0, got {tolerance!r}")
    need = required_survivors(n_seeds, criterion)
    amps = grid_amplitudes(top, n_grid)
    rows = _check_survivals(oracle([float(a) for a in amps]), len(amps), n_seeds)
    grid = tuple(SurvivalPoint(float(a), r) for a, r in zip(amps, rows, strict=True))
    failed = [i for i, p in enumerate(grid) if p.n_survived < need]
    if not failed:
        return LimitSearch(grid, (), float(amps[-1]), "above_grid", None, need, n_seeds, tolerance)
    first = failed[0]
    if first == 0:
        return LimitSearch(grid, (), 0.0, "below_grid", None, need, n_seeds, tolerance)
    lo, hi = float(amps[first - 1]), float(amps[first])
    bisection: list[SurvivalPoint] = []
    while hi - lo > tolerance * (1 + 1e-9):
        mid = 0.5 * (lo + hi)
        (row,) = _check_survivals(oracle([mid]), 1, n_seeds)
        point = SurvivalPoint(mid, row)
        bisection.append(point)
        if point.n_survived >= need:
            lo = mid
        else:
            hi = mid
    bracket = (float(amps[first - 1]), float(amps[first]))
    return LimitSearch(grid, tuple(bisection), lo, "bracketed", bracket, need, n_seeds, tolerance)


# ----------------------------------------------------------------------------------------------
# Running tasks: in this process, on a spawn pool, or on Dask


def default_workers() -> int:
    return max(1, os.cpu_count() or 1)


class TaskRunner:
    """Runs module-level functions over tasks, results in task order: here (one worker, no
    start-up cost), on a spawn process pool kept for the runner's lifetime (MuJoCo and EGL state
    do not survive fork), or on a Dask scheduler (`dask`, tcp://host:8786). A context manager."""

    def __init__(self, *, workers: int | None = None, dask: str | None = None) -> None:
        n = default_workers() if workers is None else workers
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise StabilityError(f"workers: a positive integer, got {workers!r}")
        self.workers = n
        self.dask = dask
        self._pool: Any = None
        self._client: Any = None

    def __enter__(self) -> TaskRunner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None
        if self._client is not None:
            self._client.close()
            self._client = None

    def map(self, fn: Callable[[Any], Any], tasks: Sequence[Any]) -> list[Any]:
        tasks = list(tasks)
        if not tasks:
            return []
        if self.dask is not None:
            return self._map_dask(fn, tasks)
        if self.workers == 1 or len(tasks) == 1:
            return [fn(t) for t in tasks]
        from concurrent.futures.process import BrokenProcessPool

        if self._pool is None:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            self._pool = ProcessPoolExecutor(
                max_workers=self.workers, mp_context=mp.get_context("spawn")
            )
        try:
            return list(self._pool.map(fn, tasks))
        except BrokenProcessPool:
            self._pool = None
            raise StabilityError(
                "workers: a worker process died (out of memory, or the main module lacks an "
                "`if __name__ == '__main__':` guard under spawn)"
            ) from None

    def _map_dask(self, fn: Callable[[Any], Any], tasks: list[Any]) -> list[Any]:
        if self._client is None:
            try:
                from distributed import Client
            except ImportError as exc:
                raise StabilityError(f"dask: distributed is not installed ({exc})") from None
            try:
                self._client = Client(self.dask, timeout="20s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise StabilityError(
                    f"dask: cannot reach the scheduler at {self.dask!r} ({exc})"
                ) from None
        return self._client.gather(self._client.map(fn, tasks, pure=False))


def map_tasks(
    fn: Callable[[Any], Any],
    tasks: Sequence[Any],
    *,
    workers: int | None = None,
    dask: str | None = None,
    runner: TaskRunner | None = None,
) -> list[Any]:
    """fn over tasks, results in task order, on `runner` or a TaskRunner made for this call."""
    if runner is not None:
        return runner.map(fn, tasks)
    with TaskRunner(workers=workers, dask=dask) as own:
        return own.map(fn, tasks)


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
    tolerance_rad: float = TOLERANCE_RAD
    warmup_s: float | None = None  # None: simulate()'s default
    # A candidate params file (e.g. from `stridelab tune`) instead of simulation/params/<runner>.
    params_path: str | None = None

    def __post_init__(self) -> None:
        from simulation.bodies import RUNNERS
        from simulation.noise import NOISE_TYPES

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

    def criterion_text(self) -> str:
        need = required_survivors(len(self.seeds), self.criterion)
        return f"at least {need} of {len(self.seeds)} seeds survive {self.horizon_s:g} s"


def reference_gain_nm_per_rad(dof: str) -> float:
    """The proportional gain k of an arm servo (N m / rad): the controller holds the arm servos at
    their default gains in every state (only leg gains are scheduled), so tau_p = -k theta_p."""
    from simulation.bodies import DEFAULT_GAINS, joint_kind

    return float(DEFAULT_GAINS[joint_kind(dof)][0])


@dataclass(frozen=True)
class SeedSetup:
    """One seed's unperturbed run and the noise a set with this seed would get."""

    seed: int
    nominal_fell: bool
    noise: Any | None  # simulation.precompute.NoiseSetup; None when the unperturbed run fell
    reference_dof: str | None
    reference_p2p_rad: float | None
    scale: dict[str, float] = field(default_factory=dict)
    sim_s: float = 0.0
    # The unperturbed run at 30 fps over the horizon, for the kinematic bound: qpos (F, nq), time
    # (s), the controller's cycle coordinate and the arm servos' desired angles (rad, F x 8 in
    # `simulation.simulate.ARM_DESIRED_DOFS` order).
    frames_qpos: np.ndarray | None = None
    frames_t_s: np.ndarray | None = None
    frames_cycle_u: np.ndarray | None = None
    frames_arm_desired_rad: np.ndarray | None = None
    params_sha256: str | None = None  # of the params file the unperturbed run used


def _spec(config: StabilityConfig, seed: int) -> Any:
    from simulation.noise import NoiseSpec
    from simulation.scaling import DEFAULT_NOISE_DOFS

    return NoiseSpec(
        type=config.noise, dofs=DEFAULT_NOISE_DOFS, seed=seed, resample_hz=config.resample_hz
    )


def _run(config: StabilityConfig, seed: int, perturbation: Any, *, record: bool = False) -> Any:
    from simulation.bodies import TIMESTEP_S
    from simulation.precompute import _simulation_rng
    from simulation.simulate import simulate

    params = runner_params(config.runner, config.params_path)
    # A redraw faster than the control rate (white torque noise every physics step) needs the
    # perturbation evaluated every physics step; slower ones are exact at the control rate.
    control_hz = 1.0 / (TIMESTEP_S * params.controller.control_every_steps)
    rate = "physics" if config.resample_hz > control_hz * (1 + 1e-9) else "control"
    # Recording the desired angles only copies ctrl: the run is bit-identical either way.
    return simulate(
        config.runner,
        duration_s=config.horizon_s,
        rng=_simulation_rng(seed),
        perturbation=perturbation,
        warmup_s=config.warmup_s,
        record_arm_desired=record,
        params=params,
        perturbation_rate=rate,
    )


def runner_params(runner: str, params_path: str | None = None) -> Any:
    """The runner's params (its own file, or `params_path`). Read at every run (a millisecond
    against a second of simulation); measure_limit checks the file did not change meanwhile."""
    from simulation.simulate import load_params

    return load_params(runner, None if params_path is None else Path(params_path))


def seed_setup(task: tuple[StabilityConfig, int]) -> SeedSetup:
    """The unperturbed run of one seed, its scale table and in-phase knots (a pool task)."""
    from simulation.noise import IN_PHASE_TYPES, knot_phases_from_nominal
    from simulation.precompute import NoiseSetup
    from simulation.scaling import scale_table

    config, seed = task
    trajectory = _run(config, seed, None, record=True)
    sim_s = float(trajectory.times_s[-1] + trajectory.warmup_s)
    if trajectory.fell:
        return SeedSetup(seed, True, None, None, None, sim_s=sim_s)
    motion = trajectory.video_motion(30.0)
    spec = _spec(config, seed)
    try:
        table = scale_table(motion, spec.dofs)
        phases = None
        if spec.type in IN_PHASE_TYPES:
            phases = {d: knot_phases_from_nominal(motion.cycle_u, motion.dof(d)) for d in spec.dofs}
    except ValueError as exc:
        raise StabilityError(
            f"seed {seed}: the unperturbed run gives no noise setup ({exc})"
        ) from None
    setup = NoiseSetup(
        spec=spec, knot_phases=phases, scale=dict(table.scale), duration_s=config.horizon_s
    )
    idx = trajectory.video_indices(30.0)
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
class _Trial:
    config: StabilityConfig
    setup: SeedSetup
    amplitude: float  # rad (sensor) or N m (torque) p2p on the reference DOF


def run_trial(trial: _Trial) -> tuple[bool, float]:
    """(survived, simulated seconds) of one seed at one amplitude (a pool task)."""
    from simulation.precompute import NoisePerturbation

    setup = trial.setup
    if setup.nominal_fell or setup.noise is None:
        return False, 0.0  # it falls without noise: noise cannot be what keeps it up
    if trial.amplitude == 0.0:
        return True, 0.0  # zero noise is the unperturbed run, which survived (bit-identical)
    perturbation = NoisePerturbation(setup.noise, trial.config.injection, trial.amplitude)
    trajectory = _run(trial.config, setup.seed, perturbation)
    if trajectory.params_sha256 != setup.params_sha256:
        raise StabilityError(
            f"params: the {trial.config.runner} params file changed during the search; rerun it"
        )
    return (not trajectory.fell), float(trajectory.times_s[-1] + trajectory.warmup_s)


@dataclass(frozen=True)
class StabilityResult:
    config: StabilityConfig
    search: LimitSearch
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
        from simulation.amplitude import pct_of_nominal

        return pct_of_nominal(self.limit_rad_equivalent, self.reference_p2p_rad)

    @property
    def unit_factor(self) -> float:
        """Amplitude units per rad on the reference DOF (1 for sensor, k for torque)."""
        return 1.0 if self.units == "rad" else self.reference_gain_nm_per_rad


Progress = Callable[[str], None]


def prepare_seeds(
    config: StabilityConfig,
    *,
    workers: int | None = None,
    dask: str | None = None,
    runner: TaskRunner | None = None,
) -> list[SeedSetup]:
    """Every seed's unperturbed run and noise setup."""
    return map_tasks(
        seed_setup, [(config, s) for s in config.seeds], workers=workers, dask=dask, runner=runner
    )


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
    runner: TaskRunner | None = None,
) -> StabilityResult:
    """The stability limit of `config`, simulated: grid and bisection over the config's seeds
    (`setups`: their unperturbed runs, when the caller made them; `started`: its perf_counter)."""

    if runner is None:
        with TaskRunner(workers=workers, dask=dask) as own:
            return measure_limit(
                config, progress=progress, setups=setups, started=started, runner=own
            )
    say = progress or (lambda _msg: None)
    start = time.perf_counter() if started is None else started
    if setups is None:
        setups = prepare_seeds(config, runner=runner)
    sim_s = sum(s.sim_s for s in setups)
    top, ref_dof, ref_p2p, gain = grid_top(setups, config.injection)
    factor = 1.0 if config.injection == "sensor" else gain
    fell0 = tuple(s.seed for s in setups if s.nominal_fell)
    say(
        f"{config.runner} {config.noise} {config.injection}: reference {ref_dof} "
        f"{ref_p2p:.3f} rad p2p; seeds falling without noise: {list(fell0) or 'none'}"
    )
    totals = {"sim_s": sim_s}

    def oracle(amplitudes: Sequence[float]) -> list[Survivals]:
        trials = [_Trial(config, s, float(a)) for a in amplitudes for s in setups]
        out = runner.map(run_trial, trials)
        totals["sim_s"] += sum(x[1] for x in out)
        n = len(setups)
        rows = [tuple(x[0] for x in out[i * n : (i + 1) * n]) for i in range(len(amplitudes))]
        for a, r in zip(amplitudes, rows, strict=True):
            say(f"  amplitude {a:.4f}: {sum(r)}/{n} survive")
        return rows

    search = search_limit(
        oracle,
        top=top,
        n_seeds=len(setups),
        criterion=config.criterion,
        n_grid=config.n_grid,
        tolerance=config.tolerance_rad * factor,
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


def entry_of(
    result: StabilityResult,
    *,
    kinematic_bound: float | None = None,
    kinematic_bound_above_grid: bool | None = None,
    kinematic_bound_reason: str | None = None,
) -> dict[str, Any]:
    """The limits.toml entry of a result (schema at the top of this module)."""
    import mujoco

    c, s = result.config, result.search
    curve = s.curve()
    method = (
        f"survival over {len(c.seeds)} seeds on a grid of {c.n_grid} amplitudes from 0 to "
        f"{GRID_TOP_FACTOR:g} x the reference DOF's nominal range, then bisection to "
        f"{c.tolerance_rad:g} rad{' (x k)' if result.units != 'rad' else ''} in the first grid "
        f"cell where survival drops below the criterion; {c.injection} injection"
    )
    entry: dict[str, Any] = {"units": result.units}
    if result.units == "rad":
        entry["limit_rad_p2p"] = s.limit
    else:
        entry["limit_nm_p2p"] = s.limit
        entry["limit_rad_equivalent_p2p"] = result.limit_rad_equivalent
    entry.update(
        {
            "limit_pct_p2p": result.limit_pct,
            "status": s.status,
            "limit_above_grid": s.above_grid,
            "bracket": list(s.bracket) if s.bracket else [],
            "reference_dof": result.reference_dof,
            "reference_p2p_rad": result.reference_p2p_rad,
            "reference_gain_nm_per_rad": result.reference_gain_nm_per_rad,
            "resample_hz": c.resample_hz,
            "horizon_s": c.horizon_s,
            "warmup_s": _warmup_s(c),
            "seeds": list(c.seeds),
            "criterion": c.criterion_text(),
            "criterion_fraction": c.criterion,
            "tolerance": c.tolerance_rad * result.unit_factor,
            "method": method,
            "grid_amplitude": [p.amplitude for p in s.grid],
            "curve_amplitude": [p.amplitude for p in curve],
            "curve_survivors": [p.n_survived for p in curve],
            "curve_fell_seeds": [
                [sd for sd, ok in zip(c.seeds, p.survived, strict=True) if not ok] for p in curve
            ],
            "nominal_fell_seeds": list(result.nominal_fell_seeds),
        }
    )
    if kinematic_bound is not None:
        # Same units as the limit, so that the set's maximum is their minimum.
        key = "kinematic_bound_rad_p2p" if result.units == "rad" else "kinematic_bound_nm_p2p"
        entry[key] = kinematic_bound
        entry["kinematic_bound_above_grid"] = bool(kinematic_bound_above_grid)
        if kinematic_bound_reason:
            entry["kinematic_bound_reason"] = kinematic_bound_reason
    entry.update(
        {
            "params_sha256": result.params_sha256 or "",
            "mujoco_version": mujoco.__version__,
            "computed_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "wall_s": result.wall_s,
            "sim_s": result.sim_s,
        }
    )
    return entry


def _warmup_s(config: StabilityConfig) -> float:
    if config.warmup_s is not None:
        return float(config.warmup_s)
    from simulation.simulate import DEFAULT_WARMUP_S

    return float(DEFAULT_WARMUP_S)


def _rate_key(resample_hz: float) -> str:
    return f"{resample_hz:g}"


def read_limits(path: Path = LIMITS_TOML) -> dict[str, Any]:
    if not path.is_file():
        return {}
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise StabilityError(f"limits: {path} is not valid TOML ({exc})") from None


def lookup(
    table: dict[str, Any],
    runner: str,
    noise: str,
    injection: str,
    resample_hz: float = DEFAULT_RESAMPLE_HZ,
) -> dict[str, Any] | None:
    """The entry for a runner, noise, injection and resample rate, or None."""
    entry = table.get(runner, {}).get(noise, {}).get(injection)
    if not isinstance(entry, dict):
        return None
    if resample_hz == DEFAULT_RESAMPLE_HZ:
        return entry if "status" in entry else None
    found = entry.get(RATES_KEY, {}).get(_rate_key(resample_hz))
    return found if isinstance(found, dict) else None


def write_entry(
    entry: dict[str, Any],
    *,
    runner: str,
    noise: str,
    injection: str,
    resample_hz: float = DEFAULT_RESAMPLE_HZ,
    path: Path = LIMITS_TOML,
) -> None:
    """Merge one entry into limits.toml (atomically replaced), keeping every other entry."""
    import tomli_w

    table = read_limits(path)
    slot = table.setdefault(runner, {}).setdefault(noise, {})
    old = slot.get(injection) if isinstance(slot.get(injection), dict) else {}
    rates = dict(old.get(RATES_KEY, {}))
    if resample_hz == DEFAULT_RESAMPLE_HZ:
        new = dict(entry)
    else:
        rates[_rate_key(resample_hz)] = dict(entry)
        new = {k: v for k, v in old.items() if k != RATES_KEY}
    if rates:
        new[RATES_KEY] = rates
    slot[injection] = new
    path.parent.mkdir(parents=True, exist_ok=True)
    ordered = {"schema": SCHEMA, **{k: v for k, v in sorted(table.items()) if k != "schema"}}
    tmp = path.with_suffix(".toml.tmp")
    tmp.write_text(
        "# Stability limits measured by simulation/stability.py (schema in its docstring).\n"
        "# Written by `stridelab stability` and `make validate`; do not edit by hand.\n"
        + tomli_w.dumps(ordered)
    )
    tmp.replace(path)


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
        survived, _ = run_trial(_Trial(config, seed_setup((config, seed)), float(amps[i])))
        out.append((seed, seed not in fell[i], survived))
    return float(amps[i]), out


def with_config(config: StabilityConfig, **changes: Any) -> StabilityConfig:
    return replace(config, **changes)


@dataclass(frozen=True)
class Measured:
    result: StabilityResult
    bound: Any  # simulation.kinematic_bound.BoundResult
    entry: dict[str, Any]


def measure_and_record(
    config: StabilityConfig,
    *,
    workers: int | None = None,
    dask: str | None = None,
    path: Path | None = LIMITS_TOML,
    progress: Progress | None = None,
) -> Measured:
    """The limit and the kinematic bound of `config`, written to limits.toml (unless path is
    None). The bound reuses the seeds' unperturbed runs."""
    from simulation.kinematic_bound import measure_bound

    started = time.perf_counter()
    with TaskRunner(workers=workers, dask=dask) as runner:
        setups = prepare_seeds(config, runner=runner)
        result = measure_limit(
            config, progress=progress, setups=setups, started=started, runner=runner
        )
    bound = measure_bound(config, setups)
    entry = entry_of(
        result,
        kinematic_bound=bound.search.limit,
        kinematic_bound_above_grid=bound.search.above_grid,
        kinematic_bound_reason=bound.first_reason_above(bound.search.limit),
    )
    if path is not None:
        write_entry(
            entry,
            runner=config.runner,
            noise=config.noise,
            injection=config.injection,
            resample_hz=config.resample_hz,
            path=path,
        )
    return Measured(result, bound, entry)
