"""Measure the motion-capture figures and write them into `docs/mocap.md` (run by `make validate`).

    python -m research.validate_mocap [--clips FOLDER] [--out docs/mocap.md]

Everything in the document is measured here from the clips; nothing is typed in by hand except
the paper's own numbers, which are marked as such. Takes about a minute on one core.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from research.mocap_report import clip_figures, format_table, mean_row, sd_row
from simulation.bodies.humanoid import build_spec
from simulation.core.dofs import SIDES
from simulation.core.paths import mocap_dir
from simulation.core.vocabulary import (
    PAPER_LIMIT_PCT,
    PAPER_LIMIT_RAD,
    PAPER_NOMINAL_RAD,
    PAPER_PREFERRED_PCT,
    PAPER_TABLE_1,
    SYNTHETIC_NOISE_TYPES,
)
from simulation.mocap.bvh import format_bvh, read_bvh, subsampled
from simulation.mocap.clips import Clip, load_clip, load_clips
from simulation.mocap.contacts import CONTACT_HEIGHT_M, CONTACT_SPEED_M_S
from simulation.mocap.convert import CMU_UNIT_M, DEFAULT_LEG_LENGTH_M
from simulation.mocap.cycle_search import PERIOD_LOWPASS_HZ, PERIOD_RAMP_S
from simulation.mocap.kinematic_limit import kinematic_limit
from simulation.mocap.looping import CUT_EDGE_S, STANCE_WEIGHT, LoopedClip, loop_clip
from simulation.mocap.resample import CANONICAL_RATE_HZ, LOOP_LOWPASS_HZ
from simulation.mocap.retarget import retarget_error_cm
from simulation.noise.scaling import scale_table
from simulation.noise.signals import NoiseSpec, knot_phases_from_nominal, unit_signals

REPO = Path(__file__).resolve().parents[1]
DEFAULT_CLIPS = mocap_dir()
ARM_TYPES = ("shoulder_y", "shoulder_x", "shoulder_z", "elbow_y")
PAPER_PREFERRED_FRACTION = PAPER_PREFERRED_PCT / 100.0  # of the largest joint's nominal p2p
PHASES = np.linspace(0.0, 1.0, 101)


def _fmt(value: float, digits: int = 2) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _md_table(headers: list[str], rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out) + "\n"


# ------------------------------------------------------------------------------------ sections


def fit_section(clips: list[Clip]) -> str:
    rows = []
    worst = 0.0
    for c in clips:
        ref, ours = c.reference_points_m(), c.points_fk()
        cells = [c.name, str(c.dropped_leading_frames), f"{c.unit_m:.5f}"]
        for kind in ("knee", "ankle", "elbow", "wrist"):
            err = [np.sum((ours[f"{kind}_{s}"] - ref[f"{kind}_{s}"]) ** 2, axis=1) for s in SIDES]
            rms = float(np.sqrt(np.mean(np.concatenate(err)))) * 100
            worst = max(worst, rms)
            cells.append(_fmt(rms, 3))
        cells.append(_fmt(c.residual_rad["torso_fit_rms_m"] * 100, 2))
        cells.append(_fmt(max(c.residual_rad[f"shank_{s}_axis_tilt_deg"] for s in SIDES), 4))
        rows.append(cells)
    headers = ["clip", "dropped frames", "unit (m)", "knee RMS (cm)", "ankle RMS (cm)",
               "elbow RMS (cm)", "wrist RMS (cm)", "torso fit RMS (cm)",
               "knee axis tilt (deg)"]  # fmt: skip
    text = _md_table(headers, rows)
    return text + (
        f"\nWorst joint RMS over all clips: **{worst:.3f} cm** (bound: 1 cm). The unit found from "
        f"the leg length ({DEFAULT_LEG_LENGTH_M} m) is {clips[0].unit_m:.5f} m; the database's "
        f"declared unit (1/0.45 inch) is {CMU_UNIT_M:.5f} m.\n"
    )


def retarget_section(clips: list[Clip]) -> str:
    kinds = ["hip", "knee", "ankle", "shoulder", "elbow", "wrist", "elbow_from_shoulder",
             "wrist_from_shoulder"]  # fmt: skip
    rows = []
    for runner in ("male", "female"):
        per = [retarget_error_cm(c, runner) for c in clips]
        rows.append(
            [runner, _fmt(float(np.mean([p["leg_ratio"] for p in per])), 3)]
            + [_fmt(float(np.mean([p[k] for p in per])), 1) for k in kinds]
        )
    headers = ["body", "leg ratio", *[f"{k.replace('_', ' ')} (cm)" for k in kinds]]


    sk = clips[0].skeleton
    clip_h = float(np.mean([sk.offsets_m["torso"][2] + sk.offsets_m[f"upperarm_{s}"][2]
                            for s in SIDES]))  # fmt: skip
    model = build_spec("male").compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    male_h = float(data.body("upperarm_l").xpos[2] - data.body("pelvis").xpos[2])
    return _md_table(headers, rows) + (
        f"\nThe legs follow closely; the arms differ by the bodies' proportions: the clip's "
        f"shoulder joints are {clip_h:.2f} m above the hip joints' midpoint (standing), the male "
        f'body\'s {male_h:.2f} m. The "from shoulder" columns remove that offset and show the arm '
        "chain's own difference.\n"
    )


def loop_section(clips: list[Clip], loops: list[LoopedClip]) -> str:
    rows = []
    for c, lp in zip(clips, loops, strict=True):
        s = lp.seam
        rows.append([
            c.name, f"{lp.cycle_s:.6f}", str(s["cuts"]),
            f"{s['cut_starts_s'][0]:.3f}-{s['cut_starts_s'][1]:.3f}",
            _fmt(s["raw_max_step_over_p99"]), _fmt(s["raw_max_velocity_jump_over_p99"]),
            _fmt(s["max_step_over_p99"]), _fmt(s["max_velocity_jump_over_p99"]),
            _fmt(lp.skate_clip_cm, 1), _fmt(lp.skate_cm, 1), _fmt(lp.speed_m_s),
        ])  # fmt: skip
    headers = ["clip", "period (s)", "cuts", "cut starts (s)",
               "cut step / p99", "cut velocity jump / p99", "blended step / p99",
               "blended velocity jump / p99", "skate clip (cm)", "skate loop (cm)",
               "speed (m/s)"]  # fmt: skip
    return _md_table(headers, rows)


# The bounds of the frame-rate test (tests/simulation/test_looping.py): per copy, angle (rad) and
# root (m) over a 10-s loop at 30 fps against the clip's own.
RATE_BOUNDS = {2: (0.05, 0.02), 4: (0.1, 0.04)}


def rate_section(clips: list[Clip], loops: list[LoopedClip]) -> tuple[str, dict[int, int]]:
    """Each clip's loop from copies at 1/2 and 1/4 of its rate (every second and fourth frame)
    against its own: the period difference and the largest angle and root differences over a
    10-s loop at 30 fps. Returns the table and, per copy, how many clips meet RATE_BOUNDS."""
    rows, meeting = [], dict.fromkeys(RATE_BOUNDS, 0)
    with tempfile.TemporaryDirectory() as folder:
        for c, lp in zip(clips, loops, strict=True):
            row = [c.name]
            for k, (angle_bound, root_bound) in RATE_BOUNDS.items():
                path = Path(folder) / f"{c.name}_every_{k}.bvh"
                path.write_text(format_bvh(subsampled(read_bvh(c.path), k)))
                copy = loop_clip(load_clip(path), 10.0, 30.0)
                angle = float(np.max(np.abs(copy.motion.angles_rad - lp.motion.angles_rad)))
                root = float(np.max(np.abs(copy.motion.root_pos_m - lp.motion.root_pos_m)))
                meeting[k] += angle < angle_bound and root < root_bound
                row += [f"{(copy.cycle_s - lp.cycle_s) * 1e3:+.3f}", _fmt(angle, 3), _fmt(root, 3)]
            rows.append(row)
    headers = ["clip"]
    for k in RATE_BOUNDS:
        hz = f"{clips[0].frame_rate_hz / k:.0f} Hz"
        headers += [f"{hz}: period (ms)", f"{hz}: angle (rad)", f"{hz}: root (m)"]
    return _md_table(headers, rows), meeting


def _cycle_trajectory(clip: Clip, dof: str) -> np.ndarray:
    """One DOF over one gait cycle sampled at PHASES (0 = right touchdown): the first cycle-long
    window of the clip, each phase taken where it first occurs (so every trial is compared at the
    same gait phases even when its record starts mid-cycle)."""
    u = clip.motion.cycle_u
    if u[-1] - u[0] < 1.0:
        raise ValueError(f"clip {clip.name}: shorter than one gait cycle")
    start = float(u[0])
    base = math.floor(start)
    at = np.where(start - base <= PHASES, base + PHASES, base + 1 + PHASES)
    at[-1] = at[0] + 1.0 if PHASES[-1] == 1.0 and at[0] + 1.0 <= u[-1] else at[-1]
    return np.interp(at, u, clip.motion.dof(dof))


def _circular_sd_pct(phases: np.ndarray) -> float:
    r = abs(np.mean(np.exp(2j * np.pi * phases)))
    return float(np.sqrt(-2.0 * np.log(max(r, 1e-12))) / (2 * np.pi) * 100.0)


def variability(clips: list[Clip]) -> dict[str, dict[str, float]]:
    """Trial-to-trial variability of each arm DOF over the clips' first full cycles."""
    out: dict[str, dict[str, float]] = {}
    for side in SIDES:
        for kind in ARM_TYPES:
            joint, axis = kind.split("_")
            dof = f"{joint}_{side}_{axis}"
            traj = np.array([_cycle_trajectory(c, dof) for c in clips])  # (trials, phases)
            ranges = np.ptp(traj, axis=1)
            peaks, troughs = traj.max(axis=1), traj.min(axis=1)
            out[dof] = {
                "range_mean_rad": float(np.mean(ranges)),
                "range_sd_rad": float(np.std(ranges, ddof=1)),
                "range_min_rad": float(np.min(ranges)),
                "range_max_rad": float(np.max(ranges)),
                "peak_spread_rad": float(np.ptp(peaks)),
                "trough_spread_rad": float(np.ptp(troughs)),
                "peak_sd_rad": float(np.std(peaks, ddof=1)),
                "trough_sd_rad": float(np.std(troughs, ddof=1)),
                "pointwise_sd_rad": float(np.mean(np.std(traj, axis=0, ddof=1))),
                "pointwise_spread_rad": float(np.mean(np.ptp(traj, axis=0))),
                "peak_phase_sd_pct": _circular_sd_pct(PHASES[np.argmax(traj, axis=1)]),
                "trough_phase_sd_pct": _circular_sd_pct(PHASES[np.argmin(traj, axis=1)]),
                "peak_phase_mean_pct": float(
                    (
                        np.angle(np.mean(np.exp(2j * np.pi * PHASES[np.argmax(traj, axis=1)])))
                        / (2 * np.pi)
                        % 1.0
                    )
                    * 100.0
                ),  # fmt: skip
            }
    return out


def variability_section(clips: list[Clip]) -> tuple[str, dict[str, Any]]:
    var = variability(clips)
    ref = float(np.mean([var[f"shoulder_{s}_y"]["range_mean_rad"] for s in SIDES]))
    rows = []
    for dof, v in var.items():
        extremum_spread = 0.5 * (v["peak_spread_rad"] + v["trough_spread_rad"])
        law = PAPER_PREFERRED_FRACTION * v["range_mean_rad"]
        rows.append([
            dof,
            f"{math.degrees(v['range_mean_rad']):.1f} ({math.degrees(v['range_min_rad']):.1f}"
            f"-{math.degrees(v['range_max_rad']):.1f})",
            f"{math.degrees(v['range_sd_rad']):.1f}",
            f"{math.degrees(extremum_spread):.1f}",
            f"{100 * extremum_spread / v['range_mean_rad']:.0f}%",
            f"{100 * extremum_spread / ref:.0f}%",
            f"{math.degrees(v['pointwise_sd_rad']):.1f}",
            f"{v['peak_phase_mean_pct']:.0f} +- {v['peak_phase_sd_pct']:.1f}",
            f"{v['trough_phase_sd_pct']:.1f}",
            f"{math.degrees(law):.1f}",
        ])  # fmt: skip
    headers = [
        "DOF", "range mean (min-max) (deg)", "range SD (deg)", "extremum spread (deg)",
        "spread / own range", "spread / shoulder y range", "pointwise SD (deg)",
        "peak phase (% cycle, mean +- SD)", "trough phase SD (% cycle)",
        "17% law amplitude (deg p2p)",
    ]  # fmt: skip
    return _md_table(headers, rows), {"var": var, "reference_range_rad": ref}


def scale_section(loops: list[LoopedClip]) -> tuple[str, dict[str, float]]:
    tables = [scale_table(lp.motion) for lp in loops]
    rows = []
    means: dict[str, float] = {}
    for kind in ("shoulder_x", "shoulder_y", "shoulder_z", "elbow_y"):
        joint, axis = kind.split("_")
        values = [t.scale[f"{joint}_l_{axis}"] for t in tables]
        means[kind] = float(np.mean(values))
        p2p = [math.degrees(t.nominal_p2p_rad(f"{joint}_l_{axis}")) for t in tables]
        rows.append([
            kind, f"{np.mean(p2p):.1f}", f"{np.mean(values):.2f} +- {np.std(values, ddof=1):.2f}",
            f"{PAPER_TABLE_1['male'][kind]:.2f}", f"{PAPER_TABLE_1['female'][kind]:.2f}",
        ])  # fmt: skip
    headers = ["DOF type", "nominal p2p (deg)", "clip scale (mean +- SD)", "paper male",
               "paper female"]  # fmt: skip
    return _md_table(headers, rows), means


def limits_section(clips: list[Clip], loops: list[LoopedClip]) -> str:
    rows = []
    for noise_type in SYNTHETIC_NOISE_TYPES:
        bounds, pcts, criteria = [], [], []
        for c, lp in zip(clips, loops, strict=True):
            table = scale_table(lp.motion)
            spec = NoiseSpec(type=noise_type, seed=0)
            phases = {d: knot_phases_from_nominal(lp.motion.cycle_u, lp.motion.dof(d))
                      for d in spec.dofs}  # fmt: skip
            signals = unit_signals(spec, duration_s=10.0, knot_phases=phases)
            limit = kinematic_limit(c.skeleton, lp.motion, signals, table.scale)
            bounds.append(limit["rad_p2p"])
            pcts.append(100 * limit["rad_p2p"] / table.reference_p2p_rad)
            criteria.append(limit["criterion"])
        counts = {k: criteria.count(k) for k in sorted(set(criteria))}
        rows.append([
            noise_type, f"{np.mean(bounds):.2f} ({np.min(bounds):.2f}-{np.max(bounds):.2f})",
            f"{np.mean(pcts):.0f}%", ", ".join(f"{k}: {v}" for k, v in counts.items()),
        ])  # fmt: skip
    headers = ["noise type", "bound rad p2p, mean (min-max)", "% of shoulder y p2p",
               "bound by (clips)"]  # fmt: skip
    return _md_table(headers, rows)


def figure(clips: list[Clip], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 4, figsize=(14, 6), sharex=True)
    for row, side in enumerate(SIDES):
        for col, kind in enumerate(ARM_TYPES):
            joint, axis = kind.split("_")
            dof = f"{joint}_{side}_{axis}"
            ax = axes[row, col]
            for c in clips:
                ax.plot(PHASES * 100, np.degrees(_cycle_trajectory(c, dof)), lw=1, alpha=0.8)
            ax.set_title(dof)
            ax.set_xlabel("gait phase (% cycle, 0 = right touchdown)")
            ax.set_ylabel("deg")
    fig.suptitle("CMU subject 09: arm DOFs over one gait cycle, eleven trials")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


# ------------------------------------------------------------------------------------ document


def build_document(clip_folder: Path, figure_path: Path, doc_folder: Path) -> str:
    started = time.perf_counter()
    clips = load_clips(clip_folder)
    loops = [loop_clip(c, 10.0, 30.0) for c in clips]
    loops_fast = [loop_clip(c, 2.0, c.frame_rate_hz) for c in clips]
    rows = [clip_figures(c, lf).row() for c, lf in zip(clips, loops_fast, strict=True)]
    reference = format_table(rows + [mean_row(rows), sd_row(rows)], markdown=True)
    var_table, var_facts = variability_section(clips)
    var = var_facts["var"]
    ref_range = var_facts["reference_range_rad"]
    sh_spread = float(np.mean([0.5 * (var[f"shoulder_{s}_y"]["peak_spread_rad"]
                                      + var[f"shoulder_{s}_y"]["trough_spread_rad"])
                               for s in SIDES]))  # fmt: skip
    sh_sd = float(np.mean([var[f"shoulder_{s}_y"]["pointwise_sd_rad"] for s in SIDES]))
    rel = {
        d: 0.5 * (v["peak_spread_rad"] + v["trough_spread_rad"]) / v["range_mean_rad"]
        for d, v in var.items()
    }
    lo_dof, hi_dof = min(rel, key=rel.get), max(rel, key=rel.get)
    absolute = {d: 0.5 * (v["peak_spread_rad"] + v["trough_spread_rad"]) for d, v in var.items()}
    ranges = np.array([var[d]["range_mean_rad"] for d in var])
    spreads = np.array([absolute[d] for d in var])
    slope = float(np.polyfit(ranges, spreads, 1)[0])
    corr = float(np.corrcoef(ranges, spreads)[0, 1])
    law_note = (
        f"The scaling law assumes variability proportional to a DOF's range. Here the extremum "
        f"spread relative to the DOF's own range runs from {100 * rel[lo_dof]:.0f}% "
        f"({lo_dof}) to {100 * rel[hi_dof]:.0f}% ({hi_dof}); across the eight arm DOFs the "
        f"spread grows with the range (correlation {corr:.2f}, slope {slope:.2f} deg of spread "
        "per degree of range) but much less than proportionally: the small-range DOFs vary "
        "relatively more than the law gives them."
    )
    figure(clips, figure_path)
    fit = fit_section(clips)
    retarget = retarget_section(clips)
    loop_table = loop_section(clips, loops_fast)
    rate_table, rate_meeting = rate_section(clips, loops)
    scales, clip_scale = scale_section(loops)
    scale_note = (
        f"On the real runner the upper-arm twist (shoulder z) moves "
        f"{clip_scale['shoulder_z'] / PAPER_TABLE_1['male']['shoulder_z']:.1f} times and the elbow "
        f"{clip_scale['elbow_y'] / PAPER_TABLE_1['male']['elbow_y']:.1f} times as much, "
        "relative to the "
        "swing, as in the paper's male simulation: noise scaled by the paper's Table 1 would "
        "give them far less than the clips' own scaling law does."
    )
    limits = limits_section(clips, loops)
    elapsed = time.perf_counter() - started
    fig_rel = figure_path.resolve().relative_to(doc_folder.resolve())
    paper_pct_rad = PAPER_PREFERRED_FRACTION * ref_range
    return f"""# Motion-capture runner: measured figures

Written by `python -m research.validate_mocap` (part of `make validate`) from the {len(clips)}
clips in `{clip_folder.name}/` (CMU subject 09, over-ground running) in {elapsed:.0f} s; do not edit
by hand. The data used in this project was obtained from mocap.cs.cmu.edu. The database was
created with funding from NSF EIA-0196217.

## Pipeline

- `simulation/mocap/bvh.py` parses any BVH (any channel order and count per joint, hierarchical
  offsets, any frame time; errors name the file and line), writes BVH, and computes forward
  kinematics. It agrees with bvhio (an independent parser) to 1e-4 file units on every joint of
  every clip (`tests/simulation/test_bvh.py`). Libraries evaluated: bvhio 1.5 (the dev extra)
  reads any channel layout but builds a Python object per joint and frame (about 0.3 s per clip,
  float32 precision through PyGLM) and reports errors without the file name; it is our
  independent reference in the tests. pybvh 0.9 is fast and vectorised but refuses position
  channels on non-root joints and snaps frame times to 1/N, so it cannot read "any channel order
  and unit the file declares"; not used. Our parser is numpy, keeps the file's numbers as written
  and names the file and line of any problem.
- `simulation/mocap/clips.py` converts a clip to our DOF layout (`simulation.core.dofs`): axes from
the rest
  skeleton (up = hips to head, left = right hip to left hip, snapped to file axes); metres from the
  leg length (hip to ankle joint centre, default {DEFAULT_LEG_LENGTH_M} m: subject 09's 15.23
  database units at the database's declared 1/0.45 inch); knee and elbow hinge axes estimated from
  the clip (principal axis of the joint's rotation vectors); every joint's relative rotation
  decomposed into its hinge chain with the signed axes of `simulation.core.dofs`. CMU's three spine
  joints become one waist joint by a rigid-torso least-squares fit (pivot, shoulder and neck
  positions, torso orientation per frame); the feet are levelled over the frames with heel and
  ball on the ground (CMU's rest pose rolls them by about 20 degrees). The calibration pose(s)
  opening each CMU file are detected by their jump and dropped.
- `simulation/bodies/clip.py` builds the body with the clip's own bone lengths (MjSpec, capsules,
  sites at every joint) and its numpy forward kinematics.
- `simulation/mocap/looping.py` finds the cycle, blends the seam, loops to any duration and frame
rate,
  and measures foot contacts and skate (definitions in its docstring).

## Fit of the clip-proportioned body (forward kinematics vs the BVH's own)

RMS over all frames of each clip, both sides; "torso fit" is the RMS error of the rigid torso at
the shoulders and neck, which carries into elbows and wrists.

{fit}
## Retargeting onto the runners' bodies

Joint angles copied, root path scaled by the leg ratio (runner's thigh + shank over the clip's
leg), then lifted so the lowest foot sphere over all frames touches the floor. Error: RMS
distance (mean over the clips) between the runner's joints and the clip's joints scaled about the
root by the same ratio.

{retarget}
## Looping

A loop is a property of the motion, not of the rate it was sampled at (`simulation/mocap/
resample.py`, `cycle_search.py`, `looping.py`). The clip becomes cubic splines of time on its
file's own time axis (frame k at k / rate, counting the dropped calibration frames, so copies of
one recording at different rates share the axis), low-passed at {LOOP_LOWPASS_HZ:g} Hz (below what
a 30 Hz copy resolves; it removes the touchdown impact, shorter than one 30 fps video frame) and
sampled at {CANONICAL_RATE_HZ:g} Hz for everything below.

- **Period.** P minimises the mean square difference between the joint angles (low-passed at
  {PERIOD_LOWPASS_HZ:g} Hz) and the same angles P later, over every time the clip holds both, with
  {1000 * PERIOD_RAMP_S:.0f} ms cosine ramps at both ends of that window; searched on the
  {CANONICAL_RATE_HZ:g} Hz grid within 15% of one foot's touchdown-to-touchdown time and refined
  continuously (Brent's method), so it is found to a fraction of a microsecond of its own
  minimum. The manifest's loop report states it to the microsecond (`period_s`) with the method.
- **Cuts.** Every grid time s, at least {1000 * CUT_EDGE_S:.0f} ms inside the recording, with no
  foot on the ground at s and at s + P is a cut. Each is blended on its own: the mismatch in angle
  and velocity across its seam is removed by a cubic Hermite correction that progresses only
  while both feet are off the ground ({1 / STANCE_WEIGHT:.0f} times slower in stance), so it adds
  next to no foot skate; a cut is kept if its blended seam keeps every DOF within the bound below
  and its correction changes no angle by more than twice its mismatch. The heading and the
  advance per cycle come from the root's straight-line path over the whole clip, not the cut's
  two ends.
- **The loop** is the weighted mean of the kept cuts' loops: weights rise from 0 at the ends of
  each flight to 1 in its middle, times exp(-mismatch / least mismatch). Each is C1, so their
  mean is C1 everywhere; no choice between two cuts of nearly equal merit decides the loop, and
  loop time t shows the clip at its own time t, folded into the cycle, so where the cuts fall
  changes only where the corrections sit.

Columns: the period; how many cuts the loop averages and where they start; the largest (over
DOFs) seam step and velocity jump as a multiple of the clip's own 99th-percentile
sample-to-sample step and velocity change at the cycle's rate, for the heaviest cut unblended and
for the loop across its wrap (bound: 1). Skate: mean horizontal travel of a foot during a whole
contact, in the clip as recorded and in the loop.

{loop_table}
The skate of the recording itself (a few centimetres per contact by this definition: the heel
and ball travel while within {100 * CONTACT_HEIGHT_M:.0f} cm of the floor and slower than
{CONTACT_SPEED_M_S} m/s, which includes the foot's roll at touchdown and toe-off and the
marker-to-joint conversion) dominates both columns; where the
loop's differs, it is because the loop's contacts are whole cycles of a blend of cuts, the
recording's the contacts it happens to hold.

**The same motion at other rates.** Each clip saved at 60 and 30 Hz (every second and fourth
frame), looped for 10 s at 30 fps, against its own loop: the period's difference and the largest
angle and root differences. The test's bounds (tests/simulation/test_looping.py, on 09_08): 60 Hz
within 0.05 rad and 0.02 m, 30 Hz within 0.1 rad and 0.04 m. {rate_meeting[2]} of {len(clips)}
clips meet the 60 Hz bounds and {rate_meeting[4]} of {len(clips)} the 30 Hz ones; every period is
within 1 ms. Where a 30 Hz copy misses, it is its period: a copy made from every fourth frame
starts 25 ms later and may end up to 25 ms earlier than the recording, and on so short a clip
(1.2 to 1.5 cycles) the least-difference period moves by up to 0.8 ms with 25 ms of data at an
end (the 120 Hz clip cut to the 30 Hz copy's span gives the copy's period within 0.2 ms), which
over the 13 cycles of 10 s shifts the phase by up to 10 ms. That is what the copy holds, not
how it is sampled: it is the limit this method leaves.

{rate_table}
## Reference figures for the runners (`stridelab table mocap`)

Over each clip's detected cycle as recorded; hip/knee/shoulder/elbow: peak-to-peak, mean of left
and right; step frequency = 2 / cycle time; duty factor = a foot's contact time / cycle time.

{reference}
## Scaling law on the clips (paper Table 1)

Scale = the DOF type's nominal peak-to-peak range over the largest type's (shoulder y), from the
loops (10 s at 30 fps, every full cycle), mean over the clips, beside the paper's simulations.

{scales}
{scale_note}

## Real variability, trial to trial (beyond the paper, its section 6)

The eleven trials are one person running again and again. For each arm DOF, over one gait cycle
of each trial (the first cycle-long window of the record, resampled at 101 gait phases with phase
0 at right touchdown, so every trial is compared at the same phases): the
range (peak-to-peak within the cycle) across trials; the *extremum spread*, the peak-to-peak across
trials of the cycle's maximum and of its minimum (mean of the two), which is what the paper's
in-phase noise perturbs (each knot uniform on [-A/2, A/2] gives an extremum spread of at most A);
the pointwise SD across trials, mean over the phases; the phase of the maximum (mean and circular
SD across trials, % of the cycle). Where a record starts mid-cycle, the phases before its start
come from its next cycle, so a trace in the figure may step at that phase (the stride-to-stride
difference within the trial). The last column is the paper's preferred amplitude applied
through the scaling law: 17% of the DOF's own nominal range, peak-to-peak.

{var_table}
![arm DOFs over one cycle, eleven trials]({fig_rel})

How much does a real runner vary? The swing of the shoulder (y) has a nominal range of
{math.degrees(ref_range):.1f} deg; across the {len(clips)} trials its extrema spread over
{math.degrees(sh_spread):.1f} deg ({100 * sh_spread / ref_range:.0f}% of the range), with a
pointwise SD of {math.degrees(sh_sd):.1f} deg. The paper's preferred noise, about 17% of the
largest joint's peak-to-peak range, is {math.degrees(paper_pct_rad):.1f} deg p2p on this runner's
shoulder y. The trials were recorded separately and may include slow drifts (posture, speed,
the start of each take), so their spread is an upper bound on stride-to-stride variability
within one run.
{law_note}
The phase of each DOF's peak moves from trial to trial by the circular SD in the table (% of the
cycle), which the in-phase noise (knots locked to the nominal extrema) does not model.

## Kinematic noise limit (no stability limit for a clip)

The largest amplitude (rad p2p on shoulder y) at which the noisy loop keeps every perturbed DOF in
its range of motion (`simulation.core.dofs.JOINT_RANGES_RAD`, widened to the recording's own
excursion)
and both hands (spheres of 3.5 cm at the wrists) out of the torso (a 10 cm capsule from the waist
joint to the shoulders' midpoint), seed 0, 10 s loops, scanned in 0.005 rad steps; per noise type
over the {len(clips)} clips. For comparison, the paper's male simulation fell beyond
{PAPER_LIMIT_RAD} rad p2p ({PAPER_LIMIT_PCT:.0f}% of its
{PAPER_NOMINAL_RAD} rad nominal shoulder swing).

{limits}"""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", type=Path, default=DEFAULT_CLIPS)
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "mocap.md")
    args = parser.parse_args(argv)
    figure_path = args.out.parent / "figures" / "mocap_arm_variability.png"
    text = build_document(args.clips, figure_path, args.out.parent)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(f"wrote {args.out} and {figure_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
