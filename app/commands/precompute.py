"""`stridelab precompute`: build stimulus sets (one, or a sweep of them) under --out."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any, TextIO


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "precompute",
        help="render seeded stimulus sets (N noise levels) to H.264 with a manifest",
        description="Render one stimulus set of a clip or simulated runner, or a sweep of sets, "
        "into OUT/<set_id>/ (manifest.json, level-XX.mp4/.jpg/.npz, figures/). A complete set "
        "with the same id is reused.",
    )
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--mocap", type=Path, metavar="CLIP.bvh", help="a motion-capture clip")
    source.add_argument("--runner", metavar="male|female", help="a simulated runner")
    source.add_argument("--sweep", type=Path, metavar="SWEEP.toml",
                        help="a sweep file: the product of sources, noise types, injections and "
                        "seeds; the file gives every other set option")
    parser.add_argument("--body", metavar="clip|male|female",
                        help="the body a clip is drawn on (default: the clip's own bone lengths)")
    parser.add_argument("--noise", default="in_phase_sine",
                        help="white | sinusoidal | in_phase_sine | in_phase_triangle")
    parser.add_argument("--injection", help="kinematic (clips) | sensor | torque (runners)")
    parser.add_argument("--seed", type=int, default=1, help="the set's random seed (>= 0)")
    parser.add_argument("--levels", type=int, default=10, help="number of levels (>= 2)")
    parser.add_argument("--duration", type=float, default=10.0, help="clip duration (s)")
    parser.add_argument("--fps", type=int, default=30, help="video frame rate (1/s)")
    parser.add_argument("--size", default="640x480", help="WIDTHxHEIGHT, both even")
    parser.add_argument("--limit", metavar="auto|kinematic|paper-ratio|RAD",
                        help="the top level's amplitude (rad peak-to-peak on the reference DOF), "
                        "or a rule: auto (runners, the default): the stability limit in "
                        "simulation/results/limits.toml; kinematic (clips, the default): the "
                        "largest keeping the arm joints in range and the hands out of the torso; "
                        "paper-ratio (clips and runners): the paper's limit as a share of the "
                        "reference DOF's own range, so the levels are spaced as the paper's")
    parser.add_argument("--view", help="camera: side | three_quarter | front (these follow the "
                        "runner) | fixed (one camera that sees the whole run); default: "
                        "render.toml")
    parser.add_argument("--style", help="how the body is drawn: capsule (default) | mannequin | "
                        "stick | point_light; every style draws the same trajectory")
    parser.add_argument("--control", help="a biological-motion control on every level: reversed "
                        "(played backwards) | mirrored (left-right) | inverted (upside down)")
    parser.add_argument("--catch", action="store_true",
                        help="add a catch clip beside the levels: a known-unnatural motion (the "
                        "runner past its limit until it stumbles or falls; a clip's hand pushed "
                        "through the torso) for studies' generated catch trials")
    parser.add_argument("--title", default="",
                        help="the set's readable name in the dashboard and the exports (default: "
                        "its source, noise, injection, seed and levels)")
    parser.add_argument("--pad-to-same-size", action="store_true",
                        help="pad every video (an MP4 free box) and poster (JPEG comments) of the "
                        "set to one size, so a participant cannot rank the levels by download "
                        "size; the manifest's hashes are of the padded files")
    parser.add_argument("--workers", type=int, default=None,
                        help="local worker processes (default: the number of cores)")
    parser.add_argument("--dask", metavar="ADDRESS", help="run the levels on this Dask scheduler")
    parser.add_argument("--quiet", action="store_true", help="print only errors")
    parser.add_argument("--out", type=Path, default=Path("var/stimuli"), help="output folder")
    parser.set_defaults(handler=handle)


class ProgressBars:
    """On a terminal, one bar per stage with its ETA, redrawn in place. Otherwise (a log, a pipe)
    one overall line per 10% of the whole build, with the elapsed time and an ETA, the stages
    weighted by their share of a build (`app.jobs.STAGE_SPAN`)."""

    WIDTH = 28

    def __init__(self, stream: TextIO | None = None) -> None:
        self.stream = stream or sys.stderr  # looked up now: tests and tools swap sys.stderr
        self.tty = self.stream.isatty()
        self.started: dict[str, float] = {}
        self.shown: dict[str, int] = {}
        self.current: str | None = None
        self.began: float | None = None  # the overall line's clock (off a terminal)
        self.overall = 0.0

    def __call__(self, stage: str, done: float, total: float) -> None:
        now = time.monotonic()
        self.started.setdefault(stage, now)
        fraction = min(done / total, 1.0) if total else 1.0
        if not self.tty:
            self._overall(stage, fraction, now)
            return
        decile = int(fraction * 10)
        self.shown[stage] = decile
        elapsed = now - self.started[stage]
        eta = elapsed * (1 - fraction) / fraction if fraction > 0 else float("nan")
        filled = int(round(fraction * self.WIDTH))
        bar = "#" * filled + "-" * (self.WIDTH - filled)
        eta_text = "  done" if fraction >= 1 else (
            f"ETA {eta:5.0f} s" if eta == eta else "ETA     ?")
        line = f"{stage:>12} [{bar}] {100 * fraction:5.1f}%  {elapsed:6.1f} s  {eta_text}"
        if self.current not in (None, stage):
            self.stream.write("\n")
        self.stream.write("\r" + line)
        if fraction >= 1:
            self.stream.write("\n")
            self.current = None
        else:
            self.current = stage
        self.stream.flush()

    def finish(self) -> None:
        """The build is complete: off a terminal, the overall line says so (the stages after
        encoding report no progress of their own)."""
        if not self.tty and self.began is not None:
            self._overall("done", 1.0, time.monotonic())

    def _overall(self, stage: str, fraction: float, now: float) -> None:
        from app.jobs import STAGE_SPAN

        lo, hi = STAGE_SPAN.get(stage, (0.0, 1.0))
        self.overall = max(self.overall, lo + (hi - lo) * fraction)
        if self.began is None:
            self.began = now
        decile = int(self.overall * 10)
        if self.shown.get("overall") == decile:
            return
        self.shown["overall"] = decile
        elapsed = now - self.began
        eta = elapsed * (1 - self.overall) / self.overall if self.overall > 0 else float("nan")
        filled = int(round(self.overall * self.WIDTH))
        bar = "#" * filled + "-" * (self.WIDTH - filled)
        eta_text = "done" if self.overall >= 1 else (
            f"ETA {eta:.0f} s" if eta == eta else "ETA ?")
        self.stream.write(f"precompute [{bar}] {100 * self.overall:3.0f}%  {elapsed:.0f} s  "
                          f"{eta_text}  ({stage})\n")
        self.stream.flush()


def _requests(args: argparse.Namespace) -> list[Any]:
    from app.commands import CliError
    from simulation.core.request import PrecomputeError, SetRequest
    from simulation.core.vocabulary import CLIP_LIMIT_RULES
    from simulation.pipeline.sweep import load_sweep, parse_size

    try:
        if args.sweep is not None:
            return load_sweep(args.sweep)
        width, height = parse_size(args.size)
        limit: str | float | None = args.limit
        if limit not in (None, "auto", *CLIP_LIMIT_RULES):
            try:
                limit = float(limit)
            except ValueError:
                raise CliError(
                    f"--limit: expected auto, kinematic, paper-ratio or radians, got "
                    f"{args.limit!r}") from None
        request = SetRequest(
            mocap=args.mocap, runner=args.runner, body=args.body, noise=args.noise,
            injection=args.injection, seed=args.seed, levels=args.levels,
            duration_s=args.duration, fps=args.fps, width=width, height=height, limit=limit,
            view=args.view, catch=args.catch, pad_to_same_size=args.pad_to_same_size,
            style=args.style, control=args.control,
            title=args.title,
        )
        return [request.validated()]
    except (PrecomputeError, ValueError) as exc:
        raise CliError(str(exc)) from None


def handle(args: argparse.Namespace) -> int:
    from app.commands import CliError

    if args.workers is not None and args.workers < 1:
        raise CliError(f"--workers: must be at least 1, got {args.workers}")
    if args.dask is not None and args.workers is not None:
        raise CliError("--workers and --dask exclude each other: Dask's workers do the work")
    requests = _requests(args)

    from simulation.pipeline.build import build_set

    for i, request in enumerate(requests):
        progress = None if args.quiet else ProgressBars()
        if not args.quiet and len(requests) > 1:
            print(f"set {i + 1} of {len(requests)}: {request.noise}, seed {request.seed}",
                  file=sys.stderr)
        try:
            folder = build_set(request, args.out, workers=args.workers, dask=args.dask,
                               progress=progress)
        except ValueError as exc:
            # Every library error of the pipeline (bad clip, noise, body, settings) is a
            # ValueError subclass whose message names the parameter.
            raise CliError(str(exc)) from None
        except OSError as exc:
            raise CliError(f"{exc.filename or args.out}: {exc.strerror or exc}") from None
        if progress is not None:
            progress.finish()
        if not args.quiet:
            print(folder)
    return 0
