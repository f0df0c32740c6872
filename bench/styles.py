"""What each render style and camera costs against `capsule` (issue 26), measured in one run on
one motion: the real clip 09_01 on its own body and the male runner's simulated run, each
drawn at 640 x 480 for the same frames in every style and view (rendering only: the poses are
computed once, the encoder is left out, so the ratio is the style's own), the configurations
taken in turn for --repeats rounds after a warm-up round. Prints the median ms per frame and
the ratio to `capsule` from the side, and what one level of a default set (10 s at 30 fps, 300
frames) costs to render in that style on one core.

    MUJOCO_GL=egl .venv/bin/python bench/styles.py
    MUJOCO_GL=egl .venv/bin/python bench/styles.py --frames 30 --repeats 1   # quick
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402

from simulation.core.paths import mocap_dir  # noqa: E402
from simulation.core.request import SetRequest  # noqa: E402
from simulation.core.vocabulary import STYLES, VIEWS  # noqa: E402
from simulation.pipeline.render import (  # noqa: E402
    MotionRenderer,
    build_scene,
    fixed_camera,
    load_render_settings,
)
from simulation.pipeline.sources import resolve_source  # noqa: E402

W, H = 640, 480


def _drawer(source, style: str, view: str) -> MotionRenderer:  # noqa: ANN001
    motion = source.nominal
    settings = load_render_settings(view=view, style=style)
    x = motion.root_pos_m[:, 0]
    model = build_scene(mujoco.MjSpec.from_string(source.body_xml), settings, width=W, height=H,
                        x_range_m=(float(x.min()), float(x.max())))
    fixed = fixed_camera(motion.root_pos_m, settings, width=W, height=H) if view == "fixed" \
        else None
    return MotionRenderer(model, settings, width=W, height=H, fixed=fixed)


def ms_per_frame(source, drawer: MotionRenderer, frames: int) -> float:  # noqa: ANN001
    it = drawer.frames(source.nominal, 30.0, drawer.new_checks())
    next(it)  # the first frame of a pass uploads the scene
    start = time.perf_counter()
    for _k in range(frames):
        next(it)
    return 1000.0 * (time.perf_counter() - start) / frames


CONFIGS = [("capsule", "side")] + [("capsule", v) for v in VIEWS if v != "side"] + [
    (s, "side") for s in STYLES if s != "capsule"]


def measure(source, frames: int, repeats: int) -> dict[tuple[str, str], float]:  # noqa: ANN001
    """Median ms per frame of each configuration, the configurations taken in turn in every
    round (after one warm-up round), so a slower moment of the machine falls on all alike."""
    drawers = {c: _drawer(source, *c) for c in CONFIGS}
    times: dict[tuple[str, str], list[float]] = {c: [] for c in CONFIGS}
    try:
        for round_ in range(repeats + 1):
            for config, drawer in drawers.items():
                ms = ms_per_frame(source, drawer, frames)
                if round_:
                    times[config].append(ms)
    finally:
        for drawer in drawers.values():
            drawer.close()
    return {c: float(statistics.median(t)) for c, t in times.items()}


LEVEL_FRAMES = 300  # a default level: 10 s at 30 fps


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=90, help="frames timed per style (30 fps)")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    sources = {
        "clip 09_01": resolve_source(SetRequest(mocap=mocap_dir() / "09_01.bvh",
                                                duration_s=(args.frames + 2) / 30).validated()),
        "male runner": resolve_source(SetRequest(runner="male",
                                                 duration_s=(args.frames + 2) / 30).validated()),
    }
    print(f"render cost at {W}x{H}, {args.frames} frames, median of {args.repeats} rounds "
          "(ms per frame; ratio to capsule from the side, same run; rendering s per 10-s level "
          f"of {LEVEL_FRAMES} frames on one core)")
    for name, source in sources.items():
        found = measure(source, args.frames, args.repeats)
        base = found[("capsule", "side")]
        print(f"\n{name}:")
        for (style, view), ms in found.items():
            print(f"  {style:12s} {view:14s} {ms:7.1f} ms  {ms / base:4.2f}  "
                  f"{ms * LEVEL_FRAMES / 1000:6.1f} s per level")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
