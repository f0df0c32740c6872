"""Benchmark: wall time of one stability-limit measurement (the survival curve over seeds and
amplitudes) on this machine's cores, and the simulated seconds per wall second it achieved.

    python bench/stability.py [--runner male] [--noise in_phase_sine] [--seeds 20] [--workers N]

Baseline, measured in the same run: one unperturbed 15-s simulation (warm-up included) in this
process, after a first one that loads the model and the compiled step; the search's parallel
efficiency is its sim-s per wall-s over (workers x that rate).
Nothing is written to limits.toml.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runner", default="male")
    parser.add_argument("--noise", default="in_phase_sine")
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args(argv)

    from simulation.limits.search import StabilityError
    from simulation.limits.trials import StabilityConfig, measure_limit
    from simulation.noise.injection import simulation_rng
    from simulation.runner.simulate import simulate

    # The first run in a process also loads the model and the compiled control step; the
    # baseline is the second, as every run of the search after its first is.
    simulate(args.runner, duration_s=10.0, rng=simulation_rng(0))
    start = time.perf_counter()
    trajectory = simulate(args.runner, duration_s=10.0, rng=simulation_rng(0))
    base_wall = time.perf_counter() - start
    base_sim = float(trajectory.times_s[-1] + trajectory.warmup_s)
    base_rate = base_sim / base_wall
    print(
        f"baseline: one unperturbed run, {base_sim:.1f} sim-s in {base_wall:.2f} s: "
        f"{base_rate:.1f} sim-s per wall-s on one core"
        + (f" (it fell at {trajectory.fell_at_s:.2f} s)" if trajectory.fell else "")
    )
    config = StabilityConfig(runner=args.runner, noise=args.noise, seeds=tuple(range(args.seeds)))
    try:
        result = measure_limit(config, workers=args.workers)
    except StabilityError as exc:
        print(f"limit search: cannot run: {exc}")
        return 1
    rate = result.sim_s / result.wall_s
    n_sims = len(result.search.amplitudes) * args.seeds
    print(
        f"limit search: {args.runner} {args.noise} sensor, {args.seeds} seeds, "
        f"{args.workers} workers on {os.cpu_count()} cores"
    )
    print(f"wall_s {result.wall_s:.1f}")
    print(f"sim_s {result.sim_s:.0f} ({n_sims} seed-amplitude points, zero amplitude reused)")
    print(f"sim_s_per_wall_s {rate:.1f}")
    print(
        f"parallel_efficiency {rate / (args.workers * base_rate):.2f} "
        f"(vs {args.workers} x the one-core baseline)"
    )
    print(
        f"limit {result.search.limit:.4f} rad p2p ({result.limit_pct:.1f}% of "
        f"{result.reference_p2p_rad:.3f}), {result.search.status}; 95% CI "
        f"{result.search.ci95[0]:.4f} to {result.search.ci95[1]:.4f} over "
        f"{result.search.resamples} bootstrap resamples"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
