"""`stridelab table scaling`: our scale table for every runner and clip beside the paper's Table 1.

Each source is measured the way a stimulus set with the same settings measures it (the precompute
scales from the unperturbed motion at video rate): a simulated runner's `video_motion(fps)` after
the warm-up, a clip looped to `duration_s` at `fps`. A runner without a params file, a runner that
falls in its unperturbed run, or a clip that cannot be read is reported as a note, not a crash.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from research.errors import ResearchError
from simulation.core.dofs import ARM_NOISE_DOFS
from simulation.core.paths import mocap_dir
from simulation.core.vocabulary import PAPER_NOMINAL_RAD, PAPER_TABLE_1, RUNNERS
from simulation.mocap.clips import load_clip
from simulation.noise.scaling import ScaleTable, dof_type, scale_table
from simulation.runner.simulate import simulate

# Bodenheimer, Shleyfman and Hodgins, Table 1 (the arm DOFs of the male and female simulations).
# The paper gives the male runner's nominal shoulder y swing (section 5); not the female's.
PAPER_REFERENCE_P2P_RAD: dict[str, float | None] = {"male": PAPER_NOMINAL_RAD, "female": None}
REPO = Path(__file__).resolve().parents[1]
DEFAULT_CLIPS_DIR = mocap_dir()
PARAMS_DIR = REPO / "simulation" / "params"


@dataclass(frozen=True)
class Row:
    """One line of the report: the paper's column, or one of our sources."""
    source: str
    kind: str  # "paper", "runner" or "clip"
    type_scale: dict[str, float] = field(default_factory=dict)
    reference_p2p_rad: float | None = None
    reference_dof: str | None = None
    n_cycles: int | None = None
    note: str = ""

    @classmethod
    def of(cls, source: str, kind: str, table: ScaleTable, note: str = "") -> Row:
        return cls(
            source=source,
            kind=kind,
            type_scale=dict(table.type_scale),
            reference_p2p_rad=table.reference_p2p_rad,
            reference_dof=table.reference_dof,
            n_cycles=table.n_cycles,
            note=note,
        )


def paper_rows() -> list[Row]:
    return [
        Row(
            source=f"paper Table 1, {runner}",
            kind="paper",
            type_scale=dict(values),
            reference_p2p_rad=PAPER_REFERENCE_P2P_RAD[runner],
        )
        for runner, values in PAPER_TABLE_1.items()
    ]


def runner_row(
    runner: str, *, duration_s: float, fps: float, seed: int, params_dir: Path = PARAMS_DIR
) -> Row:
    """The scale table of a simulated runner's unperturbed run (no noise, seed `seed`)."""
    source = f"runner {runner} (simulated)"
    params = params_dir / f"{runner}.toml"
    if not params.is_file():
        return Row(source=source, kind="runner", note=f"skipped: no params file {params}")


    try:
        trajectory = simulate(runner, duration_s=duration_s, rng=np.random.default_rng(seed))
    except ValueError as exc:
        return Row(source=source, kind="runner", note=f"no table: {exc}")
    if trajectory.fell:
        at = trajectory.fell_at_s
        when = "" if at is None else f" at t = {at:.2f} s" + (" (in the warm-up)" if at < 0 else "")
        return Row(source=source, kind="runner", note=f"no table: the unperturbed run fell{when}")
    try:
        table = scale_table(trajectory.video_motion(fps), ARM_NOISE_DOFS)
    except ValueError as exc:
        return Row(source=source, kind="runner", note=f"no table: {exc}")
    return Row.of(source, "runner", table)


def mocap_api():
    """`load_clip` and `loop_clip` (the interfaces place both in `simulation.mocap`; `loop_clip`
    is defined in `simulation.mocap.looping`)."""
    try:
        from simulation.mocap.looping import loop_clip
    except ImportError:
        from simulation.mocap.looping import loop_clip
    return load_clip, loop_clip


def clip_rows(clips_dir: Path, *, duration_s: float, fps: float) -> list[Row]:
    """The scale table of every `*.bvh` in `clips_dir`, each looped to `duration_s` at `fps`."""
    paths = sorted(clips_dir.glob("*.bvh"))
    if not paths:
        return []
    try:
        load_clip, loop_clip = mocap_api()
    except ImportError as exc:
        # The mocap module lands separately; without it the clips are reported, not measured.
        return [Row(source=f"clips in {clips_dir}", kind="clip", note=f"skipped: {exc}")]

    rows = []
    for path in paths:
        source = f"clip {path.stem}"
        try:
            looped = loop_clip(load_clip(path), duration_s, fps)
            table = scale_table(looped.motion, ARM_NOISE_DOFS)
        except ValueError as exc:
            rows.append(Row(source=source, kind="clip", note=f"no table: {exc}"))
            continue
        rows.append(Row.of(source, "clip", table, note=f"cycle {looped.cycle_s:.3f} s, looped"))
    return rows


def _types() -> list[str]:
    seen: list[str] = []
    for dof in ARM_NOISE_DOFS:
        if dof_type(dof) not in seen:
            seen.append(dof_type(dof))
    return seen


def format_table(rows: Sequence[Row]) -> str:
    """The rows as a fixed-width text table (scales to 2 decimals, as the paper prints them)."""
    types = _types()
    width = max([len(r.source) for r in rows] + [len("source")])
    header = f"{'source':<{width}}  " + "  ".join(f"{t:>10}" for t in types)
    header += f"  {'ref p2p rad':>11}  {'cycles':>6}  reference / note"
    lines = [
        "Scale per DOF type = its mean per-cycle peak-to-peak range (mean of left and right) / the "
        "largest type's range",
        header,
        "-" * len(header),
    ]
    for row in rows:
        cells = [
            f"{row.type_scale[t]:>10.2f}" if t in row.type_scale else f"{'-':>10}" for t in types
        ]
        ref = "-" if row.reference_p2p_rad is None else f"{row.reference_p2p_rad:.3f}"
        cycles = "-" if row.n_cycles is None else str(row.n_cycles)
        tail = "; ".join(x for x in (row.reference_dof, row.note) if x)
        lines.append(f"{row.source:<{width}}  " + "  ".join(cells) + f"  {ref:>11}  {cycles:>6}  "
                     f"{tail}".rstrip())  # fmt: skip
    return "\n".join(lines)


def rows_to_json(rows: Sequence[Row]) -> str:
    return json.dumps([row.__dict__ for row in rows], indent=2, sort_keys=True) + "\n"


def _positive(value: float, name: str) -> float:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name}: must be a finite number > 0, got {value!r}")
    return value


def main(args: argparse.Namespace) -> int:
    """Print the report. Expects `clips`, `runners`, `no_runners`, `no_clips`, `duration_s`,
    `fps`, `seed`, `json` on `args` (see `app.commands.table`)."""
    try:
        duration_s = _positive(float(args.duration_s), "--duration-s")
        fps = _positive(float(args.fps), "--fps")
    except ValueError as exc:
        raise ResearchError(str(exc)) from None
    if args.seed < 0:
        raise ResearchError(f"--seed: must be >= 0, got {args.seed}")
    clips_dir = Path(args.clips)
    if not args.no_clips and not clips_dir.is_dir():
        raise ResearchError(f"--clips: {clips_dir} is not a folder")

    rows = paper_rows()
    notes: list[str] = []
    if not args.no_runners:
        for runner in args.runners or RUNNERS:
            rows.append(runner_row(runner, duration_s=duration_s, fps=fps, seed=args.seed))
    if not args.no_clips:
        clip_list = clip_rows(clips_dir, duration_s=duration_s, fps=fps)
        if not clip_list:
            notes.append(f"no .bvh clips in {clips_dir}")
        rows.extend(clip_list)

    if args.json:
        print(rows_to_json(rows), end="")
    else:
        print(format_table(rows))
        print(
            f"\nMeasured on the unperturbed motion at {fps:g} fps over {duration_s:g} s "
            f"(runners: seed {args.seed}, after the warm-up; clips: looped), full gait cycles only."
        )
        for note in notes:
            print(f"note: {note}")
    return 0
