"""One task per level: the level's motion (noise added to a clip's angles, or a simulated run with
noisy servos), its trajectory file, rendered frames, H.264 video, poster and geometric checks; and
the progress the workers report while the executor runs the tasks."""

from __future__ import annotations

import contextlib
import os
import queue as queue_module
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from simulation.core.executor import SPAWN, Executor, default_workers
from simulation.core.motion import Motion
from simulation.core.request import PrecomputeError, Progress, SetRequest
from simulation.noise.injection import NoisePerturbation, NoiseSetup, kinematic_motion
from simulation.pipeline.encode import VideoWriter, write_poster
from simulation.pipeline.render import MotionRenderer, RenderSettings, build_scene, fixed_camera
from simulation.pipeline.sources import simulate_runner, video_frames
from simulation.pipeline.styles import control_frame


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
    catch: bool = False  # the set's catch clip (`simulation.pipeline.catch`), not a level


@dataclass
class LevelResult:
    level: int
    files: dict[str, str]  # role (video, poster, trajectory) -> file name
    penetration: bool
    penetration_depth_m: dict[str, float]
    foot_skate_cm: float
    fell: bool
    timings_s: dict[str, float]
    foot_depth_p95_cm: float = 0.0
    payload: dict[str, bytes] = field(default_factory=dict)


_PROGRESS_QUEUE: Any = None
# x264 on one thread per level: its own threads (a thread per core and more) would take turns
# with the other workers' rendering, and one thread gives the same bytes whatever the number of
# workers. Encoding is under a tenth of a frame's cost, so a lone worker loses little.
ENCODER_THREADS = 1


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
    trajectory = simulate_runner(str(task.runner), request, task.sim_seed, perturbation)
    return video_frames(trajectory, request)


def level_names(level: int, catch: bool = False) -> dict[str, str]:
    stem = "catch" if catch else f"level-{level:02d}"
    return {"video": f"{stem}.mp4", "poster": f"{stem}.jpg", "trajectory": f"{stem}.npz"}


def run_level(task: LevelTask) -> LevelResult:
    """Motion, trajectory file, rendered and encoded video, poster and checks of one level."""
    os.environ.setdefault("MUJOCO_GL", "egl")


    request = task.request
    timings: dict[str, float] = {}
    scratch = None
    if task.folder is None:
        scratch = tempfile.mkdtemp(prefix="stridelab-level-")
    folder = Path(task.folder or scratch)
    names = level_names(task.level, task.catch)
    try:
        start = time.perf_counter()
        report = _reporter(task)
        report("motion", 0, 1)
        motion = level_motion(task)
        motion.save_npz(folder / names["trajectory"])
        timings["motion"] = time.perf_counter() - start
        report("motion", 1, 1)

        settings = RenderSettings(raw=task.render_raw, view=task.render_raw["camera"]["view"],
                                  style=task.render_raw["style"]["name"],
                                  control=task.render_raw.get("control"))
        x = motion.root_pos_m[:, 0]
        model = build_scene(mujoco.MjSpec.from_string(task.body_xml), settings,
                            width=request.width, height=request.height,
                            x_range_m=(float(x.min()), float(x.max())))
        poster_at = min(int(settings.raw["poster"]["fraction"] * motion.n_frames),
                        motion.n_frames - 1)
        render_s = encode_s = 0.0
        n = motion.n_frames
        size = {"width": request.width, "height": request.height}
        # The fixed camera stands where the set's unperturbed motion puts it, for every level.
        fixed = (fixed_camera(task.nominal.root_pos_m, settings, **size)
                 if settings.view == "fixed" else None)
        with MotionRenderer(model, settings, fixed=fixed, **size) as drawer, \
                VideoWriter(folder / names["video"], fps=request.fps, settings=settings.encode,
                            threads=ENCODER_THREADS, **size) as writer:
            checks = drawer.new_checks()
            frames = drawer.frames(motion, float(request.fps), checks,
                                   reverse=settings.control == "reversed")
            for i in range(n):
                t0 = time.perf_counter()
                frame = control_frame(next(frames), settings.control)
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
                           foot_depth_p95_cm=checks.foot_depth_p95_cm(),
                           timings_s=timings, payload=payload)
    finally:
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)


def run_levels(tasks: list[LevelTask], *, workers: int | None = None, dask: Any = None,
               progress: Progress | None = None) -> list[LevelResult]:
    """Every level task on the executor (this process, a spawn pool of `workers`, or Dask),
    with the workers' progress summed for `progress`; results in the order they finish."""
    tracker = _Tracker(len(tasks), progress)
    results: list[LevelResult] = []
    if dask is not None:
        with Executor(dask=dask, error=PrecomputeError) as executor:
            client = executor.client()
            from distributed import Queue  # optional: only a Dask run needs it

            name = f"stridelab-progress-{os.getpid()}-{time.monotonic_ns()}"
            queue = Queue(name, client=client)

            def poll_dask() -> None:
                for level, stage, done, total in queue.get(batch=True):
                    tracker.record(int(level), str(stage), float(done), float(total))

            remote = [replace(task, folder=None, progress_queue=name) for task in tasks]
            for result in executor.completed(run_level, remote, poll_dask):
                results.append(result)
                tracker.finished(result.level)
        return results
    n_workers = max(1, min(workers or default_workers(), len(tasks)))
    if n_workers == 1:
        return _run_here(tasks, tracker)
    queue = SPAWN.Queue()
    with Executor(workers=n_workers, error=PrecomputeError, initializer=_init_worker,
                  initargs=(queue, True)) as executor:
        for result in executor.completed(run_level, tasks, lambda: tracker.drain(queue)):
            results.append(result)
            tracker.finished(result.level)
    queue.close()
    return results


def _run_here(tasks: list[LevelTask], tracker: _Tracker) -> list[LevelResult]:
    """One worker: the tasks run in this process, one after the other (no start-up cost), their
    progress straight to the tracker."""
    global _PROGRESS_QUEUE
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


def phase_aligned(base: Motion, motion: Motion, dofs: tuple[str, ...]
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The noise DOFs of `motion` and of `base` at the same gait phase: each frame of `motion`
    against `base` interpolated at the frame's cycle coordinate (cycles and phase), so a run that
    drifts in gait phase is compared with the same moment of the stride, not the same clock time.
    Frames outside the base's cycle range are left out; where fewer than half the frames fall
    inside (or the base's cycle coordinate does not increase), frames are compared at the same
    index instead. Returns (motion's, base's) angles (F, D)."""
    idx0 = [base.dof_names.index(d) for d in dofs]
    idx = [motion.dof_names.index(d) for d in dofs]
    u0, u = np.asarray(base.cycle_u, dtype=float), np.asarray(motion.cycle_u, dtype=float)
    inside = (u >= u0[0]) & (u <= u0[-1])
    if inside.sum() * 2 < len(u) or np.any(np.diff(u0) <= 0):
        n = min(base.n_frames, motion.n_frames)
        return motion.angles_rad[:n][:, idx], base.angles_rad[:n][:, idx0]
    at = np.column_stack([np.interp(u[inside], u0, base.angles_rad[:, j]) for j in idx0])
    return motion.angles_rad[inside][:, idx], at


def level_checks(motions: list[Motion], dofs: tuple[str, ...]) -> list[dict[str, float]]:
    """Per level: RMS deviation of the noise DOFs from level 0 in gait-phase coordinates (rad,
    over frames and DOFs, `phase_aligned`) and the mean horizontal speed of the root (m/s, first
    to last frame)."""
    base = motions[0]
    out = []
    for motion in motions:
        angles, at = phase_aligned(base, motion, dofs)
        diff = angles - at
        span = float(motion.times_s[-1] - motion.times_s[0])
        travel = float(np.linalg.norm(motion.root_pos_m[-1, :2] - motion.root_pos_m[0, :2]))
        out.append({"rms_arm_deviation_rad": float(np.sqrt(np.mean(diff ** 2))),
                    "speed_m_s": travel / span if span > 0 else 0.0})
    return out
