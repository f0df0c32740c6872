"""Figures of a simulated runner: the paper's Fig. 4 (zxy Euler angles of the right shoulder over a
few strides), the joint-range comparison with the CMU running clips, and the runner's mean gait
cycle over the clips' band; runner and clips by one kinematic cycle rule (simulation.mocap.cycles).

`main(args)` serves `stridelab figures runner --runner R --out DIR`.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from research.errors import ResearchError
from simulation.core.motion import Motion
from simulation.core.paths import mocap_dir
from simulation.mocap.clips import load_clips
from simulation.runner.simulate import SimulationError, simulate

REPO = Path(__file__).resolve().parents[1]
CLIPS_DIR = mocap_dir()
RANGE_DOFS = ("hip_y", "knee_y", "shoulder_y", "elbow_y")
FIG4_SECONDS = 2.0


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


def clip_cycle_ranges(folder: Path = CLIPS_DIR) -> dict[str, np.ndarray]:
    """Per joint kind (RANGE_DOFS), each clip's per-cycle range (rad, left and right averaged)
    by the kinematic cycle rule of `simulation.mocap.cycles` (every clip has one whole cycle)."""
    from research.clip_reference import clip_cycles
    from simulation.runner.reference import REFERENCE_JOINTS

    cycles = clip_cycles(load_clips(folder))
    out = {}
    for kind in RANGE_DOFS:
        joint, axis = kind.split("_")
        cols = [REFERENCE_JOINTS.index(f"{joint}_{s}_{axis}") for s in "lr"]
        out[kind] = cycles.range_rad[:, cols].mean(axis=1)
    return out


def draw_ranges(path: Path, runner_name: str, runner_rad: dict[str, float],
                clips_rad: dict[str, np.ndarray]) -> Path:  # fmt: skip
    """Bars: the clips' mean per-cycle range with their min-max, beside the runner's."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.arange(len(RANGE_DOFS))
    n_clips = len(next(iter(clips_rad.values())))
    mean = np.degrees([float(np.mean(clips_rad[k])) for k in RANGE_DOFS])
    lo = np.degrees([float(np.min(clips_rad[k])) for k in RANGE_DOFS])
    hi = np.degrees([float(np.max(clips_rad[k])) for k in RANGE_DOFS])
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.bar(x - 0.2, mean, 0.4, label=f"CMU clips (mean of {n_clips}, min-max)", color="0.6")
    ax.errorbar(x - 0.2, mean, yerr=[mean - lo, hi - mean], fmt="none", ecolor="k", capsize=3)
    ax.bar(x + 0.2, np.degrees([runner_rad[k] for k in RANGE_DOFS]), 0.4, label=runner_name,
           color="tab:blue")  # fmt: skip
    ax.set_xticks(x, RANGE_DOFS)
    ax.set_ylabel("per-cycle peak-to-peak (deg)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def draw_cycles(path: Path, title: str, runner_rad: dict[str, np.ndarray],
                band_mean_rad: dict[str, np.ndarray], band_sd_rad: dict[str, np.ndarray],
                joints: tuple[str, ...]) -> Path:  # fmt: skip
    """One panel per joint: the runner's mean gait cycle over the clips' mean +- SD."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = 2
    rows = math.ceil(len(joints) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(8, 2.1 * rows), sharex=True)
    for ax, joint in zip(np.ravel(axes), joints, strict=False):
        phase = 100 * np.arange(len(band_mean_rad[joint])) / len(band_mean_rad[joint])
        m, sd = np.degrees(band_mean_rad[joint]), np.degrees(band_sd_rad[joint])
        ax.fill_between(phase, m - sd, m + sd, color="0.8", label="CMU clips, mean +- SD")
        ax.plot(phase, m, color="0.4", lw=1)
        own = np.degrees(runner_rad[joint])
        ax.plot(100 * np.arange(len(own)) / len(own), own, color="tab:blue", lw=1.5,
                label="runner")  # fmt: skip
        ax.set_title(joint, fontsize=9)
        ax.tick_params(labelsize=8)
    for ax in np.ravel(axes)[len(joints):]:
        ax.set_visible(False)
    np.ravel(axes)[0].legend(fontsize=7)
    fig.supxlabel("% of the gait cycle from right-foot touchdown", fontsize=9)
    fig.supylabel("angle (deg)", fontsize=9)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def nominal_run(runner: str, speed_m_s: float = 3.5, duration_s: float = 10.0,
                seed: int = 1):  # noqa: ANN201 - a simulation.runner.simulate.Trajectory  # fmt: skip
    return simulate(runner, duration_s=duration_s, rng=np.random.default_rng(seed),
                    command_speed_m_s=speed_m_s)  # fmt: skip


def runner_cycle_ranges(like) -> dict[str, float]:  # noqa: ANN001 - research.likeness.Likeness
    """Per joint kind (RANGE_DOFS), the runner's per-cycle range, left and right averaged."""
    return {k: float(np.mean([like.range_rad[f"{k.split('_')[0]}_{s}_y"] for s in "lr"]))
            for k in RANGE_DOFS}  # fmt: skip


def main(args: argparse.Namespace) -> int:
    from research.likeness import CURVES, clip_band, trajectory_likeness
    from simulation.mocap.cycles import CycleError

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ResearchError(f"--out: {out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    try:
        tr = nominal_run(args.runner)
    except SimulationError as exc:
        raise ResearchError(str(exc)) from None
    motion = tr.video_motion(30.0)
    if motion.n_frames < 10:
        raise ResearchError(f"runner {args.runner} fell during the warm-up: no figure to draw")
    note = " (fell)" if tr.fell else ""
    print(draw_fig4(out / f"runner-{args.runner}-fig4.png", motion,
                    f"{args.runner} runner, right shoulder zxy angles, 3.5 m/s{note}"))  # fmt: skip
    try:
        clips = clip_cycle_ranges()
        like = trajectory_likeness(tr)
    except CycleError as exc:
        raise ResearchError(f"runner {args.runner}: {exc}") from None
    except (ImportError, ValueError, OSError) as exc:
        raise ResearchError(
            f"joint-range figure needs the CMU clips in {CLIPS_DIR}: {exc}") from None
    name = f"{args.runner} runner"
    print(draw_ranges(out / f"runner-{args.runner}-ranges.png", name, runner_cycle_ranges(like),
                      clips))  # fmt: skip
    band = clip_band()
    print(draw_cycles(out / f"runner-{args.runner}-cycles.png", f"{name} over the CMU clips' band",
                      like.mean_cycle_rad, band.mean_rad, band.sd_rad, CURVES))  # fmt: skip
    return 0
