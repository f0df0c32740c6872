"""Benchmark of simulate(): share of the loop's wall time spent inside mj_step, and simulated
seconds per wall second, in one controlled run (no noise, fixed seed).

    python bench/simulate.py [--runner male] [--duration-s 20]

Prints `ratio <mj_step time / total loop time>` and `sim_s_per_wall_s <value>`. The mj_step time
is measured inside the run itself (mj_step wrapped in a timer), so both come from one run.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from simulation.runner.simulate import simulate  # noqa: E402


def measure(runner: str, duration_s: float, seed: int) -> dict[str, float]:
    """One simulate() run with mj_step wrapped in a timer: the time inside it, exactly as the
    loop calls it, over the whole call's wall time (model build and recording included)."""
    original = mujoco.mj_step
    inside = [0.0]
    calls = [0]

    def timed_step(model: mujoco.MjModel, data: mujoco.MjData) -> None:
        start = time.perf_counter()
        original(model, data)
        inside[0] += time.perf_counter() - start
        calls[0] += 1

    mujoco.mj_step = timed_step
    try:
        t0 = time.perf_counter()
        tr = simulate(runner, duration_s=duration_s, warmup_s=0.0, rng=np.random.default_rng(seed))
        loop_wall = time.perf_counter() - t0
    finally:
        mujoco.mj_step = original
    n = max(calls[0], 1)
    simulated = calls[0] * tr.timestep_s
    return {
        "ratio": inside[0] / loop_wall,
        "sim_s_per_wall_s": simulated / loop_wall,
        "mj_step_us": 1e6 * inside[0] / n,
        "loop_us_per_step": 1e6 * loop_wall / n,
        "simulated_s": simulated,
        "fell": float(tr.fell),
    }


GOAL_RATIO = 0.6  # issue 6: time inside mj_step over the loop's wall time


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runner", default=None, choices=("male", "female"),
                    help="one runner (default: both, one after the other)")  # fmt: skip
    ap.add_argument("--duration-s", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    runners = (args.runner,) if args.runner else ("male", "female")
    worst = math.inf
    for runner in runners:
        r = measure(runner, args.duration_s, args.seed)
        worst = min(worst, r["ratio"])
        print(f"{runner}: ratio {r['ratio']:.3f}")
        print(f"{runner}: sim_s_per_wall_s {r['sim_s_per_wall_s']:.2f}")
        print(f"{runner}: mj_step_us {r['mj_step_us']:.1f}  loop_us_per_step "
              f"{r['loop_us_per_step']:.1f}  simulated_s {r['simulated_s']:.2f}  "
              f"fell {bool(r['fell'])}")  # fmt: skip
    verdict = "pass" if worst >= GOAL_RATIO else "FAIL"
    print(f"goal: ratio >= {GOAL_RATIO} for every runner: worst {worst:.3f}, {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
