"""Reference figures of the motion-capture clips (`stridelab table mocap`).

Per clip, over its detected gait cycle as recorded (frames [s, s + P) before seam blending):
peak-to-peak ranges of hip flexion, knee flexion, shoulder y and elbow flexion (left/right mean),
step frequency (2 / cycle duration: two steps per cycle), duty factor (a foot's whole contacts'
duration over the cycle duration, mean over feet) and speed (root advance per cycle / cycle
duration, in metres from the leg-length scale of `simulation.mocap`). The last row is the mean.
These are what the simulated runners are compared against.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from simulation.core.dofs import SIDES
from simulation.mocap.clips import Clip, load_clips
from simulation.mocap.contacts import foot_contacts, runs
from simulation.mocap.convert import DEFAULT_LEG_LENGTH_M
from simulation.mocap.looping import LoopedClip, loop_clip

RANGE_DOFS: dict[str, str] = {
    "hip_y": "hip flexion",
    "knee_y": "knee flexion",
    "shoulder_y": "shoulder y",
    "elbow_y": "elbow flexion",
}


@dataclass(frozen=True)
class ClipFigures:
    clip: str
    p2p_rad: dict[str, float]  # by DOF type (RANGE_DOFS keys), left/right mean
    step_frequency_hz: float
    duty_factor: float
    speed_m_s: float
    cycle_s: float

    def row(self) -> dict[str, Any]:
        out: dict[str, Any] = {"clip": self.clip}
        for key, value in self.p2p_rad.items():
            out[f"{key}_p2p_rad"] = value
            out[f"{key}_p2p_deg"] = math.degrees(value)
        out.update(
            step_frequency_hz=self.step_frequency_hz,
            duty_factor=self.duty_factor,
            speed_m_s=self.speed_m_s,
            cycle_s=self.cycle_s,
        )
        return out


def recorded_cycle(clip: Clip, looped: LoopedClip) -> slice:
    """The frames of the detected cycle in the clip as recorded."""
    return looped.cycle.clip_frames(clip.frame_rate_hz)


def duty_factor(clip: Clip, cycle_s: float) -> float:
    """Mean over whole foot contacts (not cut by the record's ends) of contact time / cycle time."""
    contacts = foot_contacts(clip.points_fk(), clip.frame_rate_hz)
    fractions = []
    for s in SIDES:
        n = contacts[s].shape[0]
        for a, b in runs(contacts[s]):
            if a > 0 and b < n:
                fractions.append((b - a) / clip.frame_rate_hz / cycle_s)
    return float(np.mean(fractions)) if fractions else float("nan")


def clip_figures(clip: Clip, looped: LoopedClip | None = None) -> ClipFigures:
    looped = looped or loop_clip(clip, 2.0, clip.frame_rate_hz)
    frames = recorded_cycle(clip, looped)
    p2p = {}
    for key in RANGE_DOFS:
        joint, axis = key.split("_")
        p2p[key] = float(
            np.mean([np.ptp(clip.motion.dof(f"{joint}_{s}_{axis}")[frames]) for s in SIDES])
        )
    return ClipFigures(
        clip=clip.name,
        p2p_rad=p2p,
        step_frequency_hz=2.0 / looped.cycle_s,
        duty_factor=duty_factor(clip, looped.cycle_s),
        speed_m_s=looped.speed_m_s,
        cycle_s=looped.cycle_s,
    )


def mean_row(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    keys = [k for k in rows[0] if k != "clip"]
    return {"clip": "mean", **{k: float(np.nanmean([r[k] for r in rows])) for k in keys}}


def sd_row(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    keys = [k for k in rows[0] if k != "clip"]
    return {"clip": "sd", **{k: float(np.nanstd([r[k] for r in rows], ddof=1)) for k in keys}}


def reference_rows(clips: Sequence[Clip]) -> list[dict[str, Any]]:
    """One row per clip, then the mean and standard deviation over the clips."""
    rows = [clip_figures(c).row() for c in clips]
    return rows + [mean_row(rows), sd_row(rows)]


COLUMNS = (
    ("clip", "clip", "{}"),
    ("hip_y_p2p_deg", "hip flex p2p (deg)", "{:.1f}"),
    ("knee_y_p2p_deg", "knee flex p2p (deg)", "{:.1f}"),
    ("shoulder_y_p2p_deg", "shoulder y p2p (deg)", "{:.1f}"),
    ("elbow_y_p2p_deg", "elbow p2p (deg)", "{:.1f}"),
    ("step_frequency_hz", "step freq (Hz)", "{:.2f}"),
    ("duty_factor", "duty factor", "{:.3f}"),
    ("speed_m_s", "speed (m/s)", "{:.2f}"),
)


def format_table(rows: Sequence[dict[str, Any]], markdown: bool = False) -> str:
    headers = [h for _, h, _ in COLUMNS]
    cells = [[fmt.format(r[k]) for k, _, fmt in COLUMNS] for r in rows]
    if markdown:
        lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
        lines += ["| " + " | ".join(c) + " |" for c in cells]
        return "\n".join(lines) + "\n"
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(headers)]
    lines = ["  ".join(h.rjust(w) for h, w in zip(headers, widths, strict=True))]
    lines += ["  ".join(c.rjust(w) for c, w in zip(row, widths, strict=True)) for row in cells]
    return "\n".join(lines) + "\n"


def main(args: Any) -> int:
    """`stridelab table mocap --clips FOLDER [--json]`: print the reference table."""
    folder = Path(args.clips)
    leg = float(getattr(args, "leg_length_m", None) or DEFAULT_LEG_LENGTH_M)
    clips = load_clips(folder, leg_length_m=leg)
    rows = reference_rows(clips)
    if getattr(args, "json", False):
        print(json.dumps(rows, indent=2))
    else:
        print(f"Motion-capture reference figures: {len(clips)} clips from {folder}")
        print(f"(lengths scaled from a leg length of {leg:.3f} m)")
        print(format_table(rows), end="")
    return 0
