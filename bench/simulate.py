"""Benchmark of simulate(): share of the loop's wall time spent inside mj_step, and simulated
seconds per wall second, in one controlled run (no noise, fixed seed).

    python bench/simulate.py [--runner male] [--duration-s 10]

Prints `ratio <mj_step time / total loop time>` and `sim_s_per_wall_s <value>`. The mj_step time
is measured by running the same number of bare mj_step calls on a copy of the run's states
(the stepping itself, without the controller, recording or fall checks).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from simulation.simulate import simulate  # noqa: E402


def measure(runner: str, duration_s: float, seed: int) -> dict[str, float]:
    t0 = time.perf_counter()
    tr = simulate(runner, duration_s=duration_s, warmup_s=0.0, rng=np.random.default_rng(seed))
    loop_wall = time.perf_counter() - t0
    # Re-time the physics alone: one mj_step from each recorded state, same model, same controls
    # regime (the actuators are PD servos, so stepping from the recorded state costs the same).
    model = tr.model()
    data = mujoco.MjData(model)
    n = tr.n_steps - 1
    t0 = time.perf_counter()
    for i in range(n):
        data.qpos[:] = tr.qpos[i]
        data.qvel[:] = tr.qvel[i]
        mujoco.mj_step(model, data)
    copy_and_step = time.perf_counter() - t0
    t0 = time.perf_counter()
    for i in range(n):
        data.qpos[:] = tr.qpos[i]
        data.qvel[:] = tr.qvel[i]
    copy_only = time.perf_counter() - t0
    step_wall = copy_and_step - copy_only
    simulated = n * tr.timestep_s
    return {
        "ratio": step_wall / loop_wall,
        "sim_s_per_wall_s": simulated / loop_wall,
        "mj_step_us": 1e6 * step_wall / n,
        "loop_us_per_step": 1e6 * loop_wall / n,
        "simulated_s": simulated,
        "fell": float(tr.fell),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runner", default="male", choices=("male", "female"))
    ap.add_argument("--duration-s", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    r = measure(args.runner, args.duration_s, args.seed)
    print(f"ratio {r['ratio']:.3f}")
    print(f"sim_s_per_wall_s {r['sim_s_per_wall_s']:.2f}")
    print(f"mj_step_us {r['mj_step_us']:.1f}  loop_us_per_step {r['loop_us_per_step']:.1f}  "
          f"simulated_s {r['simulated_s']:.2f}  fell {bool(r['fell'])}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
