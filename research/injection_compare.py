"""Sensor against torque injection (paper section 3: why the paper perturbs the servo's sensed
angle, Eq. 5, rather than its torque, Eq. 4).

The two are matched by the disturbance they cause: the RMS of the arm angles about the same
seed's unperturbed arm swing at the same gait phase (a chaotic gait drifts in time against its
unperturbed run, so a time-aligned difference would measure the drift, not the noise), and then
compared by the mean squared jerk of the arm DOFs (the paper
found torque noise jerky and unnatural). The algebra is not the difference: tau_p = -k theta_p IS
sensor noise (tests/simulation/test_injection.py shows it to 1e-9); the difference is the waveform.
Sensor noise uses a smooth in-phase waveform in rad; torque noise its own white waveform in N m,
redrawn at every physics step (900 Hz; simulate() evaluates the perturbation before every physics
step for a redraw rate above the control rate), as the paper redrew it.

Deviation and jerk are over the arm noise DOFs (shoulder x, y, z and elbow, both sides) after the
warm-up; jerk = third finite difference / dt^3, in rad/s^3, at the video rate (30 fps: what a
viewer sees) and at the physics rate.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from simulation.bodies.humanoid import TIMESTEP_S
from simulation.core.executor import Executor
from simulation.core.vocabulary import PAPER_PREFERRED_PCT
from simulation.limits.search import StabilityError
from simulation.limits.trials import (
    SeedSetup,
    StabilityConfig,
    reference_gain_nm_per_rad,
    run_seed,
    runner_params,
    search_executor,
    seed_setup,
)
from simulation.noise.injection import NoisePerturbation, NoiseSetup
from simulation.noise.signals import NoiseSpec

DEFAULT_SEEDS = (0, 1, 2)
MATCH_REL_TOL = 0.03  # torque and sensor deviations match within 3%


def mean_squared_jerk(angles_rad: np.ndarray, dt_s: float) -> float:
    """Mean over time and DOFs of the squared third derivative (rad^2/s^6), by finite
    differences of a (T, n) array sampled every dt_s."""
    a = np.asarray(angles_rad, dtype=float)
    if a.ndim != 2 or a.shape[0] < 4:
        raise StabilityError(f"angles_rad: need (T >= 4, n) samples, got shape {a.shape}")
    jerk = np.diff(a, n=3, axis=0) / dt_s**3
    return float(np.mean(jerk**2))


PHASE_BINS = 60


def phase_profile(
    cycle_u: np.ndarray, angles_rad: np.ndarray, bins: int = PHASE_BINS
) -> np.ndarray:
    """(bins, n) mean angle per gait-phase bin over a run's cycles (the nominal arm swing)."""
    phase = np.mod(np.asarray(cycle_u, dtype=float), 1.0)
    idx = np.minimum((phase * bins).astype(int), bins - 1)
    out = np.empty((bins, angles_rad.shape[1]))
    for b in range(bins):
        sel = idx == b
        if not sel.any():
            raise StabilityError(f"cycle_u: no sample in gait-phase bin {b} of {bins}")
        out[b] = angles_rad[sel].mean(axis=0)
    return out


def phase_aligned_rms(cycle_u: np.ndarray, angles_rad: np.ndarray, profile: np.ndarray) -> float:
    """RMS (rad) of the angles about the nominal profile at each sample's own gait phase, so the
    gait drifting in time against the unperturbed run is not counted as deviation."""
    bins = profile.shape[0]
    x = np.mod(np.asarray(cycle_u, dtype=float), 1.0) * bins - 0.5
    lo = np.floor(x).astype(int)
    w = (x - lo)[:, None]
    ref = (1 - w) * profile[lo % bins] + w * profile[(lo + 1) % bins]
    return float(np.sqrt(np.mean((np.asarray(angles_rad) - ref) ** 2)))


def match_amplitude(
    deviation_of: Callable[[float], float],
    target: float,
    *,
    lo: float,
    hi: float,
    rel_tol: float = 0.03,
    max_iter: int = 24,
) -> tuple[float, float]:
    """The amplitude whose deviation matches `target` within rel_tol, by bisection in log
    amplitude on a deviation that grows with amplitude (inf where the run fell). Returns
    (amplitude, its deviation)."""
    if not (0 < lo < hi and target > 0):
        raise StabilityError(f"match: need 0 < lo < hi and target > 0, got {lo}, {hi}, {target}")
    d_hi = deviation_of(hi)
    if math.isfinite(d_hi) and d_hi < target:
        raise StabilityError(
            f"match: even amplitude {hi:g} deviates only {d_hi:.4g} < {target:.4g}"
        )
    best = (hi, d_hi)
    for _ in range(max_iter):
        mid = math.sqrt(lo * hi)
        d = deviation_of(mid)
        if math.isfinite(d) and abs(d - target) < abs(best[1] - target):
            best = (mid, d)
        if math.isfinite(d) and abs(d / target - 1.0) <= rel_tol:
            return mid, d
        if math.isfinite(d) and d < target:
            lo = mid
        else:
            hi = mid
    return best


@dataclass(frozen=True)
class _Run:
    config: StabilityConfig  # its injection and noise say which perturbation
    setup: SeedSetup
    amplitude: float
    keep_angles: bool = False


@dataclass(frozen=True)
class RunOut:
    fell: bool
    arm_physics_rad: np.ndarray  # (N, 8) after the warm-up
    arm_video_rad: np.ndarray  # (F, 8) at 30 fps
    motion: Any = None  # the video Motion when keep_angles
    cycle_u: np.ndarray | None = None  # (N,) the controller's gait coordinate after the warm-up


def run_arm(task: _Run) -> RunOut:
    """One run's arm-DOF angles (a pool task)."""


    c, s = task.config, task.setup
    pert = None
    if task.amplitude > 0:
        pert = NoisePerturbation(s.noise, c.injection, task.amplitude)
    tr = run_seed(c, s.seed, pert)
    dofs = tuple(s.noise.spec.dofs)
    cols = [tr.qpos_adr[d] for d in dofs]
    rec = tr.times_s >= -0.5 * tr.timestep_s
    vid = tr.video_indices(30.0)
    return RunOut(
        tr.fell,
        tr.qpos[rec][:, cols],
        tr.qpos[vid][:, cols],
        tr.video_motion(30.0) if task.keep_angles else None,
        tr.cycle_u[rec].copy(),
    )


@dataclass
class Comparison:
    runner: str
    seeds: tuple[int, ...]
    reference_dof: str
    reference_p2p_rad: float
    sensor_noise: str
    sensor_amplitude_rad: float
    torque_noise: str
    torque_resample_hz: float
    torque_amplitude_nm: float
    rms_deviation_sensor_rad: float
    rms_deviation_torque_rad: float
    rms_deviation_nominal_rad: float  # the unperturbed runs about their own profile
    jerk_video: dict[str, float]  # "nominal" / "sensor" / "torque" -> mean squared jerk
    jerk_physics: dict[str, float]
    fell: dict[str, int]
    matched: bool = True  # False: no torque amplitude gave the sensor's deviation (see note)
    videos: dict[str, str] = field(default_factory=dict)
    note: str = ""

    @property
    def jerk_ratio_video(self) -> float:
        return self.jerk_video["torque"] / self.jerk_video["sensor"]


def control_rate_hz(runner: str, params_path: str | None = None) -> float:
    every = runner_params(runner, params_path).controller.control_every_steps
    return 1.0 / (TIMESTEP_S * every)


def physics_rate_hz() -> float:
    """The physics rate (Hz): the torque noise's redraw rate here, one draw per physics step."""
    return 1.0 / TIMESTEP_S


def compare_injections(
    runner: str,
    *,
    seeds: Sequence[int] = DEFAULT_SEEDS,
    sensor_noise: str = "in_phase_sine",
    sensor_amplitude_rad: float | None = None,
    horizon_s: float = 10.0,
    workers: int | None = None,
    video_dir: Path | None = None,
    params_path: str | None = None,
) -> Comparison:
    """Match torque (white, every physics step) to sensor noise by RMS arm deviation; compare
    jerk. The sensor amplitude defaults to the paper's preferred 17% of the nominal range."""
    seeds = tuple(int(s) for s in seeds)
    rate = physics_rate_hz()
    sens = StabilityConfig(
        runner=runner, noise=sensor_noise, injection="sensor", seeds=seeds, horizon_s=horizon_s
    )
    torq = StabilityConfig(
        runner=runner,
        noise="white",
        injection="torque",
        seeds=seeds,
        horizon_s=horizon_s,
        resample_hz=rate,
        params_path=params_path,
    )
    with search_executor(workers=workers) as pool:
        return _compare(
            runner, seeds, sensor_noise, sensor_amplitude_rad, sens, torq, rate, pool, video_dir
        )


def _compare(
    runner: str,
    seeds: tuple[int, ...],
    sensor_noise: str,
    sensor_amplitude_rad: float | None,
    sens: StabilityConfig,
    torq: StabilityConfig,
    rate: float,
    pool: Executor,
    video_dir: Path | None,
) -> Comparison:

    sens_setups = pool.map(seed_setup, [(sens, s) for s in seeds])
    fallen = [s.seed for s in sens_setups if s.nominal_fell]
    if fallen:
        raise StabilityError(f"seeds: {fallen} fall without noise; pick seeds that run")
    torq_setups = [_torque_setup(torq, s) for s in sens_setups]
    ref_dof = sens_setups[0].reference_dof or ""
    ref_p2p = float(np.mean([s.reference_p2p_rad for s in sens_setups]))
    amp_s = (
        PAPER_PREFERRED_PCT / 100.0 * ref_p2p
        if sensor_amplitude_rad is None
        else float(sensor_amplitude_rad)
    )

    def runs(
        config: StabilityConfig, setups: list[SeedSetup], amp: float, keep: bool = False
    ) -> list[RunOut]:
        return pool.map(run_arm, [_Run(config, s, amp, keep) for s in setups])

    nominal = runs(sens, sens_setups, 0.0)
    sensor = runs(sens, sens_setups, amp_s, keep=video_dir is not None)

    profiles = [phase_profile(n.cycle_u, n.arm_physics_rad) for n in nominal]

    def deviation(outs: list[RunOut]) -> float:
        if any(o.fell for o in outs):
            return math.inf
        return float(
            np.mean(
                [
                    phase_aligned_rms(o.cycle_u, o.arm_physics_rad, prof)
                    for o, prof in zip(outs, profiles, strict=True)
                ]
            )
        )

    target = deviation(sensor)
    if not math.isfinite(target):
        raise StabilityError(f"sensor_amplitude_rad: the runner falls at {amp_s:.3f} rad")
    cache: dict[float, list[RunOut]] = {}

    def torque_dev(amp_nm: float) -> float:
        cache[amp_nm] = runs(torq, torq_setups, amp_nm)
        return deviation(cache[amp_nm])

    # Search around the torque that would hold the reference DOF off by the sensor amplitude.
    k = _gain(ref_dof)
    amp_t, _ = match_amplitude(
        torque_dev, target, lo=0.01 * k * amp_s, hi=200.0 * k * amp_s, rel_tol=MATCH_REL_TOL
    )
    torque = cache[amp_t]
    dt_video = 1.0 / 30.0
    jerk_v = {
        name: float(np.mean([mean_squared_jerk(o.arm_video_rad, dt_video) for o in outs]))
        for name, outs in (("nominal", nominal), ("sensor", sensor), ("torque", torque))
    }
    jerk_p = {
        name: float(np.mean([mean_squared_jerk(o.arm_physics_rad, TIMESTEP_S) for o in outs]))
        for name, outs in (("nominal", nominal), ("sensor", sensor), ("torque", torque))
    }
    result = Comparison(
        runner=runner,
        seeds=seeds,
        reference_dof=ref_dof,
        reference_p2p_rad=ref_p2p,
        sensor_noise=sensor_noise,
        sensor_amplitude_rad=amp_s,
        torque_noise="white",
        torque_resample_hz=rate,
        torque_amplitude_nm=amp_t,
        rms_deviation_sensor_rad=target,
        rms_deviation_torque_rad=deviation(torque),
        rms_deviation_nominal_rad=deviation(nominal),
        jerk_video=jerk_v,
        jerk_physics=jerk_p,
        fell={"sensor": sum(o.fell for o in sensor), "torque": sum(o.fell for o in torque)},
    )
    dev_t = result.rms_deviation_torque_rad
    if not (math.isfinite(dev_t) and abs(dev_t / target - 1.0) <= MATCH_REL_TOL):
        result.matched = False
        result.note = (
            f"not matched: the closest torque amplitude deviates {dev_t:.4g} rad against the "
            f"sensor's {target:.4g} (the runner falls before torque noise disturbs it as much)"
        )
    if video_dir is not None:
        (torque_video,) = runs(torq, torq_setups[:1], amp_t, keep=True)
        result.videos, video_note = render_pair(
            runner, sensor[0].motion, torque_video.motion, video_dir
        )
        result.note = "; ".join(x for x in (result.note, video_note) if x)
    return result


def _gain(dof: str) -> float:
    return reference_gain_nm_per_rad(dof)


def _torque_setup(config: StabilityConfig, sensor_setup: SeedSetup) -> SeedSetup:
    """The sensor seed's setup with a white torque waveform (same scale table, same seed)."""


    assert sensor_setup.noise is not None
    spec = NoiseSpec(
        type="white",
        dofs=tuple(sensor_setup.noise.spec.dofs),
        seed=sensor_setup.seed,
        resample_hz=config.resample_hz,
    )
    noise = NoiseSetup(
        spec=spec,
        knot_phases=None,
        scale=dict(sensor_setup.noise.scale),
        duration_s=config.horizon_s,
    )
    return replace(sensor_setup, noise=noise)


def render_pair(
    runner: str,
    sensor_motion: Any,
    torque_motion: Any,
    out_dir: Path,
    *,
    width: int = 320,
    height: int = 240,
) -> tuple[dict[str, str], str]:
    """Two videos of the same seed, sensor and torque noise, with the precompute's renderer.
    Returns ({"sensor": path, "torque": path}, note); no videos and the reason when the
    renderer cannot run here."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import mujoco

        from simulation.bodies.humanoid import build_spec
        from simulation.pipeline.encode import VideoWriter
        from simulation.pipeline.render import MotionRenderer, build_scene, load_render_settings
    except ImportError as exc:
        return {}, f"no videos: the renderer is not available ({exc})"
    settings = load_render_settings()
    out_dir.mkdir(parents=True, exist_ok=True)
    paths: dict[str, str] = {}
    try:
        for name, motion in (("sensor", sensor_motion), ("torque", torque_motion)):
            x = motion.root_pos_m[:, 0]
            model = build_scene(
                mujoco.MjSpec.from_string(build_spec(runner).to_xml()),
                settings,
                width=width,
                height=height,
                x_range_m=(float(x.min()), float(x.max())),
            )
            path = out_dir / f"injection-{runner}-{name}.mp4"
            with (
                MotionRenderer(model, settings, width=width, height=height) as drawer,
                VideoWriter(
                    path, fps=30, width=width, height=height, settings=settings.encode
                ) as writer,
            ):
                for frame in drawer.frames(motion, 30.0):
                    writer.write(frame)
            paths[name] = str(path)
    except Exception as exc:  # noqa: BLE001 - rendering is optional here: report why it failed
        return paths, f"videos incomplete: {type(exc).__name__}: {exc}"
    return paths, ""
