"""Benchmark of the precompute on the default set, against the bare MuJoCo Renderer.

Builds the default set with its maximum given (the limit search, for a simulated runner with
`--limit auto`, is timed on its own), with a fresh output folder so nothing is reused, and prints
the wall time per stage. In the same run it measures the bare Renderer (set qpos, mj_forward,
update_scene, render; nothing else) on the same scene and size, with the same number of processes
rendering at once. It prints:

(a) pipeline rendered frames/s over the bare Renderer's frames/s (goal >= 0.9);
(b) total wall time over the render-bound floor, frames / bare frames/s (goal <= 1.25).

The whole measurement runs `--runs` times (default 2), each with the load average before it.

    MUJOCO_GL=egl .venv/bin/python bench/precompute.py              # the full default set
    MUJOCO_GL=egl .venv/bin/python bench/precompute.py --levels 3 --duration 4   # quicker
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from simulation.core.paths import mocap_dir

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("MUJOCO_GL", "egl")

DEFAULT_CLIP = mocap_dir() / "09_01.bvh"
_BARRIER = None


def _init(barrier, several: bool) -> None:  # noqa: ANN001 - a multiprocessing Barrier
    global _BARRIER
    _BARRIER = barrier
    if several:
        os.environ["LP_NUM_THREADS"] = "1"


def bare_render(task: tuple[str, dict, object, int, int, int]) -> tuple[int, float]:
    """Render `frames` frames of the motion with the bare Renderer after a warm-up; returns
    (frames, seconds). All processes start their timed frames together (a barrier)."""
    import mujoco

    from simulation.pipeline.render import RenderSettings, build_scene, follow_lookat_m

    body_xml, render_raw, motion, width, height, frames = task
    settings = RenderSettings(raw=render_raw, view=render_raw["camera"]["view"])
    x = motion.root_pos_m[:, 0]
    model = build_scene(mujoco.MjSpec.from_string(body_xml), settings, width=width,
                        height=height, x_range_m=(float(x.min()), float(x.max())))
    from simulation.pipeline.render import QposMap

    qpos = QposMap.build(model, motion.dof_names).qpos(model, motion)
    lookat = follow_lookat_m(motion.root_pos_m, 30.0, 1.0)
    data = mujoco.MjData(model)
    renderer = mujoco.Renderer(model, height=height, width=width)
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.azimuth = settings.azimuth_deg
    camera.elevation = float(settings.camera["elevation_deg"])
    camera.distance = float(settings.camera["distance_m"])
    model.vis.global_.fovy = float(settings.camera["fovy_deg"])
    options = mujoco.MjvOption()
    options.sitegroup[:] = 0  # as the pipeline draws it

    def frame(i: int) -> None:
        t = i % motion.n_frames
        data.qpos[:] = qpos[t]
        mujoco.mj_forward(model, data)
        camera.lookat[:] = (lookat[t, 0], lookat[t, 1], 0.9)
        renderer.update_scene(data, camera=camera, scene_option=options)
        renderer.render()

    for i in range(5):
        frame(i)
    if _BARRIER is not None:
        _BARRIER.wait()
    start = time.perf_counter()
    for i in range(frames):
        frame(i)
    elapsed = time.perf_counter() - start
    renderer.close()
    return frames, elapsed


def bare_rate(source, render_raw: dict, width: int, height: int, processes: int,
              frames: int) -> float:
    """Frames per second of `processes` bare Renderers running at once (their sum)."""
    from concurrent.futures import ProcessPoolExecutor

    context = mp.get_context("spawn")
    barrier = context.Barrier(processes)
    task = (source.body_xml, render_raw, source.nominal, width, height, frames)
    with ProcessPoolExecutor(processes, mp_context=context, initializer=_init,
                             initargs=(barrier, processes > 1)) as pool:
        results = list(pool.map(bare_render, [task] * processes))
    return sum(n / s for n, s in results)


def _measure(request, args: argparse.Namespace, width: int, height: int) -> None:  # noqa: ANN001
    """One measurement: the bare rate before, the build, the bare rate after; prints them."""
    from simulation.core.manifest import read_manifest
    from simulation.pipeline.build import build_set
    from simulation.pipeline.render import load_render_settings
    from simulation.pipeline.sources import resolve_source

    out = Path(tempfile.mkdtemp(prefix="stridelab-bench-"))
    try:
        source = resolve_source(request)
        render_raw = load_render_settings(view=request.view).to_manifest()
        processes = min(args.workers, request.levels)
        # The bare rate before and after the pipeline, averaged: on a shared machine the load
        # drifts, and bracketing the pipeline keeps the ratio honest.
        bare_before = bare_rate(source, render_raw, width, height, processes, args.bare_frames)
        start = time.perf_counter()
        folder = build_set(request, out, workers=args.workers)
        total = time.perf_counter() - start

        timings = read_manifest(folder).timings_s
        bare_after = bare_rate(source, render_raw, width, height, processes, args.bare_frames)
        bare = 0.5 * (bare_before + bare_after)
    finally:
        shutil.rmtree(out, ignore_errors=True)

    frames = request.levels * request.n_frames
    levels_wall = float(timings["levels_wall"])
    pipeline_fps = frames / levels_wall
    floor_s = frames / bare
    what = f"runner {request.runner}" if request.runner else f"clip {request.mocap.name}"
    print(f"## precompute: {what}, {request.noise}, {request.levels} levels x "
          f"{request.duration_s:g} s x {request.fps} fps at {width}x{height}, "
          f"{processes} process(es), shadow map {render_raw['lighting']['shadow_map']}")
    print(f"cpu cores: {os.cpu_count()}")
    print(f"frames: {frames}")
    print(f"limit search: {timings.get('limit search', 0.0):.2f} s (timed on its own; "
          "0 for a given maximum)")
    print(f"source (load, loop or simulate, scale table): {timings.get('source', 0.0):.2f} s")
    print(f"levels (motion + rendering + encoding, wall): {levels_wall:.2f} s")
    summed = {k: timings.get(f"{k}_summed_over_workers", 0.0)
              for k in ("motion", "rendering", "encoding")}
    print(f"  inside the workers, summed: motion {summed['motion']:.2f} s, "
          f"rendering {summed['rendering']:.2f} s, encoding {summed['encoding']:.2f} s")
    print(f"figures: {timings.get('figures', 0.0):.2f} s")
    print(f"total wall: {total:.2f} s")
    print(f"bare Renderer, {processes} process(es) at once: {bare:.2f} frames/s (before the "
          f"pipeline {bare_before:.2f}, after {bare_after:.2f})")
    load = os.getloadavg()
    print(f"load average at the end (1, 5, 15 min): {load[0]:.1f}, {load[1]:.1f}, {load[2]:.1f}")
    print(f"pipeline: {pipeline_fps:.2f} rendered frames/s")
    # Per frame and worker: what the bare Renderer needs, and where the pipeline's time goes.
    bare_ms = 1000.0 * processes / bare
    per_frame = {k: 1000.0 * v / frames for k, v in summed.items()}
    slot_ms = 1000.0 * levels_wall * processes / frames
    rest_ms = slot_ms - sum(per_frame.values())
    print(f"per frame and worker: bare render {bare_ms:.1f} ms; pipeline {slot_ms:.1f} ms = "
          f"render {per_frame['rendering']:.1f} (+{per_frame['rendering'] - bare_ms:.1f} over "
          f"bare), encode {per_frame['encoding']:.1f}, motion {per_frame['motion']:.2f}, "
          f"the rest (start-up, files, waiting) {rest_ms:.1f}")
    print(f"(a) pipeline / bare frames/s: {pipeline_fps / bare:.3f} (goal >= 0.9)")
    print(f"(b) total wall / render-bound floor ({floor_s:.1f} s): {total / floor_s:.3f} "
          "(goal <= 1.25)")


def main(argv: list[str] | None = None) -> int:
    from simulation.core.request import SetRequest

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--mocap", type=Path, default=DEFAULT_CLIP)
    parser.add_argument("--runner", help="a simulated runner instead of the clip")
    parser.add_argument("--limit", default="0.5",
                        help="the maximum (rad p2p), or auto for a runner (timed on its own)")
    parser.add_argument("--levels", type=int, default=10)
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--size", default="640x480")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--bare-frames", type=int, default=150,
                        help="frames each bare Renderer draws for its rate")
    parser.add_argument("--runs", type=int, default=2, help="measurements, one after the other")
    args = parser.parse_args(argv)
    width, height = (int(v) for v in args.size.split("x"))
    limit = args.limit if args.limit == "auto" else float(args.limit)
    if args.runner:
        request = SetRequest(runner=args.runner, levels=args.levels, duration_s=args.duration,
                             width=width, height=height, limit=limit)
    else:
        if not args.mocap.is_file():
            print(f"no clip at {args.mocap}", file=sys.stderr)
            return 2
        request = SetRequest(mocap=args.mocap, levels=args.levels, duration_s=args.duration,
                             width=width, height=height, limit=limit)
    request = request.validated()

    for run in range(1, args.runs + 1):
        load = os.getloadavg()
        print(f"# run {run} of {args.runs}: load average before (1, 5, 15 min): "
              f"{load[0]:.1f}, {load[1]:.1f}, {load[2]:.1f}")
        _measure(request, args, width, height)
    return 0


if __name__ == "__main__":
    sys.exit(main())
