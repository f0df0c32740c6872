"""The precompute: one stimulus set (N levels of one source, noise type, injection and seed)
rendered to H.264 with its manifest, on a local process pool or a Dask cluster, cached by set id.

Flow: resolve the source to its unperturbed motion at video rate (a looped clip, or a simulated run)
-> scale table and in-phase knot phases from that motion -> the set's maximum -> one task per level
(motion with noise, trajectory .npz, frames, H.264, poster, geometric checks) -> per-level checks
against level 0, figures, manifest -> the temporary folder renamed to `OUT/<set_id>`.

Every level draws the same unit noise signals (common random numbers): level k's perturbation is
`amplitude(k) * scale[dof] * signal(x)`, so levels differ only in that factor. Tasks are pure
functions of a picklable `LevelTask`, so the pool's size (and Dask) never changes the result.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from simulation.code_hash import code_sha256, library_versions
from simulation.manifest import (
    SCHEMA,
    FileEntry,
    Level,
    LevelChecks,
    Manifest,
    ManifestError,
    set_id_of,
    sha256_file,
    verify_set,
    write_manifest,
)
from simulation.motion import Motion

RUNNERS = ("male", "female")
INJECTIONS = ("kinematic", "sensor", "torque")
LIMITS_TOML = Path(__file__).resolve().parent / "results" / "limits.toml"
SHARED_MOCAP = Path(__file__).resolve().parents[1].parent / "shared" / "mocap" / "cmu-09"
# For a clip nothing falls over, so its maximum is given (radians) or found by a rule. `kinematic`
# (the default for clips): the largest amplitude keeping the perturbed joints in their range and the
# hands out of the torso (`simulation.mocap.kinematic_limit`). `paper-ratio`: the paper's measured
# stability limit of its male runner as a share of that runner's nominal range (section 5: 0.65 rad
# peak-to-peak of 1.5 rad on shoulder y, about 43 %), applied to the clip's own reference DOF.
CLIP_LIMIT_RULES = ("kinematic", "paper-ratio")
PAPER_LIMIT_RAD = 0.65
PAPER_NOMINAL_RAD = 1.5
DEFAULT_CLIP_MAXIMUM_PCT = 100.0 * PAPER_LIMIT_RAD / PAPER_NOMINAL_RAD
STAGES = ("limit search", "motion", "rendering", "encoding")

Progress = Callable[[str, float, float], None]
"""progress(stage, done, total): called from the parent process as work advances."""


class PrecomputeError(ValueError):
    """A request the precompute cannot carry out; the message names the parameter."""


@dataclass(frozen=True)
class SetRequest:
    """Everything that determines one stimulus set (workers, Dask and quiet are not in here)."""

    mocap: Path | None = None
    runner: str | None = None
    body: str | None = None
    noise: str = "in_phase_sine"
    injection: str | None = None
    seed: int = 1
    levels: int = 10
    duration_s: float = 10.0
    fps: int = 30
    width: int = 640
    height: int = 480
    limit: str | float | None = None
    view: str | None = None
    title: str = ""

    def validated(self) -> SetRequest:
        """The request with defaults filled in, or PrecomputeError naming the bad parameter."""
        from simulation.noise import NOISE_TYPES

        if (self.mocap is None) == (self.runner is None):
            raise PrecomputeError(
                "give exactly one source: --mocap CLIP.bvh or --runner male|female")
        if self.runner is not None and self.runner not in RUNNERS:
            raise PrecomputeError(
                f"runner: unknown runner {self.runner!r}; known: {', '.join(RUNNERS)}")
        if self.body is not None and self.body not in (*RUNNERS, "clip"):
            raise PrecomputeError(f"body: must be male, female or clip, got {self.body!r}")
        if self.runner is not None and self.body not in (None, self.runner):
            raise PrecomputeError("body: a simulated runner is rendered on its own body")
        if self.mocap is not None and not Path(self.mocap).is_file():
            raise PrecomputeError(f"mocap: no such clip file {str(self.mocap)!r}")
        if self.noise not in NOISE_TYPES:
            raise PrecomputeError(
                f"noise: unknown noise type {self.noise!r}; known: {', '.join(NOISE_TYPES)}")
        injection = self.injection or ("kinematic" if self.mocap is not None else "sensor")
        if injection not in INJECTIONS:
            raise PrecomputeError(
                f"injection: must be one of {', '.join(INJECTIONS)}, got {injection!r}")
        if self.mocap is not None and injection != "kinematic":
            raise PrecomputeError("injection: a clip has no servos; only kinematic applies")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise PrecomputeError(f"seed: must be an integer >= 0, got {self.seed!r}")
        if isinstance(self.levels, bool) or not isinstance(self.levels, int) or self.levels < 2:
            raise PrecomputeError(f"levels: need at least 2, got {self.levels!r}")
        if not isinstance(self.fps, int) or isinstance(self.fps, bool) or self.fps <= 0:
            raise PrecomputeError(f"fps: must be a positive integer, got {self.fps!r}")
        if not (isinstance(self.duration_s, int | float) and not isinstance(self.duration_s, bool)
                and math.isfinite(self.duration_s) and self.duration_s > 0):
            raise PrecomputeError(f"duration: must be > 0 s, got {self.duration_s!r}")
        if round(self.duration_s * self.fps) < 2:
            raise PrecomputeError("duration: must hold at least 2 frames at this fps")
        for name in ("width", "height"):
            value = getattr(self, name)
            if not isinstance(value, int) or value <= 0 or value % 2:
                raise PrecomputeError(
                    f"size: {name} must be a positive even number (yuv420p), got {value!r}")
        limit = self.limit
        if limit is None:
            limit = "auto" if self.runner is not None else "kinematic"
        if limit == "auto":
            if self.runner is None:
                raise PrecomputeError(
                    "limit: 'auto' is for simulated runners; a clip takes kinematic, "
                    "paper-ratio or RAD")
        elif limit in CLIP_LIMIT_RULES:
            if self.runner is not None:
                raise PrecomputeError(
                    f"limit: {limit!r} is for clips; a simulated runner takes auto or RAD")
        else:
            try:
                limit = float(limit)
            except (TypeError, ValueError):
                raise PrecomputeError(
                    "limit: expected auto (runners), kinematic or paper-ratio (clips), or "
                    f"radians, got {limit!r}") from None
            if not (math.isfinite(limit) and limit > 0):
                raise PrecomputeError(f"limit: must be > 0 rad peak-to-peak, got {limit!r}")
        from simulation.render import VIEWS

        if self.view is not None and self.view not in VIEWS:
            raise PrecomputeError(f"view: must be one of {', '.join(VIEWS)}, got {self.view!r}")
        return replace(self, injection=injection, limit=limit,
                       mocap=None if self.mocap is None else Path(self.mocap),
                       body=self.body or ("clip" if self.mocap is not None else self.runner))

    @property
    def n_frames(self) -> int:
        return int(round(self.duration_s * self.fps))


# ----------------------------------------------------------------------------------------------
# Sources


@dataclass(frozen=True)
class Source:
    """A resolved source: its unperturbed motion at video rate and how to draw and perturb it."""

    manifest: dict[str, Any]
    id_inputs: dict[str, Any]
    nominal: Motion
    body_xml: str
    runner: str | None = None
    sim_seed: int = 0
    # For the kinematic maximum of a clip: its skeleton and its looped motion on that skeleton
    # (the criterion is the clip's own body, whichever body the set is drawn on).
    skeleton: Any = None
    skeleton_motion: Motion | None = None


def _body_xml(body: str, clip: Any = None) -> str:
    if body == "clip":
        from simulation.mocap import clip_body_spec

        return clip_body_spec(clip).to_xml()
    from simulation.bodies import build_spec

    return build_spec(body).to_xml()


def _mocap_source(request: SetRequest) -> Source:
    from simulation.looping import loop_clip
    from simulation.mocap import load_clip, retarget, retarget_error_cm

    try:
        clip = load_clip(request.mocap)
        looped = loop_clip(clip, request.duration_s, float(request.fps))
    except ValueError as exc:
        raise PrecomputeError(f"mocap: {request.mocap}: {exc}") from None
    motion = looped.motion
    if motion.n_frames != request.n_frames:
        raise PrecomputeError(
            f"mocap: the looped clip has {motion.n_frames} frames, expected {request.n_frames}")
    seam = _jsonable(dict(looped.seam))
    body_xml = _body_xml(request.body, clip)
    if request.body != "clip":
        # Joint angles copied, the root path scaled by the ratio of the legs so the feet do not
        # skate; the noise is added to these angles afterwards, so every level has the same
        # root path. retarget() lifts the lowest foot sphere to the floor; the render's sole
        # (every foot geom) may sit a little lower, hence the residual shift.
        try:
            motion, leg_scale = retarget(looped.motion, clip, str(request.body))
            error_cm = retarget_error_cm(clip, str(request.body))
        except ValueError as exc:
            raise PrecomputeError(f"body: retargeting onto {request.body}: {exc}") from None
        motion, seam["body_floor_shift_m"] = _stand_on_floor(motion, body_xml)
        error_cm.pop("leg_ratio", None)
        seam["retarget"] = _jsonable({
            "body": request.body,
            "leg_scale": float(leg_scale),
            "root_path": "scaled by leg_scale (body's hip-to-ankle over the clip's)",
            "position_error_cm": {k: round(float(v), 3) for k, v in error_cm.items()},
            "position_error": "RMS over the clip's frames, per joint kind, to the clip's joints "
                              "scaled by leg_scale about the root (simulation.mocap."
                              "retarget_error_cm); *_from_shoulder: the arm chain alone",
        })
    manifest = {
        "kind": "mocap",
        "clip": str(clip.name),
        "clip_sha256": str(clip.sha256),
        "body": request.body,
        "loop": {"cycle_s": float(looped.cycle_s), "seam": seam},
    }
    id_inputs = {k: manifest[k] for k in ("kind", "clip_sha256", "body")}
    return Source(manifest=manifest, id_inputs=id_inputs, nominal=motion, body_xml=body_xml,
                  skeleton=clip.skeleton, skeleton_motion=looped.motion)


def _stand_on_floor(motion: Motion, body_xml: str) -> tuple[Motion, float]:
    """A clip drawn on a runner's body has that body's leg lengths, not the clip's: shift the root
    up or down so the lowest sole point over the loop touches the floor. Returns the motion and
    the shift (m, added to the root height)."""
    import mujoco

    from simulation.render import QposMap, lowest_sole_m

    model = mujoco.MjSpec.from_string(body_xml).compile()
    qpos = QposMap.build(model, motion.dof_names).qpos(model, motion)
    shift = -lowest_sole_m(model, qpos)
    root = motion.root_pos_m.copy()
    root[:, 2] += shift
    return replace(motion, root_pos_m=root), float(shift)


def _params_sha256(runner: str) -> str:
    """sha256 of the runner's tuned parameters file (what `simulate.load_params` reports)."""
    from simulation.simulate import params_path

    path = params_path(runner)
    if not path.is_file():
        raise PrecomputeError(f"runner: {path} is missing; tune the runner (`stridelab tune`)")
    return sha256_file(path)


def _simulation_rng(seed: int) -> np.random.Generator:
    # The simulation's own draws (if any) are the same for every level of a set: common random
    # numbers, so the only difference between levels is the noise amplitude.
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(0x51,))))


def _simulate(runner: str, request: SetRequest, seed: int, perturbation: Any) -> Any:
    from simulation.simulate import simulate

    return simulate(runner, duration_s=request.duration_s, rng=_simulation_rng(seed),
                    perturbation=perturbation)


def video_frames(trajectory: Any, request: SetRequest) -> Motion:
    """The first duration x fps video frames of a run (simulate() also records the frame at
    t = duration). A run that fell stops early: its last pose is held to the clip's end, the
    motion says it fell, and the manifest's level says so too."""
    motion = trajectory.video_motion(float(request.fps))
    n = request.n_frames
    if motion.n_frames >= n:
        return _take(motion, slice(0, n))
    if not motion.fell or motion.n_frames == 0:
        raise PrecomputeError(
            f"runner: the simulation gave {motion.n_frames} video frames, expected {n}")
    hold = np.r_[np.arange(motion.n_frames), np.full(n - motion.n_frames, motion.n_frames - 1)]
    return _take(motion, hold, times_s=np.arange(n) / float(request.fps) + motion.times_s[0],
                 meta={**motion.meta, "held_after_fall_frames": float(n - motion.n_frames)})


def _take(motion: Motion, idx: Any, **changes: Any) -> Motion:
    fields = {"times_s": motion.times_s[idx], "angles_rad": motion.angles_rad[idx],
              "root_pos_m": motion.root_pos_m[idx], "root_quat_wxyz": motion.root_quat_wxyz[idx],
              "cycle_u": motion.cycle_u[idx]}
    return replace(motion, **{**fields, **changes})


def _simulation_source(request: SetRequest) -> Source:
    runner = str(request.runner)
    trajectory = _simulate(runner, request, request.seed, None)
    if trajectory.fell:
        raise PrecomputeError(
            f"runner: the unperturbed {runner} run with seed {request.seed} falls at "
            f"t = {trajectory.fell_at_s:.2f} s ({trajectory.fall_reason}; negative times are the "
            f"warm-up), so it cannot be level 0; another --seed draws another initial state, "
            f"or check simulation/params/{runner}.toml")
    motion = video_frames(trajectory, request)
    manifest = {
        "kind": "simulation",
        "runner": runner,
        "params_sha256": _params_sha256(runner),
        "timestep_s": float(trajectory.timestep_s),
        "warmup_s": float(trajectory.warmup_s),
        "command_speed_m_s": float(trajectory.command_speed_m_s),
    }
    id_inputs = {"kind": "simulation", "runner": runner, "params_sha256": manifest["params_sha256"]}
    return Source(manifest=manifest, id_inputs=id_inputs, nominal=motion,
                  body_xml=_body_xml(runner), runner=runner, sim_seed=request.seed)


def resolve_source(request: SetRequest) -> Source:
    if request.mocap is not None:
        return _mocap_source(request)
    return _simulation_source(request)


def prepared_source(nominal: Motion, body_xml: str, *, name: str) -> Source:
    """A source from a motion and body made by the caller (tests, studies of new bodies): it is
    recorded as a clip named `name` whose sha256 is that of the motion's arrays and the body."""
    digest = hashlib.sha256()
    for array in (nominal.times_s, nominal.angles_rad, nominal.root_pos_m, nominal.root_quat_wxyz,
                  nominal.cycle_u):
        digest.update(np.ascontiguousarray(array, dtype=float).tobytes())
    digest.update(json.dumps(list(nominal.dof_names)).encode() + body_xml.encode())
    manifest = {"kind": "mocap", "clip": name, "clip_sha256": digest.hexdigest(), "body": "clip",
                "loop": {"cycle_s": 1.0, "seam": {"prepared": True}}}
    id_inputs = {k: manifest[k] for k in ("kind", "clip_sha256", "body")}
    return Source(manifest=manifest, id_inputs=id_inputs, nominal=nominal, body_xml=body_xml)


# ----------------------------------------------------------------------------------------------
# Limits


def read_limit(runner: str, noise: str, injection: str, path: Path | None = None
               ) -> dict[str, Any]:
    """The measured stability limit of a runner, noise type and injection from limits.toml
    (schema in `simulation.stability`); PrecomputeError saying what to run when it is absent."""
    from simulation.stability import lookup, read_limits

    path = LIMITS_TOML if path is None else path
    if not path.is_file():
        raise PrecomputeError(
            f"limit: 'auto' needs {path}, written by the stability search (`stridelab stability`, "
            "`make validate`); it does not exist yet: run it or give --limit RAD")
    entry = lookup(read_limits(path), runner, noise, injection)
    if entry is None:
        raise PrecomputeError(
            f"limit: {path} has no [{runner}.{noise}.{injection}] entry; run `stridelab "
            f"stability --runner {runner} --noise {noise} --injection {injection}` or give "
            "--limit RAD")
    return entry


# ----------------------------------------------------------------------------------------------
# Noise


@dataclass(frozen=True)
class NoiseSetup:
    """What a task needs to rebuild the set's unit signals (the signals themselves are closures)."""

    spec: Any  # simulation.noise.NoiseSpec, a frozen dataclass
    knot_phases: dict[str, tuple[float, float]] | None
    scale: dict[str, float]
    duration_s: float

    def signals(self) -> dict[str, Any]:
        from simulation.noise import unit_signals

        return unit_signals(self.spec, duration_s=self.duration_s, knot_phases=self.knot_phases)


def noise_spec(request: SetRequest) -> Any:
    """The set's NoiseSpec: its type and seed on the default arm DOFs (the paper's)."""
    from simulation.noise import NoiseSpec
    from simulation.scaling import DEFAULT_NOISE_DOFS

    try:
        return NoiseSpec(type=request.noise, dofs=DEFAULT_NOISE_DOFS, seed=request.seed)
    except ValueError as exc:
        raise PrecomputeError(f"noise: {exc}") from None


def noise_setup(request: SetRequest, nominal: Motion) -> tuple[NoiseSetup, Any]:
    """The noise of the set from its unperturbed motion: scale table and in-phase knot phases."""
    from simulation.noise import IN_PHASE_TYPES, knot_phases_from_nominal
    from simulation.scaling import scale_table

    spec = noise_spec(request)
    try:
        table = scale_table(nominal, spec.dofs)
        phases = None
        if spec.type in IN_PHASE_TYPES:
            phases = {d: knot_phases_from_nominal(nominal.cycle_u, nominal.dof(d))
                      for d in spec.dofs}
    except ValueError as exc:
        raise PrecomputeError(f"noise: {exc}") from None
    return NoiseSetup(spec=spec, knot_phases=phases, scale=dict(table.scale),
                      duration_s=request.duration_s), table


class NoisePerturbation:
    """The Perturbation simulate() calls: zero during the warm-up, then the set's noise from the
    first recorded frame, in rad (sensor) or N m (torque) per unit of `amplitude`."""

    def __init__(self, setup: NoiseSetup, injection: str, amplitude: float) -> None:
        self.injection = injection
        self.dofs = tuple(setup.spec.dofs)
        self._signals = setup.signals()
        self._factor = np.array([amplitude * setup.scale[d] for d in self.dofs])

    def __call__(self, t_s: float, cycle_u: float) -> np.ndarray:
        if t_s < 0:
            return np.zeros(len(self.dofs))
        values = [signal(t_s if signal.domain == "time_s" else max(cycle_u, 0.0))
                  for signal in (self._signals[d] for d in self.dofs)]
        return self._factor * np.asarray(values, dtype=float)


def kinematic_motion(nominal: Motion, setup: NoiseSetup, amplitude_rad_p2p: float) -> Motion:
    """The nominal motion with the set's noise added to its joint angles (injection kinematic)."""
    from simulation.mocap import apply_kinematic_noise

    if amplitude_rad_p2p == 0.0:
        return nominal
    return apply_kinematic_noise(nominal, setup.signals(), amplitude_rad_p2p, setup.scale)


# ----------------------------------------------------------------------------------------------
# Level tasks (run in worker processes)


@dataclass(frozen=True)
class LevelTask:
    level: int
    amplitude: float
    request: SetRequest
    nominal: Motion
    body_xml: str
    noise: NoiseSetup
    render_raw: dict[str, Any]
    folder: str | None  # where to write; None: return the files' bytes (a remote Dask worker)
    runner: str | None = None
    sim_seed: int = 0
    progress_queue: str | None = None  # a Dask worker reports to this distributed.Queue


@dataclass
class LevelResult:
    level: int
    files: dict[str, str]  # role (video, poster, trajectory) -> file name
    penetration: bool
    penetration_depth_m: dict[str, float]
    foot_skate_cm: float
    fell: bool
    timings_s: dict[str, float]
    payload: dict[str, bytes] = field(default_factory=dict)


_PROGRESS_QUEUE: Any = None


def _init_worker(queue: Any, several: bool) -> None:
    """Pool initializer: the progress queue, and the software rasteriser held to one thread when
    several workers render at once (llvmpipe otherwise starts a thread per core in each)."""
    global _PROGRESS_QUEUE
    _PROGRESS_QUEUE = queue
    os.environ.setdefault("MUJOCO_GL", "egl")
    if several:
        os.environ["LP_NUM_THREADS"] = "1"


def _reporter(task: LevelTask) -> Callable[[str, float, float], None]:
    """Where a level task sends (stage, done, total): the pool's queue, or on Dask a
    distributed.Queue through the scheduler. Progress is best effort: a lost report never fails
    a level."""
    queue = _PROGRESS_QUEUE
    if task.progress_queue is not None:
        try:
            from distributed import Queue

            queue = Queue(task.progress_queue)
        except (ImportError, ValueError, OSError):
            queue = None

    def report(stage: str, done: float, total: float) -> None:
        if queue is None:
            return
        item = (task.level, stage, float(done), float(total))
        if task.progress_queue is None:
            queue.put(item)
            return
        with contextlib.suppress(Exception):  # see above
            queue.put(list(item), timeout=5)

    return report


def level_motion(task: LevelTask) -> Motion:
    """The motion of one level at video rate: exactly duration x fps frames."""
    request = task.request
    if task.level == 0 or request.injection == "kinematic":
        return kinematic_motion(task.nominal, task.noise, task.amplitude)
    perturbation = NoisePerturbation(task.noise, str(request.injection), task.amplitude)
    trajectory = _simulate(str(task.runner), request, task.sim_seed, perturbation)
    return video_frames(trajectory, request)


def level_names(level: int) -> dict[str, str]:
    return {"video": f"level-{level:02d}.mp4", "poster": f"level-{level:02d}.jpg",
            "trajectory": f"level-{level:02d}.npz"}


def run_level(task: LevelTask) -> LevelResult:
    """Motion, trajectory file, rendered and encoded video, poster and checks of one level."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    from simulation.encode import VideoWriter, write_poster
    from simulation.render import MotionRenderer, RenderSettings, build_scene

    request = task.request
    timings: dict[str, float] = {}
    scratch = None
    if task.folder is None:
        scratch = tempfile.mkdtemp(prefix="stridelab-level-")
    folder = Path(task.folder or scratch)
    names = level_names(task.level)
    try:
        start = time.perf_counter()
        report = _reporter(task)
        report("motion", 0, 1)
        motion = level_motion(task)
        motion.save_npz(folder / names["trajectory"])
        timings["motion"] = time.perf_counter() - start
        report("motion", 1, 1)

        settings = RenderSettings(raw=task.render_raw, view=task.render_raw["camera"]["view"])
        x = motion.root_pos_m[:, 0]
        model = build_scene(mujoco.MjSpec.from_string(task.body_xml), settings,
                            width=request.width, height=request.height,
                            x_range_m=(float(x.min()), float(x.max())))
        poster_at = min(int(settings.raw["poster"]["fraction"] * motion.n_frames),
                        motion.n_frames - 1)
        render_s = encode_s = 0.0
        n = motion.n_frames
        size = {"width": request.width, "height": request.height}
        with MotionRenderer(model, settings, **size) as drawer, \
                VideoWriter(folder / names["video"], fps=request.fps, settings=settings.encode,
                            **size) as writer:
            checks = drawer.new_checks()
            frames = drawer.frames(motion, float(request.fps), checks)
            for i in range(n):
                t0 = time.perf_counter()
                frame = next(frames)
                t1 = time.perf_counter()
                writer.write(frame)
                encode_s += time.perf_counter() - t1
                render_s += t1 - t0
                if i == poster_at:
                    write_poster(folder / names["poster"], frame,
                                 int(settings.raw["poster"]["quality"]))
                if i % 10 == 9 or i == n - 1:
                    report("rendering", i + 1, n)
                    report("encoding", writer.frames_written, n)
            t1 = time.perf_counter()
        encode_s += time.perf_counter() - t1  # the flush and the faststart rewrite
        timings["rendering"] = render_s
        timings["encoding"] = encode_s
        payload = {}
        if scratch is not None:
            payload = {name: (folder / name).read_bytes() for name in names.values()}
        return LevelResult(level=task.level, files=names, penetration=checks.penetration,
                           penetration_depth_m=dict(sorted(checks.depth_by_pair_m.items())),
                           foot_skate_cm=checks.foot_skate_cm(), fell=bool(motion.fell),
                           timings_s=timings, payload=payload)
    finally:
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)


# ----------------------------------------------------------------------------------------------
# Running the tasks


def _run_here(tasks: list[LevelTask], progress: Progress | None) -> list[LevelResult]:
    """One worker: the tasks run in this process, one after the other (no start-up cost)."""
    import queue as queue_module

    global _PROGRESS_QUEUE
    tracker = _Tracker(len(tasks), progress)
    events: queue_module.SimpleQueue[Any] = queue_module.SimpleQueue()
    previous, _PROGRESS_QUEUE = _PROGRESS_QUEUE, _DrainingQueue(events, tracker)
    try:
        results = []
        for task in tasks:
            results.append(run_level(task))
            tracker.finished(task.level)
        return results
    finally:
        _PROGRESS_QUEUE = previous


class _DrainingQueue:
    """A stand-in for the pool's queue when the tasks run here: every event goes straight on."""

    def __init__(self, events: Any, tracker: _Tracker) -> None:
        self._events = events
        self._tracker = tracker

    def put(self, item: tuple[int, str, float, float]) -> None:
        self._events.put(item)
        self._tracker.drain(self._events)


def _run_pool(tasks: list[LevelTask], workers: int, progress: Progress | None) -> list[LevelResult]:
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    if workers == 1:
        return _run_here(tasks, progress)

    os.environ.setdefault("MUJOCO_GL", "egl")
    context = mp.get_context("spawn")  # EGL contexts do not survive fork
    queue = context.Queue()
    tracker = _Tracker(len(tasks), progress)
    results: list[LevelResult] = []
    with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_init_worker,
                             initargs=(queue, workers > 1)) as pool:
        pending = {pool.submit(run_level, task) for task in tasks}
        try:
            while pending:
                done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                tracker.drain(queue)
                for future in done:
                    try:
                        result = future.result()
                    except BrokenProcessPool:
                        raise PrecomputeError(
                            "workers: a worker process died (out of memory, or the main module "
                            "lacks an `if __name__ == '__main__':` guard under spawn)") from None
                    results.append(result)
                    tracker.finished(result.level)
        except BaseException:
            # Interrupted or cancelled: stop the levels in flight too, not just the queued ones
            # (a level takes minutes at full size). The executor has no public way to do that
            # before Python 3.14's terminate_workers().
            running = list((getattr(pool, "_processes", None) or {}).values())
            pool.shutdown(wait=False, cancel_futures=True)
            for process in running:
                process.terminate()
            raise
        tracker.drain(queue)
    queue.close()
    return results


def _run_dask(tasks: list[LevelTask], address: str, progress: Progress | None
              ) -> list[LevelResult]:
    try:
        from distributed import Client, as_completed
    except ImportError as exc:
        raise PrecomputeError(f"dask: distributed is not installed ({exc})") from None
    tracker = _Tracker(len(tasks), progress)
    try:
        client = Client(address, timeout="20s") if isinstance(address, str) else address
    except (OSError, TimeoutError, ValueError) as exc:
        raise PrecomputeError(f"dask: cannot reach the scheduler at {address!r} ({exc})") from None
    own = isinstance(address, str)
    from distributed import Queue

    name = f"stridelab-progress-{os.getpid()}-{time.monotonic_ns()}"
    queue = Queue(name, client=client)
    try:
        remote = [replace(task, folder=None, progress_queue=name) for task in tasks]
        futures = [client.submit(run_level, task, pure=False) for task in remote]
        results = []
        finished = as_completed(futures)
        while len(results) < len(futures):
            for future in finished.next_batch(block=False):
                result = future.result()
                results.append(result)
                tracker.finished(result.level)
            for level, stage, done, total in queue.get(batch=True):
                tracker.record(int(level), str(stage), float(done), float(total))
            if len(results) < len(futures):
                time.sleep(0.2)
        return results
    finally:
        if own:
            client.close()


class _Tracker:
    """Sums the workers' per-level progress into one figure per stage for the progress callback."""

    def __init__(self, n_levels: int, progress: Progress | None) -> None:
        self.n = n_levels
        self.progress = progress
        self.state: dict[str, dict[int, float]] = {s: {} for s in ("motion", "rendering",
                                                                   "encoding")}
        for stage in self.state:  # the stages' clocks start with the tasks, for honest ETAs
            self._emit(stage)

    def drain(self, queue: Any) -> None:
        import queue as queue_module

        while True:
            try:
                level, stage, done, total = queue.get_nowait()
            except queue_module.Empty:
                break
            self.record(level, stage, done, total)

    def record(self, level: int, stage: str, done: float, total: float) -> None:
        if self.state[stage].get(level) == 1.0:
            return  # a late report after the level finished
        self.state[stage][level] = done / total if total else 1.0
        self._emit(stage)

    def finished(self, level: int) -> None:
        for stage in self.state:
            self.state[stage][level] = 1.0
            self._emit(stage)

    def _emit(self, stage: str) -> None:
        if self.progress is not None:
            self.progress(stage, sum(self.state[stage].values()), float(self.n))


# ----------------------------------------------------------------------------------------------
# The set


def _jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value, default=lambda o: o.item() if hasattr(o, "item") else
                                 str(o)))


def level_checks(motions: list[Motion], dofs: tuple[str, ...]) -> list[dict[str, float]]:
    """Per level: RMS deviation of the noise DOFs from level 0 (rad, over frames and DOFs) and the
    mean horizontal speed of the root (m/s, first to last frame)."""
    base = motions[0]
    idx0 = [base.dof_names.index(d) for d in dofs]
    out = []
    for motion in motions:
        idx = [motion.dof_names.index(d) for d in dofs]
        diff = motion.angles_rad[:, idx] - base.angles_rad[:, idx0]
        span = float(motion.times_s[-1] - motion.times_s[0])
        travel = float(np.linalg.norm(motion.root_pos_m[-1, :2] - motion.root_pos_m[0, :2]))
        out.append({"rms_arm_deviation_rad": float(np.sqrt(np.mean(diff ** 2))),
                    "speed_m_s": travel / span if span > 0 else 0.0})
    return out


def noise_manifest(request: SetRequest, noise: NoiseSetup, units_per_rad: float | None = None
                   ) -> dict[str, Any]:
    """The manifest's `noise` section: the spec's own, the injection, and for torque the units."""
    section = {**noise.spec.to_manifest(), "injection": request.injection}
    if request.injection == "torque":
        parameters = dict(section["parameters"])
        parameters["torque_units"] = "N m peak-to-peak = amplitude_rad_p2p x gain"
        if units_per_rad is not None:
            parameters["gain_nm_per_rad"] = units_per_rad
        section["parameters"] = parameters
    return section


def source_id_inputs(request: SetRequest) -> dict[str, Any]:
    """What identifies the source without loading or simulating it: the clip file's sha256 and
    the body it is drawn on, or the runner and the sha256 of its parameters file."""
    if request.mocap is not None:
        return {"kind": "mocap", "clip_sha256": sha256_file(Path(request.mocap)),
                "body": request.body}
    return {"kind": "simulation", "runner": request.runner,
            "params_sha256": _params_sha256(str(request.runner))}


def maximum_inputs(request: SetRequest) -> dict[str, Any]:
    """What determines the maximum: the given value, or for `auto` the measured limits entry
    (the maximum follows from it and the set's seed and levels, which are inputs too)."""
    if request.limit == "auto":
        return {"auto": read_limit(str(request.runner), request.noise, str(request.injection))}
    if request.limit == "kinematic":
        # The maximum follows from the clip, the noise draws and the criterion's code (all
        # inputs of the id already); the rule is named so it is never mistaken for another.
        from simulation.mocap import HAND_RADIUS_M, TORSO_RADIUS_M

        return {"rule": "kinematic", "criteria": ["joint range", "hand in torso"],
                "torso_radius_m": TORSO_RADIUS_M, "hand_radius_m": HAND_RADIUS_M}
    if request.limit in (None, "paper-ratio"):
        return {"pct_of_reference_p2p": DEFAULT_CLIP_MAXIMUM_PCT}
    return {"rad_p2p": float(request.limit)}


def set_inputs(request: SetRequest, source_inputs: dict[str, Any], noise_spec: Any,
               maximum: dict[str, Any], render_manifest: dict[str, Any]) -> dict[str, Any]:
    """Every input of the set id (never the number of workers, Dask or quiet). Nothing here
    needs the motion, so a complete set is found before any simulation or limit search."""
    return {
        "schema": SCHEMA,
        "source": source_inputs,
        "noise": {**noise_spec.to_manifest(), "injection": request.injection},
        "levels": request.levels,
        "maximum": _jsonable(maximum),
        "video": {"fps": request.fps, "duration_s": float(request.duration_s),
                  "width": request.width, "height": request.height},
        "render": render_manifest,
        "code_sha256": code_sha256(),
        "versions": library_versions(),
    }


def kinematic_maximum(source: Source, noise: NoiseSetup) -> dict[str, Any]:
    """The clip's maximum by the kinematic criterion (`simulation.mocap.kinematic_limit`) on the
    set's own noise draws: rad_p2p, criterion, where and how."""
    from simulation.mocap import kinematic_limit

    if source.skeleton is None or source.skeleton_motion is None:
        raise PrecomputeError(
            "limit: 'kinematic' needs a clip's skeleton; this source has none, give "
            "--limit RAD or paper-ratio")
    found = kinematic_limit(source.skeleton, source.skeleton_motion, noise.signals(), noise.scale)
    if not found["rad_p2p"] > 0:
        raise PrecomputeError(
            f"limit: the kinematic criterion allows no noise on this clip ({found['criterion']}, "
            f"{found['where']}); give --limit RAD")
    return found


def _maximum(request: SetRequest, table: Any, progress: Progress | None,
             kinematic: Callable[[], dict[str, Any]] | None = None
             ) -> tuple[dict[str, Any], dict[str, Any] | None, float, float]:
    """The set's maximum (rad p2p on the reference DOF; rad-equivalent for torque), its stability
    section, the seconds the limit search took, and the perturbation's units per rad (the
    reference servo's gain k in N m / rad for torque injection, else 1). `kinematic` finds a
    clip's maximum by the kinematic criterion (`kinematic_maximum`), for `--limit kinematic`."""
    from simulation.amplitude import pct_of_nominal

    ref_p2p = float(table.reference_p2p_rad)
    units_per_rad = 1.0
    if request.injection == "torque":
        from simulation.stability import reference_gain_nm_per_rad

        units_per_rad = reference_gain_nm_per_rad(table.reference_dof)
    if request.limit == "kinematic":
        if kinematic is None:
            raise PrecomputeError("limit: 'kinematic' needs the clip (its skeleton and motion)")
        start = time.perf_counter()
        if progress:
            progress("limit search", 0, 1)
        found = kinematic()
        if progress:
            progress("limit search", 1, 1)
        rad = float(found["rad_p2p"])
        detail = str(found["how"]).removeprefix("kinematic: ")
        how = (f"rule kinematic (--limit kinematic): {detail}; on the clip's own skeleton, the "
               f"set's noise draws and duration")
        maximum = {"rad_p2p": rad, "pct_p2p": float(pct_of_nominal(rad, ref_p2p)), "how": how}
        return maximum, None, time.perf_counter() - start, units_per_rad
    if request.limit != "auto":
        if request.limit in (None, "paper-ratio"):
            rad = DEFAULT_CLIP_MAXIMUM_PCT / 100.0 * ref_p2p
            how = (f"rule paper-ratio (--limit paper-ratio): {DEFAULT_CLIP_MAXIMUM_PCT:.1f} % of "
                   f"the reference DOF's nominal range, the paper's male stability limit as a "
                   f"share of its range ({PAPER_LIMIT_RAD} of {PAPER_NOMINAL_RAD} rad p2p)")
        else:
            rad, how = float(request.limit), "given (--limit RAD)"
        stability = None
        if request.runner is not None:
            stability = {"method": "not searched: the maximum was given (--limit)",
                         "seeds": [request.seed]}
        maximum = {"rad_p2p": rad, "pct_p2p": float(pct_of_nominal(rad, ref_p2p)), "how": how}
        return maximum, stability, 0.0, units_per_rad

    from simulation.set_maximum import set_maximum_for

    runner, noise, injection = str(request.runner), request.noise, str(request.injection)
    entry = read_limit(runner, noise, injection)
    start = time.perf_counter()
    if progress:
        progress("limit search", 0, 1)
    # The limit holds for the search's seeds together; this set's own seed may still fall at
    # some level, and set_maximum steps the maximum down until every level survives.
    found = set_maximum_for(runner, noise, injection, request.seed, n_levels=request.levels,
                            path=LIMITS_TOML)
    if progress:
        progress("limit search", 1, 1)
    rad = float(found.value) / float(found.gain_nm_per_rad)
    limit_rad = entry.get("limit_rad_p2p", entry.get("limit_rad_equivalent_p2p"))
    stability: dict[str, Any] = {
        "limit_rad_p2p": None if limit_rad is None else float(limit_rad),
        "limit_pct_p2p": None if entry.get("limit_pct_p2p") is None
        else float(entry["limit_pct_p2p"]),
        "limit_above_grid": bool(entry.get("limit_above_grid", False)),
        "horizon_s": float(entry.get("horizon_s", 10.0)),
        "seeds": [int(s) for s in entry.get("seeds", [])],
        "criterion": str(entry.get("criterion", "")),
        "method": str(entry.get("method", "")),
    }
    gain = float(found.gain_nm_per_rad)
    amps, survivors = entry.get("curve_amplitude"), entry.get("curve_survivors")
    if amps is not None and survivors is not None:
        # Torque entries count in N m; the manifest keeps the rad-equivalent (tau / k), the
        # unit of the set's maximum and levels.
        stability["curve_amplitudes_rad"] = [float(a) / gain for a in amps]
        stability["curve_survivors"] = [int(n) for n in survivors]
    if entry.get("criterion_fraction") is not None:
        stability["criterion_fraction"] = float(entry["criterion_fraction"])
    bound = entry.get("kinematic_bound_rad_p2p")
    if bound is None and entry.get("kinematic_bound_nm_p2p") is not None:
        bound = float(entry["kinematic_bound_nm_p2p"]) / float(found.gain_nm_per_rad)
    if bound is not None:
        stability["kinematic_bound_rad_p2p"] = float(bound)
    maximum = {"rad_p2p": rad, "pct_p2p": float(pct_of_nominal(rad, ref_p2p)), "how": found.how}
    return maximum, stability, time.perf_counter() - start, float(found.gain_nm_per_rad)


def _check_out_dir(out: Path) -> None:
    """Fail before any work when `out` cannot be made or written (nothing is created here)."""
    probe = out
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise PrecomputeError(f"out: {probe} is not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise PrecomputeError(f"out: cannot write to {probe} (permission denied)")


def build_set(request: SetRequest, out: Path, *, workers: int | None = None,
              dask: Any = None, progress: Progress | None = None,
              source: Source | None = None) -> Path:
    """Build (or reuse) the set of `request` under `out`; returns `out/<set_id>`.

    `workers`: local processes (default: the number of cores); `dask`: a scheduler address or a
    `distributed.Client`. `source` replaces the request's clip or runner (tests, new bodies)."""
    from simulation.render import load_render_settings

    request = request.validated() if source is None else _validated_prepared(request)
    out = Path(out)
    _check_out_dir(out)
    timings: dict[str, float] = {}
    wall = time.perf_counter()
    settings = load_render_settings(view=request.view)
    render_manifest = settings.to_manifest()

    inputs = set_inputs(request, source.id_inputs if source else source_id_inputs(request),
                        noise_spec(request), maximum_inputs(request), render_manifest)
    set_id = set_id_of(inputs)
    final = out / set_id
    if _complete(final):
        return final
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise PrecomputeError(f"out: cannot write to {out} ({exc.strerror or exc})") from None
    with _SetLock(out / f".{set_id}.lock"):
        # Whoever held the lock before us may have just finished this very set.
        if _complete(final):
            return final
        # Holding the lock, no one else is building this set: temporary folders of it are
        # leftovers of a run that was killed outright.
        for stale in out.glob(f".{set_id}-*"):
            shutil.rmtree(stale, ignore_errors=True)
        return _build_new(request, out, set_id, inputs, settings, render_manifest, timings,
                          wall, workers=workers, dask=dask, progress=progress, source=source)


def _complete(folder: Path) -> bool:
    if not folder.is_dir():
        return False
    try:
        verify_set(folder)
        return True
    except ManifestError:
        return False  # damaged or stale: rebuilt and swapped in whole


class _SetLock:
    """An exclusive lock file per set id: two processes asked for the same set build it once.
    The holder removes the file on release; a waiter that then wakes on the removed file tries
    again on the path's current file, so the lock stays exclusive and leaves nothing behind."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._handle: Any = None

    def __enter__(self) -> _SetLock:
        import fcntl

        while True:
            handle = self.path.open("a")
            fcntl.flock(handle, fcntl.LOCK_EX)
            try:
                if os.stat(self.path).st_ino == os.fstat(handle.fileno()).st_ino:
                    self._handle = handle
                    return self
            except FileNotFoundError:
                pass
            handle.close()

    def __exit__(self, *exc: object) -> None:
        import fcntl

        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        fcntl.flock(self._handle, fcntl.LOCK_UN)
        self._handle.close()


def _build_new(request: SetRequest, out: Path, set_id: str, inputs: dict[str, Any],
               settings: Any, render_manifest: dict[str, Any], timings: dict[str, float],
               wall: float, *, workers: int | None, dask: Any, progress: Progress | None,
               source: Source | None) -> Path:
    """The set built in a temporary folder and renamed to `out/<set_id>` when complete."""
    from simulation.amplitude import fraction_of_maximum, level_amplitude_rad, pct_of_nominal

    final = out / set_id
    start = time.perf_counter()
    if progress:
        progress("motion", 0, request.levels)
    src = source or resolve_source(request)
    if src.nominal.n_frames != request.n_frames:
        raise PrecomputeError(
            f"source: its motion has {src.nominal.n_frames} frames, expected {request.n_frames}")
    noise, table = noise_setup(request, src.nominal)
    timings["source"] = time.perf_counter() - start
    maximum, stability, timings["limit search"], units_per_rad = _maximum(
        request, table, progress, kinematic=lambda: kinematic_maximum(src, noise))
    try:
        work = Path(tempfile.mkdtemp(prefix=f".{set_id}-", dir=out))
    except OSError as exc:
        raise PrecomputeError(f"out: cannot write to {out} ({exc.strerror or exc})") from None
    work.chmod(0o755)  # mkdtemp makes it private; the web server may run as another user
    try:
        amplitudes = [level_amplitude_rad(k, request.levels, maximum["rad_p2p"])
                      for k in range(request.levels)]
        # Torque noise is applied in N m: the rad(-equivalent) amplitude times the servo gain.
        tasks = [LevelTask(level=k, amplitude=float(a) * units_per_rad, request=request,
                           nominal=src.nominal,
                           body_xml=src.body_xml, noise=noise, render_raw=render_manifest,
                           folder=str(work), runner=src.runner, sim_seed=src.sim_seed)
                 for k, a in enumerate(amplitudes)]
        start = time.perf_counter()
        if dask is not None:
            results = _run_dask(tasks, dask, progress)
        else:
            n_workers = max(1, min(workers or os.cpu_count() or 1, len(tasks)))
            results = _run_pool(tasks, n_workers, progress)
        timings["levels_wall"] = time.perf_counter() - start
        results.sort(key=lambda r: r.level)
        for result in results:
            for name, data in result.payload.items():
                (work / name).write_bytes(data)
        # CPU-side seconds inside the level tasks, summed over the workers (levels_wall is the
        # wall time of them all together).
        for stage in ("motion", "rendering", "encoding"):
            timings[f"{stage}_summed_over_workers"] = sum(r.timings_s.get(stage, 0.0)
                                                          for r in results)

        motions = [Motion.load_npz(work / r.files["trajectory"]) for r in results]
        checks = level_checks(motions, tuple(noise.spec.dofs))
        start = time.perf_counter()
        figures = _figures(work, motions, noise, table, amplitudes)
        figures.append(_checks_detail(work, results, checks))
        timings["figures"] = time.perf_counter() - start
        ref = float(table.reference_p2p_rad)
        levels = []
        for k, result in enumerate(results):
            files = result.files
            levels.append(Level(
                level=k, amplitude_rad_p2p=float(amplitudes[k]),
                amplitude_pct_p2p=float(pct_of_nominal(amplitudes[k], ref)),
                fraction_of_maximum=float(fraction_of_maximum(k, request.levels)),
                fell=result.fell,
                checks=LevelChecks(**checks[k], foot_skate_cm=result.foot_skate_cm,
                                   penetration=result.penetration),
                video=files["video"], video_sha256=sha256_file(work / files["video"]),
                poster=files["poster"], poster_sha256=sha256_file(work / files["poster"]),
                trajectory=files["trajectory"],
                trajectory_sha256=sha256_file(work / files["trajectory"]),
            ))
        timings["total"] = time.perf_counter() - wall
        manifest = Manifest(
            set_id=set_id,
            title=request.title or _title(request, src),
            created_at=datetime.now(UTC).isoformat(timespec="seconds"),
            source=src.manifest,
            noise=noise_manifest(request, noise, units_per_rad),
            scaling=table.to_manifest(),
            stability=stability,
            maximum=maximum,
            levels=levels,
            video={"fps": request.fps, "duration_s": float(request.duration_s),
                   "width": request.width, "height": request.height, "codec": "h264",
                   "crf": int(settings.encode["crf"]), "render": render_manifest},
            figures=figures,
            versions=inputs["versions"],
            code_sha256=inputs["code_sha256"],
            timings_s={k: round(v, 3) for k, v in timings.items()},
        )
        write_manifest(work, manifest)
        verify_set_at(work, set_id)
        _swap_in(work, final)
        return final
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise


def _validated_prepared(request: SetRequest) -> SetRequest:
    """A prepared source stands in for the clip: validate the rest as for a clip. It has no clip
    skeleton for the kinematic criterion, so without a limit it takes the paper's ratio."""
    marker = Path(__file__)
    limit = "paper-ratio" if request.limit is None else request.limit
    checked = replace(request, mocap=marker, runner=None, limit=limit).validated()
    return replace(checked, mocap=None)


def verify_set_at(work: Path, set_id: str) -> None:
    """verify_set on a folder whose name is not yet the set id."""
    probe = work.parent / f".verify-{set_id}-{os.getpid()}"
    probe.mkdir()
    try:
        link = probe / set_id
        link.symlink_to(work.resolve(), target_is_directory=True)
        verify_set(link)
    finally:
        shutil.rmtree(probe, ignore_errors=True)


def _swap_in(work: Path, final: Path) -> None:
    """Rename the finished folder into place; a damaged old copy is moved aside first."""
    if final.exists():
        stale = final.with_name(f".stale-{final.name}-{os.getpid()}")
        final.rename(stale)
        work.rename(final)
        shutil.rmtree(stale, ignore_errors=True)
    else:
        try:
            work.rename(final)
        except OSError:
            # Another process finished the same set first: theirs is equally valid.
            if not final.is_dir():
                raise
            shutil.rmtree(work, ignore_errors=True)


def _title(request: SetRequest, source: Source) -> str:
    what = (f"runner {request.runner}" if request.runner else
            f"clip {source.manifest.get('clip')} on body {request.body}")
    return (f"{what}, {request.noise} ({request.injection}), seed {request.seed}, "
            f"{request.levels} levels")


def _checks_detail(work: Path, results: list[LevelResult], checks: list[dict[str, float]]
                   ) -> FileEntry:
    """figures/checks.json: per level, what the manifest's checks summarise, plus the deepest
    penetration (cm) of every pair of bodies (or body and floor) beyond the tolerance."""
    from simulation.render import PENETRATION_TOLERANCE_M

    detail = {
        "penetration_tolerance_cm": 100 * PENETRATION_TOLERANCE_M,
        "levels": [
            {"level": r.level, **checks[i], "foot_skate_cm": r.foot_skate_cm,
             "fell": r.fell, "penetration": r.penetration,
             "penetration_depth_cm": {k: round(100 * v, 2)
                                      for k, v in r.penetration_depth_m.items()}}
            for i, r in enumerate(results)
        ],
    }
    path = work / "figures" / "checks.json"
    path.write_text(json.dumps(detail, indent=2, sort_keys=True) + "\n")
    return FileEntry(path="figures/checks.json", sha256=sha256_file(path))


def _figures(work: Path, motions: list[Motion], noise: NoiseSetup, table: Any,
             amplitudes: list[float]) -> list[FileEntry]:
    """figures/arm_dofs.png: every noise DOF over time for level 0, the middle and the top level,
    so a researcher sees what the noise does to the movement."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = work / "figures"
    folder.mkdir()
    dofs = tuple(noise.spec.dofs)
    picks = sorted({0, len(motions) // 2, len(motions) - 1})
    cols = 4
    rows = math.ceil(len(dofs) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.4 * rows), sharex=True,
                             squeeze=False)
    for ax, dof in zip(axes.flat, dofs, strict=False):
        for k in picks:
            m = motions[k]
            ax.plot(m.times_s, m.dof(dof), lw=0.9,
                    label=f"level {k} ({amplitudes[k]:.3f} rad p2p)")
        ax.set_title(f"{dof} (scale {table.scale[dof]:.2f})", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes.flat[len(dofs):]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=6)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)", fontsize=7)
    for ax in axes[:, 0]:
        ax.set_ylabel("angle (rad)", fontsize=7)
    fig.tight_layout()
    path = folder / "arm_dofs.png"
    fig.savefig(path, dpi=90, metadata={"Software": None})
    plt.close(fig)
    return [FileEntry(path="figures/arm_dofs.png", sha256=sha256_file(path))]


# ----------------------------------------------------------------------------------------------
# A small real set for other suites (the browser test plays one of its videos)


def build_test_set(out_dir: Path) -> Path:
    """A 3-level, 1 s, 160x120, 30 fps set of clip 09_01 from ../shared (kinematic in-phase sine
    noise, seed 1), built in `out_dir`; returns the set folder."""
    clip = SHARED_MOCAP / "09_01.bvh"
    if not clip.is_file():
        raise PrecomputeError(f"mocap: the test clip {clip} is not there")
    request = SetRequest(mocap=clip, noise="in_phase_sine", seed=1, levels=3, duration_s=1.0,
                         fps=30, width=160, height=120, limit=0.5)
    return build_set(request, Path(out_dir), workers=1)
