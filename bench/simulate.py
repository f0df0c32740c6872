"""Benchmark of simulate(): share of the loop's wall time spent inside mj_step, and simulated
seconds per wall second, in one controlled run (no noise, fixed seed).

    python bench/simulate.py [--runner male] [--duration-s 20]

Prints `ratio <mj_step time / total loop time>` and `sim_s_per_wall_s <value>`. The mj_step time
is measured in a run with mj_step wrapped in a timer, the loop's time in the same run without
the wrapper (bit-identical, one before and one after), so the timer's own cost is not counted as
the loop's; the median of --rounds such measurements (default 5), each printed. A second
run of the same seed (bit-identical) times the controller's step and the fall check as well, and
prints where the loop's time goes per physics step; the eight reference runs' hashes are checked
(research.reference_runs), so a faster loop is shown to be the same loop.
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

from research.reference_runs import (  # noqa: E402
    REFERENCE_RUNS,
    accepted_sha256,
    recorded_for_this_cpu,
    run_reference,
    trajectory_sha256,
)
from simulation.runner import controller as controller_module  # noqa: E402
from simulation.runner.simulate import simulate  # noqa: E402

simulate_module = sys.modules[simulate.__module__]


def _plain_wall_s(runner: str, duration_s: float, seed: int) -> tuple[float, object]:
    t0 = time.perf_counter()
    tr = simulate(runner, duration_s=duration_s, warmup_s=0.0, rng=np.random.default_rng(seed))
    return time.perf_counter() - t0, tr


def measure(runner: str, duration_s: float, seed: int) -> dict[str, float]:
    """The time inside mj_step, from one run with mj_step wrapped in a timer, over the wall time
    of the same run without the wrapper (the mean of one run before and one after it; the three
    are bit-identical, so mj_step does the same work in each), model build and recording
    included. The wrapper's own cost per call stays out of the loop's time this way."""
    original = mujoco.mj_step
    inside = [0.0]
    calls = [0]

    def timed_step(model: mujoco.MjModel, data: mujoco.MjData) -> None:
        start = time.perf_counter()
        original(model, data)
        inside[0] += time.perf_counter() - start
        calls[0] += 1

    before, plain = _plain_wall_s(runner, duration_s, seed)
    mujoco.mj_step = timed_step
    try:
        t0 = time.perf_counter()
        tr = simulate(runner, duration_s=duration_s, warmup_s=0.0, rng=np.random.default_rng(seed))
        wrapped_wall = time.perf_counter() - t0
    finally:
        mujoco.mj_step = original
    after, _ = _plain_wall_s(runner, duration_s, seed)
    if plain.qpos.tobytes() != tr.qpos.tobytes():
        raise RuntimeError("the timed run is not the plain run: the loop is not deterministic")
    loop_wall = 0.5 * (before + after)
    n = max(calls[0], 1)
    simulated = calls[0] * tr.timestep_s
    return {
        "ratio": inside[0] / loop_wall,
        "ratio_timed_run": inside[0] / wrapped_wall,
        "sim_s_per_wall_s": simulated / loop_wall,
        "mj_step_us": 1e6 * inside[0] / n,
        "loop_us_per_step": 1e6 * loop_wall / n,
        "simulated_s": simulated,
        "fell": float(tr.fell),
    }


def breakdown(runner: str, duration_s: float, seed: int) -> dict[str, float]:
    """Microseconds per physics step inside mj_step, the controller's step (once per control
    period), the fall check and the rest of the loop (recording, perturbation, the loop itself),
    from one run with all three wrapped in timers (the timers' own cost lands in "rest")."""
    spent = {"mj_step": 0.0, "controller": 0.0, "fall_check": 0.0}
    originals = (mujoco.mj_step, controller_module.Controller.step,
                 simulate_module._FallCheck.__call__)  # fmt: skip

    def timed(key: str, fn):  # noqa: ANN001, ANN202
        def wrapper(*args):  # noqa: ANN002, ANN202
            start = time.perf_counter()
            out = fn(*args)
            spent[key] += time.perf_counter() - start
            return out
        return wrapper

    mujoco.mj_step = timed("mj_step", originals[0])
    controller_module.Controller.step = timed("controller", originals[1])
    simulate_module._FallCheck.__call__ = timed("fall_check", originals[2])
    try:
        t0 = time.perf_counter()
        tr = simulate(runner, duration_s=duration_s, warmup_s=0.0, rng=np.random.default_rng(seed))
        wall = time.perf_counter() - t0
    finally:
        (mujoco.mj_step, controller_module.Controller.step,
         simulate_module._FallCheck.__call__) = originals  # fmt: skip
    n = tr.n_steps - 1
    out = {k: 1e6 * v / n for k, v in spent.items()}
    out["rest"] = 1e6 * wall / n - sum(out.values())
    return out


GOAL_RATIO = 0.8  # issue 28: time inside mj_step over the loop's wall time


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runner", default=None, choices=("male", "female"),
                    help="one runner (default: both, one after the other)")  # fmt: skip
    ap.add_argument("--duration-s", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=5, help="measurements per runner (median)")
    args = ap.parse_args(argv)
    runners = (args.runner,) if args.runner else ("male", "female")
    # The compiled control step loads (or, the first time, compiles) once per process: timed on
    # its own, so the loop's figures are the loop's.
    t0 = time.perf_counter()
    simulate(runners[0], duration_s=0.05, warmup_s=0.0, rng=np.random.default_rng(args.seed))
    print(f"first call in this process (the compiled control step loaded): "
          f"{time.perf_counter() - t0:.2f} s")
    worst = math.inf
    for runner in runners:
        # The machine's speed drifts within seconds (mj_step's time per step moved by half
        # between runs a minute apart here): the median of --rounds measurements.
        rounds = [measure(runner, args.duration_s, args.seed) for _ in range(args.rounds)]
        r = sorted(rounds, key=lambda x: x["ratio"])[len(rounds) // 2]
        worst = min(worst, r["ratio"])
        each = ", ".join(f"{x['ratio']:.3f}" for x in rounds)
        print(f"{runner}: ratio {r['ratio']:.3f} (median of {args.rounds}: {each}; "
              "inside mj_step over the plain "
              f"loop; the median round over its timed run, timer included: "
              f"{r['ratio_timed_run']:.3f})")
        print(f"{runner}: sim_s_per_wall_s {r['sim_s_per_wall_s']:.2f}")
        print(f"{runner}: mj_step_us {r['mj_step_us']:.1f}  loop_us_per_step "
              f"{r['loop_us_per_step']:.1f}  simulated_s {r['simulated_s']:.2f}  "
              f"fell {bool(r['fell'])}")  # fmt: skip
        parts = breakdown(runner, args.duration_s, args.seed)
        total = sum(parts.values())
        print(f"{runner}: per physics step (timed run): " + ", ".join(
            f"{k} {v:.1f} us ({v / total:.0%})" for k, v in parts.items()))
    # A run whose bits on this kind of CPU are not recorded cannot be compared here.
    runs = [r for r in REFERENCE_RUNS if recorded_for_this_cpu(r.name)]
    same = all(trajectory_sha256(run_reference(r)) in accepted_sha256(r.name) for r in runs)
    left = len(REFERENCE_RUNS) - len(runs)
    print(f"reference runs: {len(runs)} hashes "
          f"{'identical to the recorded ones' if same else 'CHANGED'}"
          + (f" ({left} not recorded for a CPU with AVX-512)" if left else ""))
    verdict = "pass" if worst >= GOAL_RATIO else "FAIL"
    print(f"goal: ratio >= {GOAL_RATIO} for every runner: worst {worst:.3f}, {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
