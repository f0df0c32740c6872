"""Offline tuning of a runner's controller with CMA-ES (`cma`), noise in the objective.

Each candidate is scored on a few short episodes: noise-free ones and ones with smooth random arm
noise on the servos' sensed angles (paper Eq. 5); every generation draws new episode seeds from
the tuning seed (so the optimiser cannot overfit one initial state). Because the objective is
noisy, the result is the CMA MEAN, not the best-ever candidate (a lucky outlier), and it must be
re-scored on held-out seeds (`research.validate_runners`).

The search runs in a unit box: every tuned parameter is mapped linearly from [0, 1] to its range
in `SEARCH_SPACE`. All randomness comes from `numpy.random.SeedSequence(seed)`.
"""

from __future__ import annotations

import math
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from multiprocessing import get_context
from pathlib import Path

import cma
import mujoco
import numpy as np
import tomli_w

from research.likeness import likeness_cost, trajectory_likeness
from simulation.bodies.humanoid import Contact, check_runner, geometry
from simulation.core.dofs import ARM_NOISE_DOFS, DOF_NAMES
from simulation.mocap.cycles import CycleError
from simulation.runner.controller import ControllerParams
from simulation.runner.gait import arm_leg_correlation, gait_summary, per_cycle_p2p, windowed_drift
from simulation.runner.simulate import simulate

# name: (low, high) of the tuned parameters; the rest keep their values.
SEARCH_SPACE: dict[str, tuple[float, float]] = {
    "lean_rad": (0.0, 0.3),
    "torso_kp_pitch": (400.0, 2500.0),
    "torso_kd_pitch": (40.0, 300.0),
    "torso_kp_roll": (400.0, 2500.0),
    "torso_kd_roll": (40.0, 300.0),
    "torso_kp_yaw": (100.0, 800.0),
    "torso_kd_yaw": (10.0, 80.0),
    "k_v_s": (0.0, 0.25),
    "k_y_s": (0.0, 0.3),
    "hip_frame_weight": (0.0, 1.0),
    "swing_knee_tuck_rad": (0.8, 2.2),
    "swing_tuck_time_s": (0.05, 0.25),
    "swing_knee_land_rad": (0.05, 0.6),
    "trail_hip_rad": (-0.6, 0.3),
    "swing_hip_overshoot_rad": (0.0, 0.4),
    "swing_hip_kp": (80.0, 900.0),
    "swing_hip_kd": (5.0, 60.0),
    "swing_ankle_rad": (-0.3, 0.4),
    "ankle_world_weight": (0.0, 1.0),
    "tuck_until_final_flight": (0.0, 1.0),
    "load_knee_rad": (0.2, 1.0),
    "load_knee_kp": (100.0, 1200.0),
    "load_ankle_kp": (50.0, 600.0),
    "thrust_knee_rad": (-0.1, 0.5),
    "thrust_knee_kp": (200.0, 1500.0),
    "thrust_ankle_rad": (-0.9, 0.0),
    "thrust_ankle_kp": (100.0, 1000.0),
    "takeoff_vz_m_s": (0.3, 1.2),
    "loading_max_s": (0.04, 0.2),
    "arm_phase_rad": (1.0, 3.0),
    "steer_k_rad_per_m": (0.0, 0.3),
}

DEFAULT_WEIGHTS: dict[str, float] = {
    "survival": 10.0,  # per unit fraction of the episode not survived
    "speed": 4.0,  # per unit relative speed error beyond TuneConfig.speed_tolerance
    "flight": 3.0,  # per unit missing flight fraction below 0.2
    "cadence": 2.0,  # per step/s outside the config's cadence band (default 2.7 to 3.3 steps/s)
    "force": 1.0,  # per body weight of median stance-peak force above the config's force_max_bw
    "tilt": 2.0,  # per rad of mean torso tilt
    "stance": 1.0,  # per 10 ms of median stance time below the config's stance_min_s
    "hip_range": 1.5,  # per 0.1 rad of per-cycle hip flexion range below HIP_P2P_MIN_RAD
    "opposition": 1.0,  # per 0.1 of same-side shoulder-y/hip-y correlation above -0.6
    "lateral": 1.0,  # per m of lateral drift per 10 s above 0.5 m
    "heading": 1.0,  # per degree of heading drift per 10-s window above HEADING_MAX_DEG
    "knee_range": 1.0,  # per 0.1 rad of per-cycle knee flexion range below KNEE_P2P_MIN_RAD
    # research.likeness_cost of the noise-free episodes: the misses of the clip-likeness
    # targets (curve correlation, range and mean; shoulder x and z; knee at toe-off; thigh
    # retraction). Noisy episodes are not scored on it: their arms are meant to differ.
    "likeness": 0.0,
}
# 0.6 x the CMU clips' mean hip flexion range (1.36 rad), plus a margin: issue 6's lower bound.
HIP_P2P_MIN_RAD = 0.9
# Issue 6's lower bound on the median stance time (0.18 s) plus a margin: the default of
# TuneConfig.stance_min_s. The runner's contact length (speed x stance) barely moves under
# tuning, so a threshold far above 0.18 s buys stance with speed (docs/runners.md).
STANCE_MIN_S = 0.19
# The runner target (research.validate_runners.SPEED_TOLERANCE) allows 5% of the command; speed
# within it costs nothing, so that the tuner can spend it on stance time (at a given contact
# length, faster means a shorter stance). The default of TuneConfig.speed_tolerance: a tuner
# that sits at the edge of the band on its own episodes can fall outside it on held-out seeds,
# so a narrower band buys a margin.
SPEED_TOLERANCE = 0.05
# Issue 6 allows 2.4 to 3.4 steps/s; the default band keeps a margin inside it.
CADENCE_HZ = (2.7, 3.3)
# Issue 6 allows 3.5 body weights (people: about 2.5 to 3). A runner whose stance force sits at
# its ankle's torque limit can only lengthen its stance by pushing less hard for longer, so a
# lower threshold is a lever on stance time (docs/runners.md).
FORCE_MAX_BW = 3.0
# Issue 6's bound is 5 degrees per 10 s; the tuner aims under 3 for a margin.
HEADING_MAX_DEG = 3.0
# Episode seeds start here (x2): far above any stability seed set (0..N-1 with N in the tens).
TUNING_SEED_FLOOR = 1_000_000
# 0.6 x the CMU clips' mean knee flexion range (1.97 rad) is 1.18; 1.3 leaves a margin.
KNEE_P2P_MIN_RAD = 1.3


class TuneError(ValueError):
    """Bad tuning settings; the message names the setting."""


@dataclass(frozen=True)
class TuneConfig:
    runner: str
    seed: int = 0
    generations: int = 60
    population: int = 12
    sigma0: float = 0.15
    # 15 s: a 6-s episode cannot see a mode slower than itself; tuned on 6 s with the stance
    # and hip-range weights raised, both runners decayed after about 8 s (docs/runners.md).
    episode_s: float = 15.0
    episodes_clean: int = 1
    episodes_noisy: int = 2
    # Noise-free episodes at a slower command (issue 6 asks for 3.0 as well as 3.5 m/s).
    episodes_slow: int = 1
    slow_speed_m_s: float = 3.0
    # Seconds per slow episode (None: episode_s). A gait that decays slowly at 3.0 m/s can fall
    # at 10 to 60 s, which episodes as short as the others cannot see (docs/runners.md).
    slow_episode_s: float | None = None
    # Seconds per noisy episode (None: episode_s). The stability check runs 100 s under small
    # noise; a slow wander that tips the runner over after 20 s needs episodes that long.
    noisy_episode_s: float | None = None
    noise_p2p_rad: tuple[float, ...] = (0.65,)
    white_p2p_rad: float = 0.2
    stance_min_s: float = STANCE_MIN_S
    force_max_bw: float = FORCE_MAX_BW
    cadence_hz: tuple[float, float] = CADENCE_HZ
    # Relative speed error (fraction of the command) within which the speed term costs nothing.
    speed_tolerance: float = SPEED_TOLERANCE
    processes: int = 2
    max_wall_s: float | None = None
    weights: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_WEIGHTS))
    # Boxes added to (or replacing those of) SEARCH_SPACE: name -> (low, high).
    search: dict[str, tuple[float, float]] = field(default_factory=dict)
    log_path: Path | None = None
    # The body's contact physics the candidates run on (the start file's [body] table).
    contact: Contact = field(default_factory=Contact)

    @property
    def search_space(self) -> dict[str, tuple[float, float]]:
        return {**SEARCH_SPACE, **self.search}

    def __post_init__(self) -> None:
        check_runner(self.runner)
        for name in ("generations", "population", "processes"):
            if int(getattr(self, name)) < 1:
                raise TuneError(f"{name} must be >= 1; got {getattr(self, name)}")
        for name in ("episodes_clean", "episodes_noisy", "episodes_slow"):
            if int(getattr(self, name)) < 0:
                raise TuneError(f"{name} must be >= 0; got {getattr(self, name)}")
        if self.episodes_clean + self.episodes_noisy + self.episodes_slow < 1:
            raise TuneError("at least one episode per generation is needed")
        if self.population < 2:
            raise TuneError(f"population must be >= 2; got {self.population}")
        if not self.episode_s > 0:
            raise TuneError(f"episode_s must be > 0; got {self.episode_s}")
        for name in ("slow_episode_s", "noisy_episode_s"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise TuneError(f"{name} must be > 0; got {value}")
        if not self.noise_p2p_rad or not all(0 < a <= 3.0 for a in self.noise_p2p_rad):
            raise TuneError(
                "noise_p2p_rad must be one or more amplitudes in (0, 3] rad; "
                f"got {self.noise_p2p_rad}"
            )
        if not 0.05 <= self.stance_min_s <= 0.5:
            raise TuneError(f"stance_min_s must be in [0.05, 0.5] s; got {self.stance_min_s}")
        if not 0.0 <= self.speed_tolerance <= 0.5:
            raise TuneError(f"speed_tolerance must be in [0, 0.5]; got {self.speed_tolerance}")
        if not 1.0 <= self.force_max_bw <= 5.0:
            raise TuneError(f"force_max_bw must be in [1, 5] body weights; got {self.force_max_bw}")
        lo, hi = self.cadence_hz
        if not 1.0 <= lo < hi <= 5.0:
            raise TuneError(
                "cadence_hz must be (low, high) steps/s with 1 <= low < high <= 5; "
                f"got {self.cadence_hz}"
            )
        tunable = {f.name for f in fields(ControllerParams)} - {"control_every_steps", "speed_m_s"}
        for name, (lo, hi) in self.search.items():
            if name not in tunable:
                raise TuneError(f"search: {name!r} is not a tunable controller parameter")
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise TuneError(f"search: {name} needs low < high; got {lo}:{hi}")
        if self.sigma0 <= 0 or self.sigma0 > 1:
            raise TuneError(f"sigma0 must be in (0, 1]; got {self.sigma0}")


class SmoothArmNoise:
    """Tuning's noise: per arm DOF a sinusoid of random frequency (1 to 4 Hz) and phase, with
    peak-to-peak `p2p_rad` on shoulder y and a quarter of it on the other arm DOFs (sensor)."""
    injection = "sensor"
    dofs = ARM_NOISE_DOFS

    def __init__(self, p2p_rad: float, rng: np.random.Generator) -> None:
        scale = np.array(
            [1.0 if d.startswith("shoulder") and d.endswith("_y") else 0.25 for d in self.dofs]
        )
        self.amp = 0.5 * p2p_rad * scale
        self.freq_hz = rng.uniform(1.0, 4.0, size=len(self.dofs))
        self.phase = rng.uniform(0.0, 2 * math.pi, size=len(self.dofs))

    def __call__(self, t_s: float, cycle_u: float) -> np.ndarray:
        del cycle_u
        if t_s < 0:
            return np.zeros(len(self.dofs))
        return self.amp * np.sin(2 * math.pi * self.freq_hz * t_s + self.phase)


class WhiteArmNoise:
    """Tuning's white noise: uniform draws of `p2p_rad` peak-to-peak on every arm DOF, held for
    1 / rate_hz (the validation's white-noise check, here with the tuner's own draws)."""
    injection = "sensor"
    dofs = ARM_NOISE_DOFS

    def __init__(self, p2p_rad: float, rng: np.random.Generator, rate_hz: float = 30.0) -> None:
        self.p2p_rad = p2p_rad
        self.rate_hz = rate_hz
        self.draws = rng.uniform(-0.5, 0.5, size=(4096, len(self.dofs)))

    def __call__(self, t_s: float, cycle_u: float) -> np.ndarray:
        del cycle_u
        if t_s < 0:
            return np.zeros(len(self.dofs))
        k = int(t_s * self.rate_hz) % self.draws.shape[0]
        return self.p2p_rad * self.draws[k]


def decode(
    x: np.ndarray, base: ControllerParams,
    space: dict[str, tuple[float, float]] = SEARCH_SPACE,
) -> ControllerParams:  # fmt: skip
    values = base.to_dict()
    for xi, (name, (lo, hi)) in zip(np.clip(x, 0.0, 1.0), space.items(), strict=True):
        values[name] = float(lo + xi * (hi - lo))
    return ControllerParams.from_dict(values)


def encode(
    params: ControllerParams, space: dict[str, tuple[float, float]] = SEARCH_SPACE
) -> np.ndarray:
    values = params.to_dict()
    return np.array([(values[n] - lo) / (hi - lo) for n, (lo, hi) in space.items()]).clip(0.0, 1.0)


@dataclass(frozen=True)
class Episode:
    seed: int
    noise_p2p_rad: float
    noise_kind: str = "smooth"  # "smooth" (SmoothArmNoise) or "white" (WhiteArmNoise)
    speed_m_s: float | None = None  # the command; None: the params' own speed
    duration_s: float | None = None  # simulated seconds; None: the configuration's episode_s


def episode_cost(
    runner: str, params: ControllerParams, episode: Episode, duration_s: float,
    weights: dict[str, float], stance_min_s: float = STANCE_MIN_S,
    force_max_bw: float = FORCE_MAX_BW, cadence_hz: tuple[float, float] = CADENCE_HZ,
    contact: Contact | None = None, speed_tolerance: float = SPEED_TOLERANCE,
) -> tuple[float, dict[str, float]]:  # fmt: skip
    """One episode's cost (lower is better) and its terms."""
    ss = np.random.SeedSequence(episode.seed)
    sim_rng, noise_rng = (np.random.default_rng(s) for s in ss.spawn(2))
    noise: SmoothArmNoise | WhiteArmNoise | None = None
    if episode.noise_p2p_rad > 0:
        kind = WhiteArmNoise if episode.noise_kind == "white" else SmoothArmNoise
        noise = kind(episode.noise_p2p_rad, noise_rng)
    command = params.speed_m_s if episode.speed_m_s is None else episode.speed_m_s
    tr = simulate(runner, duration_s=duration_s, warmup_s=0.0, rng=sim_rng, perturbation=noise,
                  params=params, command_speed_m_s=episode.speed_m_s,
                  contact=contact)  # fmt: skip
    survived = float(tr.times_s[-1]) / duration_s
    g = gait_summary(tr, geometry(runner).mass_kg, skip_s=min(1.0, 0.3 * duration_s))
    # One 10-s window when the episode is long enough (issue 6 measures heading per 10 s).
    heading_rad = windowed_drift(tr, 10.0, 0.0)[0] if tr.times_s[-1] >= 10.0 else 0.0
    cadence = g.step_frequency_hz
    cad_pen = max(0.0, cadence_hz[0] - cadence) + max(0.0, cadence - cadence_hz[1])
    terms = {
        "survival": 1.0 - survived,
        "speed": speed_term(g.mean_speed_m_s, command, survived, speed_tolerance),
        "flight": max(0.0, 0.2 - g.flight_fraction) / 0.2,
        "cadence": min(cad_pen, 3.0),
        "force": max(0.0, g.median_peak_force_bw - force_max_bw)
        if math.isfinite(g.median_peak_force_bw)
        else 1.0,
        "tilt": g.mean_tilt_rad,
        "stance": max(0.0, stance_min_s - g.stance_time_s) / 0.01 if math.isfinite(g.stance_time_s)
        else 3.0,
        "hip_range": max(0.0, HIP_P2P_MIN_RAD - _joint_p2p(tr, "hip")) / 0.1,
        "knee_range": max(0.0, KNEE_P2P_MIN_RAD - _joint_p2p(tr, "knee")) / 0.1,
        "opposition": max(0.0, _worst_opposition(tr) + 0.6) / 0.1,
        "lateral": max(0.0, g.lateral_drift_m_per_10s - 0.5),
        "heading": max(0.0, math.degrees(heading_rad) - HEADING_MAX_DEG),
    }  # fmt: skip
    if weights.get("likeness", 0.0) > 0.0 and episode.noise_p2p_rad == 0.0:
        terms["likeness"] = _likeness_term(tr)
    cost = sum(weights.get(k, 0.0) * v for k, v in terms.items())
    return cost, terms


def _likeness_term(tr) -> float:
    """likeness_cost of a run's 30-fps frames; a run with no whole kinematic cycle pays 10."""
    if tr.fell or tr.times_s[-1] < 3.0:
        return 10.0
    try:
        return likeness_cost(trajectory_likeness(tr))
    except CycleError:
        return 10.0


def speed_term(
    speed_m_s: float, command_m_s: float, survived: float,
    tolerance: float = SPEED_TOLERANCE,
) -> float:  # fmt: skip
    """Relative speed error beyond `tolerance`, times the fraction of the episode survived
    (a run that falls early is priced by the survival term, not twice)."""
    return max(0.0, abs(speed_m_s - command_m_s) / command_m_s - tolerance) * survived


def _joint_p2p(tr, joint: str) -> float:
    """Mean per-cycle peak-to-peak (rad) of `joint`'s flexion (y) over both sides; 0 if none."""
    angles = tr.angles_rad()
    values = [per_cycle_p2p(angles[:, DOF_NAMES.index(f"{joint}_{s}_y")], tr.cycle_u) for s in "lr"]
    value = float(np.mean(values))
    return value if math.isfinite(value) else 0.0


def _worst_opposition(tr) -> float:
    """The larger of the two sides' shoulder-y/hip-y correlations (opposition: negative)."""
    angles = tr.angles_rad()[:: max(1, round(1 / (30.0 * tr.timestep_s)))]
    if angles.shape[0] < 10:
        return 1.0
    values = [arm_leg_correlation(angles, s) for s in "lr"]
    return float(max(values)) if all(math.isfinite(v) for v in values) else 1.0


def evaluate_candidate(args: tuple) -> float:
    runner, params, episodes, duration_s, weights, limits, contact, speed_tolerance = args
    total = 0.0
    for ep in episodes:
        seconds = duration_s if ep.duration_s is None else ep.duration_s
        cost, _ = episode_cost(runner, params, ep, seconds, weights, *limits, contact=contact,
                               speed_tolerance=speed_tolerance)
        total += cost
    return total / len(episodes)


def _episodes(cfg: TuneConfig, generation: int) -> list[Episode]:
    seq = np.random.SeedSequence(cfg.seed, spawn_key=(1, generation))
    n_clean, n_noisy = cfg.episodes_clean, cfg.episodes_noisy
    draws = seq.generate_state(n_clean + n_noisy + cfg.episodes_slow)
    # Tuning seeds are even; held-out validation seeds are odd: they can never coincide. The
    # floor keeps them above the stability seeds (0..N-1, `simulation.limits.trials`) too, so a
    # limit is never measured on a seed the optimiser saw.
    seeds = [(int(s) + TUNING_SEED_FLOOR) * 2 for s in draws]
    eps = [Episode(s, 0.0) for s in seeds[:n_clean]]
    eps += [Episode(s, 0.0, speed_m_s=cfg.slow_speed_m_s, duration_s=cfg.slow_episode_s)
            for s in seeds[n_clean + n_noisy :]]
    for j, s in enumerate(seeds[n_clean : n_clean + n_noisy]):
        # Alternate smooth noise (the amplitudes in turn) and white noise held at 30 Hz.
        if j % 2 == 1 and cfg.white_p2p_rad > 0:
            eps.append(Episode(s, cfg.white_p2p_rad, "white", duration_s=cfg.noisy_episode_s))
        else:
            amp = cfg.noise_p2p_rad[(j // 2) % len(cfg.noise_p2p_rad)]
            eps.append(Episode(s, amp, duration_s=cfg.noisy_episode_s))
    return eps


@dataclass
class TuneResult:
    params: ControllerParams
    mean_x: np.ndarray
    history: list[dict[str, float]]
    wall_s: float
    evaluations: int


def tune(
    cfg: TuneConfig,
    base: ControllerParams,
    log: Callable[[str], None] | None = None,
    on_generation: Callable[[int, ControllerParams], None] | None = None,
) -> TuneResult:
    """Run CMA-ES from `base`; returns the decoded CMA mean. `on_generation(g, mean)` sees the
    decoded mean after every generation (the CLI saves it, so a stopped run leaves its state)."""
    start = time.monotonic()
    space = cfg.search_space
    x0 = encode(base, space)
    es = cma.CMAEvolutionStrategy(
        x0.tolist(), cfg.sigma0,
        {"seed": int(np.random.SeedSequence(cfg.seed).generate_state(1)[0]) % (2**31 - 1) + 1,
         "popsize": cfg.population, "bounds": [0.0, 1.0], "verbose": -9,
         "maxiter": cfg.generations},
    )  # fmt: skip
    history: list[dict[str, float]] = []
    evaluations = 0
    pool = get_context("fork").Pool(cfg.processes) if cfg.processes > 1 else None
    try:
        for gen in range(cfg.generations):
            xs = es.ask()
            eps = _episodes(cfg, gen)
            limits = (cfg.stance_min_s, cfg.force_max_bw, cfg.cadence_hz)
            jobs = [(cfg.runner, decode(np.asarray(x), base, space), eps, cfg.episode_s,
                     cfg.weights, limits, cfg.contact, cfg.speed_tolerance)
                    for x in xs]  # fmt: skip
            costs = (pool.map(evaluate_candidate, jobs) if pool
                     else [evaluate_candidate(j) for j in jobs])
            evaluations += len(xs)
            es.tell(xs, costs)
            row = {"generation": gen, "best": float(min(costs)), "median": float(np.median(costs)),
                   "sigma": float(es.sigma), "wall_s": time.monotonic() - start}  # fmt: skip
            history.append(row)
            if log:
                log(" ".join(f"{k}={v:.4g}" for k, v in row.items()))
            if on_generation:
                on_generation(gen, decode(_phenotype_mean(es), base, space))
            if cfg.max_wall_s is not None and time.monotonic() - start > cfg.max_wall_s:
                break
    finally:
        if pool:
            pool.close()
            pool.join()
    mean = _phenotype_mean(es)
    params = decode(mean, base, space)
    return TuneResult(params, mean, history, time.monotonic() - start, evaluations)


def _phenotype_mean(es) -> np.ndarray:
    """The CMA mean in the parameter box. `es.mean` lives in cma's genotype space, which its
    bound transform folds back into [0, 1]; clipping the genotype instead would put every
    parameter that drifted past a bound onto that bound, a point the search never sampled."""
    return np.asarray(es.result.xfavorite, dtype=float)


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                             cwd=Path(__file__).resolve().parent, check=True)  # fmt: skip
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def params_document(cfg: TuneConfig, result: TuneResult) -> dict:
    return {
        "meta": {
            "runner": cfg.runner,
            "tuned": True,
            "mujoco_version": mujoco.__version__,
            "commit": git_commit(),
            "tuning_seed": cfg.seed,
            "tuning_wall_s": round(result.wall_s, 1),
            "generations": len(result.history),
            "population": cfg.population,
            "evaluations": result.evaluations,
            "episode_s": cfg.episode_s,
            "episodes_clean": cfg.episodes_clean,
            "episodes_noisy": cfg.episodes_noisy,
            "episodes_slow": cfg.episodes_slow,
            "slow_speed_m_s": cfg.slow_speed_m_s,
            "slow_episode_s": cfg.slow_episode_s or cfg.episode_s,
            "noisy_episode_s": cfg.noisy_episode_s or cfg.episode_s,
            "noise_p2p_rad": list(cfg.noise_p2p_rad),
            "white_p2p_rad": cfg.white_p2p_rad,
            "stance_min_s": cfg.stance_min_s,
            "force_max_bw": cfg.force_max_bw,
            "cadence_hz": list(cfg.cadence_hz),
            "speed_tolerance": cfg.speed_tolerance,
            "search_added": {k: list(v) for k, v in cfg.search.items()},
            "result": "CMA-ES mean (not the best-ever candidate)",
            "final_median_cost": result.history[-1]["median"] if result.history else math.nan,
        },
        "objective_weights": dict(cfg.weights),
        "body": cfg.contact.to_dict(),
        "controller": result.params.to_dict(),
    }


def write_params(path: Path, document: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(tomli_w.dumps(document).encode("utf-8"))
