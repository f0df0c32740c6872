"""Figures of a simulated runner: the paper's Fig. 4 (zxy Euler angles of the right shoulder over a
few strides) and the joint-range comparison with the CMU running clips.

`main(args)` serves `stridelab figures runner --runner R --out DIR`.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from research.errors import ResearchError
from simulation.core.motion import Motion
from simulation.core.paths import mocap_dir
from simulation.mocap.clips import load_clips
from simulation.runner.gait import per_cycle_p2p
from simulation.runner.simulate import SimulationError, simulate

REPO = Path(__file__).resolve().parents[1]
CLIPS_DIR = mocap_dir()
RANGE_DOFS = ("hip_y", "knee_y", "shoulder_y", "elbow_y")
FIG4_SECONDS = 2.0


@dataclass(frozen=True)
class RangeRow:
    """Mean per-cycle peak-to-peak (rad) of each DOF type (left and right averaged)."""
    name: str
    p2p_rad: dict[str, float]
    cycle_s: float


def motion_ranges(name: str, motion: Motion) -> RangeRow:
    p2p = {}
    for kind in RANGE_DOFS:
        joint, axis = kind.split("_")
        values = [per_cycle_p2p(motion.dof(f"{joint}_{s}_{axis}"), motion.cycle_u) for s in "lr"]
        finite = [v for v in values if math.isfinite(v)]
        # A clip too short for one full gait cycle has no per-cycle range: NaN, left out.
        p2p[kind] = float(np.mean(finite)) if finite else math.nan
    u = motion.cycle_u
    n_cycles = u[-1] - u[0]
    cycle_s = (
        float((motion.times_s[-1] - motion.times_s[0]) / n_cycles) if n_cycles > 0 else math.nan
    )
    return RangeRow(name, p2p, cycle_s)


def clip_ranges(folder: Path = CLIPS_DIR) -> list[RangeRow]:
    """The reference: each CMU clip's joint ranges (needs the mocap module)."""
    return [motion_ranges(c.name, c.motion) for c in load_clips(folder)]


def draw_fig4(path: Path, motion: Motion, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sel = motion.times_s <= motion.times_s[0] + FIG4_SECONDS
    t = motion.times_s[sel]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for axis, style in (("z", "-"), ("x", "--"), ("y", ":")):
        ax.plot(t, np.degrees(motion.dof(f"shoulder_r_{axis}")[sel]), style,
                label=f"shoulder_r_{axis}")  # fmt: skip
    ax.set_xlabel("time (s)")
    ax.set_ylabel("angle (deg)")
    ax.set_title(title)
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def draw_ranges(path: Path, runner_row: RangeRow, clips: list[RangeRow]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.arange(len(RANGE_DOFS))
    clip_vals = np.array([[r.p2p_rad[k] for k in RANGE_DOFS] for r in clips])
    mean = np.degrees(clip_vals.mean(axis=0))
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.bar(x - 0.2, mean, 0.4, label=f"CMU clips (mean of {len(clips)})", color="0.6")
    ax.errorbar(x - 0.2, mean, yerr=[mean - np.degrees(clip_vals.min(axis=0)),
                                     np.degrees(clip_vals.max(axis=0)) - mean],
                fmt="none", ecolor="k", capsize=3)  # fmt: skip
    ax.bar(x + 0.2, np.degrees([runner_row.p2p_rad[k] for k in RANGE_DOFS]), 0.4,
           label=runner_row.name, color="tab:blue")  # fmt: skip
    ax.set_xticks(x, RANGE_DOFS)
    ax.set_ylabel("per-cycle peak-to-peak (deg)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def nominal_motion(runner: str, speed_m_s: float = 3.5, duration_s: float = 10.0,
                   seed: int = 1) -> tuple[Motion, bool]:  # fmt: skip

    tr = simulate(runner, duration_s=duration_s, rng=np.random.default_rng(seed),
                  command_speed_m_s=speed_m_s)  # fmt: skip
    return tr.video_motion(30.0), tr.fell


def main(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ResearchError(f"--out: {out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    try:
        motion, fell = nominal_motion(args.runner)
    except SimulationError as exc:
        raise ResearchError(str(exc)) from None
    if motion.n_frames < 10:
        raise ResearchError(f"runner {args.runner} fell during the warm-up: no figure to draw")
    note = " (fell)" if fell else ""
    print(draw_fig4(out / f"runner-{args.runner}-fig4.png", motion,
                    f"{args.runner} runner, right shoulder zxy angles, 3.5 m/s{note}"))  # fmt: skip
    try:
        clips = clip_ranges()
    except (ImportError, ValueError, OSError) as exc:
        raise ResearchError(
            f"joint-range figure needs the CMU clips in {CLIPS_DIR}: {exc}") from None
    row = motion_ranges(f"{args.runner} runner", motion)
    print(draw_ranges(out / f"runner-{args.runner}-ranges.png", row, clips))
    return 0
