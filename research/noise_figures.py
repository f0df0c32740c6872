"""`stridelab figures noise`: the paper's Fig. 1 and Fig. 2 drawn from our generators.

Fig. 1: a white (held at 30 Hz) and a sinusoidal unit signal, as in the paper's two panels.
Fig. 2: an in-phase (raised-cosine) perturbation of a real right-shoulder y trajectory (a motion-
capture clip, looped, or with `--runner` a simulated runner's unperturbed run), the nominal
trajectory and their sum, the desired angle the paper's control
system tracks. Matplotlib's Agg canvas through `Figure` objects: no global pyplot state.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from research.errors import ResearchError
from research.scaling_report import mocap_api
from simulation.core.dofs import ARM_NOISE_DOFS
from simulation.core.motion import Motion
from simulation.noise.scaling import full_cycles, scale_table
from simulation.noise.signals import NoiseSpec, knot_phases_from_nominal, noise_rad, unit_signals
from simulation.runner.simulate import simulate

FIG1_NAME = "noise-fig1.png"
FIG2_NAME = "noise-fig2.png"
FIG2_DOF = "shoulder_r_y"
DPI = 100


def _figure(width_in: float, height_in: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")


def draw_fig1(out_path: Path, *, seed: int, duration_s: float = 10.0) -> Path:
    """Paper Fig. 1: white noise (left) and sinusoidal noise (right), unit peak-to-peak."""
    dof = FIG2_DOF
    white = unit_signals(NoiseSpec("white", dofs=(dof,), seed=seed), duration_s=duration_s)[dof]
    sine = unit_signals(NoiseSpec("sinusoidal", dofs=(dof,), seed=seed), duration_s=duration_s)[dof]
    t = np.linspace(0.0, duration_s, int(duration_s * 600) + 1)
    fig = _figure(10.0, 3.2)
    left, right = fig.subplots(1, 2, sharey=True)
    left.plot(t, white(t), color="black", linewidth=0.8)
    left.set_title("white: uniform, redrawn at 30 Hz and held")
    right.plot(t, sine(t), color="black", linewidth=0.8)
    right.set_title("sinusoidal: a(t) sin(phi(t)), a in [0, A/2], f in [0.5, 3] Hz")
    for ax in (left, right):
        ax.set_xlabel("time (s)")
        ax.set_xlim(0.0, duration_s)
        ax.set_ylim(-0.55, 0.55)
        ax.axhline(0.0, color="0.7", linewidth=0.5)
    left.set_ylabel("noise / A (peak-to-peak amplitude)")
    fig.suptitle(f"Fig. 1 (after the paper): white and sinusoidal noise, seed {seed}")
    fig.savefig(out_path)
    return out_path


def draw_fig2(
    out_path: Path, motion: Motion, *, seed: int, amplitude_pct: float, source: str
) -> Path:
    """Paper Fig. 2: in-phase noise on the right shoulder's y rotation, the nominal trajectory and
    their sum. `amplitude_pct`: the set amplitude as % of the reference DOF's nominal range."""
    table = scale_table(motion, ARM_NOISE_DOFS)
    amplitude_rad = amplitude_pct / 100.0 * table.reference_p2p_rad
    nominal = motion.dof(FIG2_DOF)
    spec = NoiseSpec("in_phase_sine", dofs=(FIG2_DOF,), seed=seed)
    phases = {FIG2_DOF: knot_phases_from_nominal(motion.cycle_u, nominal)}
    t = motion.times_s - motion.times_s[0]
    signals = unit_signals(spec, duration_s=float(t[-1]) + 1.0, knot_phases=phases)
    perturbation = noise_rad(
        signals,
        times_s=t,
        cycle_u=motion.cycle_u,
        amplitude_rad_p2p=amplitude_rad,
        scale=table.scale,
    )[:, 0]
    knot_u, _ = signals[FIG2_DOF].knots(float(motion.cycle_u[-1]))
    knot_u = knot_u[knot_u >= motion.cycle_u[0]]
    knot_t = np.interp(knot_u, motion.cycle_u, t)

    fig = _figure(10.0, 5.2)
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(3, 2))
    top.plot(t, nominal, color="0.35", linestyle="--", linewidth=1.0, label="nominal trajectory")
    top.plot(t, perturbation, color="0.35", linestyle=":", linewidth=1.3, label="perturbation")
    top.plot(t, nominal + perturbation, color="black", linewidth=1.4, label="sum (desired angle)")
    top.axhline(0.0, color="0.8", linewidth=0.5)
    top.set_ylabel(f"{FIG2_DOF} (rad)")
    top.legend(loc="upper right", fontsize=8, ncols=3)
    # The nominal's own extrema in each full cycle: the knots must sit on them.
    for idx in full_cycles(motion.cycle_u):
        for j in (idx[np.argmax(nominal[idx])], idx[np.argmin(nominal[idx])]):
            bottom.axvline(t[j], color="0.85", linewidth=0.8)
    bottom.plot(t, perturbation, color="black", linestyle=":", linewidth=1.3)
    bottom.plot(
        knot_t,
        np.interp(knot_t, t, perturbation),
        linestyle="none",
        marker="o",
        markersize=3.5,
        color="black",
        label="knots (uniform draws)",
    )
    bottom.axhline(0.0, color="0.8", linewidth=0.5)
    bottom.set_ylabel("perturbation (rad)")
    bottom.set_xlabel("time (s)")
    bottom.set_xlim(t[0], t[-1])
    bottom.legend(loc="best", fontsize=8, title="grey lines: nominal extrema",
                  title_fontsize=8)  # fmt: skip
    scale = table.scale[FIG2_DOF]
    top.set_title(
        f"Fig. 2 (after the paper): in-phase sine noise on {FIG2_DOF} of {source}\n"
        f"amplitude {amplitude_rad:.3f} rad p2p ({amplitude_pct:g}% of the reference DOF's "
        f"{table.reference_p2p_rad:.2f} rad range) x scale {scale:.2f}, seed {seed}",
        fontsize=9,
    )
    fig.savefig(out_path)
    return out_path


def clip_motion(clip_path: Path, *, duration_s: float = 4.0) -> tuple[Motion, str]:
    """A clip looped to `duration_s` at its own frame rate, and its name."""
    load_clip, loop_clip = mocap_api()
    clip = load_clip(clip_path)
    looped = loop_clip(clip, duration_s, float(clip.frame_rate_hz))
    return looped.motion, f"clip {clip.name} (looped)"


def runner_motion(runner: str, *, seed: int, duration_s: float = 4.0) -> tuple[Motion, str]:
    """A simulated runner's unperturbed run after its warm-up, at the physics rate."""
    trajectory = simulate(runner, duration_s=duration_s, rng=np.random.default_rng(seed))
    if trajectory.fell:
        raise ValueError(
            f"the unperturbed run of runner {runner} fell at t = {trajectory.fell_at_s:.2f} s"
        )
    return trajectory.physics_motion, f"the simulated {runner} runner"


def main(args: argparse.Namespace) -> int:
    """Draw both figures into `args.out`; uses `args.clip`, `args.seed`, `args.amplitude_pct`."""
    if args.seed < 0:
        raise ResearchError(f"--seed: must be >= 0, got {args.seed}")
    if not (math.isfinite(args.amplitude_pct) and args.amplitude_pct >= 0):
        raise ResearchError(f"--amplitude-pct: must be finite and >= 0, got {args.amplitude_pct}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ResearchError(f"--out: {out} exists and is not a folder")
    runner = getattr(args, "runner", None)
    if runner is None and not Path(args.clip).is_file():
        raise ResearchError(f"--clip: {args.clip} is not a file")
    out.mkdir(parents=True, exist_ok=True)
    print(draw_fig1(out / FIG1_NAME, seed=args.seed))
    try:
        if runner is None:
            motion, source = clip_motion(Path(args.clip))
        else:
            motion, source = runner_motion(runner, seed=args.seed)
    except ImportError as exc:
        raise ResearchError(
            f"Fig. 2 needs the mocap module (load_clip, loop_clip): {exc}") from None
    except ValueError as exc:
        raise ResearchError(f"{'--clip' if runner is None else '--runner'}: {exc}") from None
    print(draw_fig2(out / FIG2_NAME, motion, seed=args.seed, amplitude_pct=args.amplitude_pct,
                    source=source))  # fmt: skip
    return 0
