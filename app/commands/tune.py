"""`stridelab tune --runner R`: tune a runner's controller with CMA-ES and write its params TOML."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("tune", help="tune a simulated runner's controller (CMA-ES)")
    p.add_argument("--runner", required=True, choices=("male", "female"))
    p.add_argument("--seed", type=int, default=0, help="tuning seed (default 0)")
    p.add_argument("--generations", type=int, default=60)
    p.add_argument("--population", type=int, default=12)
    p.add_argument("--episode-s", type=float, default=15.0, help="simulated seconds per episode")
    p.add_argument("--processes", type=int, default=2, help="worker processes (at most 2 here)")
    p.add_argument("--max-wall-s", type=float, default=None, help="stop after this wall time")
    p.add_argument("--sigma0", type=float, default=0.15, help="initial step in the unit box")
    # Left unset, these take TuneConfig's defaults (one place for them).
    p.add_argument("--stance-min-s", type=float, default=None,
                   help="stance (s) below which the objective pays (default 0.19)")  # fmt: skip
    p.add_argument("--force-max-bw", type=float, default=None,
                   help="median stance-peak force (body weights) above which the objective pays "
                        "(default 3.0)")  # fmt: skip
    p.add_argument("--cadence-hz", type=float, nargs=2, default=None, metavar=("LOW", "HIGH"),
                   help="steps/s outside which the objective pays (default 2.7 3.3)")  # fmt: skip
    p.add_argument("--speed-tolerance", type=float, default=None,
                   help="relative speed error (fraction of the command) within which the "
                        "objective does not pay (default 0.05)")  # fmt: skip
    p.add_argument("--episodes-clean", type=int, default=None,
                   help="noise-free episodes at the params speed (default 1)")  # fmt: skip
    p.add_argument("--episodes-noisy", type=int, default=None,
                   help="episodes with arm noise per generation (default 2)")  # fmt: skip
    p.add_argument("--episodes-slow", type=int, default=None,
                   help="noise-free episodes at 3.0 m/s per generation (default 1)")  # fmt: skip
    p.add_argument("--slow-episode-s", type=float, default=None,
                   help="simulated seconds per slow episode (default: --episode-s)")  # fmt: skip
    p.add_argument("--noisy-episode-s", type=float, default=None,
                   help="simulated seconds per noisy episode (default: --episode-s)")  # fmt: skip
    p.add_argument("--noise-p2p-rad", type=float, nargs="+", default=None, metavar="RAD",
                   help="smooth arm noise, rad peak-to-peak on shoulder y, taken in turn by the "
                        "smooth-noise episodes (default 0.65)")  # fmt: skip
    p.add_argument(
        "--start",
        type=Path,
        default=None,
        help="params TOML to start from (default: the runner's current params)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="where to write the params (default simulation/params/<runner>.toml)",
    )
    p.add_argument("--log", type=Path, default=None, help="progress log file (default var/tune/)")
    p.add_argument(
        "--search",
        action="append",
        default=[],
        metavar="NAME=LOW:HIGH",
        help="tune one more controller parameter in [LOW, HIGH] (repeatable), or re-box one, "
        "e.g. --search thrust_ankle_torque_frac=0.7:1.0",
    )
    p.add_argument(
        "--weight",
        action="append",
        default=[],
        metavar="TERM=VALUE",
        help="override one objective weight (repeatable), e.g. --weight stance=2",
    )
    p.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    from app.commands import CliError
    from research.tune import (
        DEFAULT_WEIGHTS,
        TuneConfig,
        TuneError,
        params_document,
        tune,
        write_params,
    )
    from simulation.core.paths import params_path
    from simulation.runner.simulate import SimulationError, load_params

    weights = dict(DEFAULT_WEIGHTS)
    for item in args.weight:
        name, sep, value = item.partition("=")
        if not sep or name not in DEFAULT_WEIGHTS:
            raise CliError(
                f"--weight: expected TERM=VALUE with TERM one of {', '.join(DEFAULT_WEIGHTS)}; "
                f"got {item!r}"
            )
        try:
            weights[name] = float(value)
        except ValueError:
            raise CliError(f"--weight {name}: not a number: {value!r}") from None
    search: dict[str, tuple[float, float]] = {}
    for item in args.search:
        name, sep, box = item.partition("=")
        lo, sep2, hi = box.partition(":")
        try:
            if not (sep and sep2):
                raise ValueError
            search[name] = (float(lo), float(hi))
        except ValueError:
            raise CliError(f"--search: expected NAME=LOW:HIGH; got {item!r}") from None
    names = ("stance_min_s", "force_max_bw", "speed_tolerance", "episodes_clean",
             "episodes_noisy", "episodes_slow", "slow_episode_s", "noisy_episode_s")
    optional = {name: getattr(args, name) for name in names if getattr(args, name) is not None}
    if args.cadence_hz is not None:
        optional["cadence_hz"] = tuple(args.cadence_hz)
    if args.noise_p2p_rad is not None:
        optional["noise_p2p_rad"] = tuple(args.noise_p2p_rad)
    try:
        start = load_params(args.runner, args.start)
        cfg = TuneConfig(runner=args.runner, seed=args.seed, generations=args.generations,
                         population=args.population, episode_s=args.episode_s,
                         processes=args.processes, max_wall_s=args.max_wall_s,
                         sigma0=args.sigma0, weights=weights, search=search,
                         contact=start.contact, **optional)  # fmt: skip
        base = start.controller
    except (TuneError, SimulationError) as exc:
        raise CliError(str(exc)) from None
    log_path = args.log or Path("var/tune") / f"{args.runner}-seed{args.seed}.log"
    log_path.parent.mkdir(parents=True, exist_ok=True)
    with log_path.open("a", encoding="utf-8") as log_file:

        def log(line: str) -> None:
            log_file.write(line + "\n")
            log_file.flush()
            print(line, file=sys.stderr)

        mean_path = log_path.with_suffix(".mean.toml")

        def save_mean(gen: int, mean: object) -> None:
            import mujoco
            import tomli_w

            # mujoco_version makes the file loadable, so `--start` can resume from it.
            doc = {"meta": {"runner": args.runner, "generation": gen,
                            "mujoco_version": mujoco.__version__,
                            "note": "CMA mean while tuning (not validated)"},
                   "body": cfg.contact.to_dict(),
                   "controller": mean.to_dict()}  # type: ignore[attr-defined]  # fmt: skip
            mean_path.write_bytes(tomli_w.dumps(doc).encode("utf-8"))

        result = tune(cfg, base, log, save_mean)
    out = args.out or params_path(args.runner)
    write_params(out, params_document(cfg, result))
    print(f"wrote {out} ({result.evaluations} evaluations, {result.wall_s:.0f} s)")
    return 0
