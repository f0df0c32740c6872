"""A motion-capture clip: a BVH file read and converted (`simulation.mocap.convert`) into a
Motion on its own skeleton, with the gait's cycle coordinate from its foot contacts."""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from simulation.bodies.clip import ClipSkeleton, points_fk
from simulation.core.dofs import SIDES
from simulation.core.motion import Motion
from simulation.mocap.bvh import (
    Bvh,
    forward_kinematics,
    read_bvh,
)
from simulation.mocap.contacts import LoopError, clip_cycle_u, periodicity_frames
from simulation.mocap.convert import CMU_JOINTS, DEFAULT_LEG_LENGTH_M, ClipError, convert


@dataclass(frozen=True)
class Clip:
    name: str
    path: str
    sha256: str
    motion: Motion  # at the clip's frame rate, times from 0
    skeleton: ClipSkeleton
    unit_m: float
    leg_length_m: float
    frame_rate_hz: float
    dropped_leading_frames: int
    residual_rad: dict[str, float]  # RMS of what each chain could not express
    bvh: Bvh = field(repr=False)
    axes: np.ndarray = field(repr=False)  # (3, 3): our axes (rows) in file coordinates
    joints: Mapping[str, str] = field(default_factory=lambda: dict(CMU_JOINTS), repr=False)

    @property
    def bone_lengths_m(self) -> dict[str, float]:
        return self.skeleton.bone_lengths_m()

    @property
    def duration_s(self) -> float:
        return float(self.motion.times_s[-1] - self.motion.times_s[0])

    def reference_points_m(self) -> dict[str, np.ndarray]:
        """The BVH's own forward kinematics at the clip's frames, in metres and our axes, for
        every joint point our body has (`knee_l`, `wrist_r`, ...)."""
        positions, _ = forward_kinematics(self.bvh)
        positions = positions[self.dropped_leading_frames :]
        ours = np.einsum("ij,fkj->fki", self.axes, positions) * self.unit_m
        names = {
            "hip": "thigh", "knee": "shank", "ankle": "foot", "toe": "toe",
            "shoulder": "upperarm", "elbow": "forearm", "wrist": "hand",
        }  # fmt: skip
        out = {}
        for point, body in names.items():
            for s in SIDES:
                out[f"{point}_{s}"] = ours[:, self.bvh.index(self.joints[f"{body}_{s}"])]
        return out

    def points_fk(self) -> dict[str, np.ndarray]:
        """Our body's forward kinematics of the converted motion (m)."""
        return points_fk(self.skeleton, self.motion)


# ------------------------------------------------------------------------------ small rotations


# ------------------------------------------------------------------------------------ conversion


def load_clip(
    path: Path | str,
    *,
    leg_length_m: float = DEFAULT_LEG_LENGTH_M,
    joints: Mapping[str, str] = CMU_JOINTS,
) -> Clip:
    """Read and convert a BVH clip; its motion carries the gait's cycle coordinate (phase 0 at
    right-foot touchdown, from the clip's foot contacts)."""


    path = Path(path)
    if not path.is_file():
        raise ClipError(f"{path}: no such file")
    data = path.read_bytes()
    bvh = read_bvh(path)
    motion, skeleton, facts = convert(bvh, leg_length_m=leg_length_m, joints=joints,
                                      name=path.stem)  # fmt: skip
    try:
        cycle_u = clip_cycle_u(skeleton, motion)
        cycle_from = "right-foot touchdowns"
    except LoopError:
        # no foot touches down (not a gait, or too short): the joint angles' own period, phase 0
        # at the first frame, so the clip still loads; looping will say what it lacks
        cycle_u, cycle_from = _periodic_cycle_u(motion), "joint-angle periodicity"
    meta = dict(motion.meta)
    meta["cycle_u_from"] = cycle_from
    motion = replace(motion, cycle_u=cycle_u, meta=meta)
    return Clip(
        name=path.stem,
        path=str(path),
        sha256=hashlib.sha256(data).hexdigest(),
        motion=motion,
        skeleton=skeleton,
        unit_m=float(facts["unit_m"]),
        leg_length_m=leg_length_m,
        frame_rate_hz=bvh.frame_rate_hz,
        dropped_leading_frames=int(facts["dropped_leading_frames"]),
        residual_rad={k: float(v) for k, v in facts["residual"].items()},
        bvh=bvh,
        axes=facts["axes"],
        joints=dict(joints),
    )


def _periodic_cycle_u(motion: Motion) -> np.ndarray:
    rate = 1.0 / float(np.mean(np.diff(motion.times_s)))
    try:
        period = periodicity_frames(motion.angles_rad, int(0.4 * rate), int(1.0 * rate))
    except LoopError:
        period = motion.n_frames
    return np.arange(motion.n_frames, dtype=float) / period


def load_clips(folder: Path | str, **kwargs: Any) -> list[Clip]:
    """Every `*.bvh` in a folder, sorted by name."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ClipError(f"{folder}: not a folder")
    paths = sorted(folder.glob("*.bvh"))
    if not paths:
        raise ClipError(f"{folder}: no .bvh files")
    return [load_clip(p, **kwargs) for p in paths]


# ------------------------------------------------------------------------- noise on the clip


# ------------------------------------------------------------------------------ retargeting


