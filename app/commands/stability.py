"""`stridelab stability`: measure a simulated runner's stability limit and kinematic bound and
record them in simulation/results/limits.toml (read by `stridelab precompute --limit auto`)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from app.commands import CliError
from simulation.core.vocabulary import NOISE_TYPES, RUNNERS


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "stability",
        help="measure a runner's stability limit (survival over seeds) and write limits.toml",
        description="Survival over seeds on 13 amplitudes from 0 to twice the reference DOF's "
        "nominal range and 8 more where it drops, fitted monotonically (isotonic regression); "
        "the limit is where the fit crosses the criterion, with a bootstrap 95% CI over the "
        "seeds; plus the kinematic bound at the desired angles.",
    )
    parser.add_argument("--runner", required=True, help="male or female")
    parser.add_argument("--noise", required=True, help=", ".join(NOISE_TYPES))
    parser.add_argument("--injection", default="sensor", help="sensor (default) or torque")
    parser.add_argument("--seeds", type=int, default=20, help="number of seeds, 0..N-1 (20)")
    parser.add_argument(
        "--resample-hz", type=float, default=30.0, help="white noise's draw rate in Hz (30)"
    )
    parser.add_argument(
        "--criterion",
        type=float,
        default=0.9,
        help="survival fraction at the limit, in (0, 1) (0.9)",
    )
    parser.add_argument(
        "--horizon-s", type=float, default=10.0, help="survival horizon after the warm-up, s (10)"
    )
    parser.add_argument(
        "--workers", type=int, default=None, help="local worker processes (default: every core)"
    )
    parser.add_argument(
        "--dask",
        default=None,
        metavar="ADDR",
        help="run the seeds on a Dask scheduler, e.g. tcp://host:8786",
    )
    parser.add_argument(
        "--limits",
        type=Path,
        default=None,
        help="limits file to update (default simulation/results/limits.toml)",
    )
    parser.add_argument("--no-write", action="store_true", help="print only; leave limits.toml")
    parser.add_argument(
        "--params",
        type=Path,
        default=None,
        help="a candidate params file (from `stridelab tune`); needs --no-write "
        "or --limits, since limits.toml is for the committed params",
    )
    parser.set_defaults(handler=handle)


def _check(args: argparse.Namespace) -> None:
    if args.runner not in RUNNERS:
        raise CliError(f"--runner: one of {', '.join(RUNNERS)}, got {args.runner!r}")
    if args.noise not in NOISE_TYPES:
        raise CliError(f"--noise: one of {', '.join(NOISE_TYPES)}, got {args.noise!r}")
    if args.injection not in ("sensor", "torque"):
        raise CliError(f"--injection: sensor or torque, got {args.injection!r}")
    if args.seeds < 2:
        raise CliError(f"--seeds: at least 2 (the CI resamples them), got {args.seeds}")
    if not (math.isfinite(args.resample_hz) and args.resample_hz > 0):
        raise CliError(f"--resample-hz: a positive rate, got {args.resample_hz}")
    if not (0 < args.criterion < 1):
        raise CliError(f"--criterion: a survival fraction in (0, 1), got {args.criterion}")
    if not (math.isfinite(args.horizon_s) and args.horizon_s > 0):
        raise CliError(f"--horizon-s: must be > 0, got {args.horizon_s}")
    if args.params is not None:
        if not args.params.is_file():
            raise CliError(f"--params: {args.params} is not a file")
        if not args.no_write and args.limits is None:
            raise CliError(
                "--params: give --no-write or --limits (limits.toml is for the committed params)"
            )
    if args.workers is not None and args.workers < 1:
        raise CliError(f"--workers: at least 1, got {args.workers}")


def handle(args: argparse.Namespace) -> int:
    _check(args)
    from simulation.core.paths import LIMITS_TOML
    from simulation.limits.record import measure_and_record
    from simulation.limits.search import StabilityError
    from simulation.limits.trials import StabilityConfig
    from simulation.runner.simulate import SimulationError

    path = None if args.no_write else (args.limits or LIMITS_TOML)
    try:
        config = StabilityConfig(
            runner=args.runner,
            noise=args.noise,
            injection=args.injection,
            resample_hz=args.resample_hz,
            seeds=tuple(range(args.seeds)),
            horizon_s=args.horizon_s,
            criterion=args.criterion,
            params_path=None if args.params is None else str(args.params),
        )
        measured = measure_and_record(
            config,
            workers=args.workers,
            dask=args.dask,
            path=path,
            progress=lambda msg: print(msg, flush=True),
        )
    except (StabilityError, SimulationError) as exc:
        raise CliError(str(exc)) from None
    r, e = measured.result, measured.entry
    s = r.search
    limit = s.limit
    above = " (above the grid: a lower bound)" if s.above_grid else ""
    if s.status == "below_grid":
        above = " (below the grid: it falls without noise)"
    print(f"stability limit: {limit:.4f} {r.units} p2p on {r.reference_dof}{above}")
    if r.units != "rad":
        print(
            f"  = {r.limit_rad_equivalent:.4f} rad equivalent (k = "
            f"{r.reference_gain_nm_per_rad:g} N m/rad)"
        )
    print(
        f"  {r.limit_pct:.1f}% of the nominal {r.reference_p2p_rad:.3f} rad p2p; "
        f"{config.criterion_text()}"
    )
    lo, hi = s.ci95
    print(f"  95% CI {lo:.4f} to {hi:.4f} {r.units} ({s.resamples} bootstrap resamples of the "
          f"seeds); survival at {len(s.amplitudes)} amplitudes")  # fmt: skip
    b = measured.bound.search
    print(f"kinematic bound: {b.limit:.4f} {r.units} p2p ({b.status})")
    if e.get("kinematic_bound_reason"):
        print(f"  just above it: {e['kinematic_bound_reason']}")
    start = min(s.limit, b.limit)
    won = "stability limit" if s.limit <= b.limit else "kinematic bound"
    print(
        f"a set's maximum starts at {start:.4f} {r.units} p2p (the {won}), then steps down "
        "for its own seed"
    )
    print(
        f"{r.sim_s:.0f} simulated s in {r.wall_s:.0f} wall s "
        f"({r.sim_s / max(r.wall_s, 1e-9):.1f} sim-s per wall-s)"
    )
    if path is not None:
        print(f"written to {path}")
    else:
        print(e["method"], file=sys.stderr)
    return 0
