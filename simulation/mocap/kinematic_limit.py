"""A clip's kinematic maximum: the largest noise amplitude that keeps every perturbed joint within
its range and the hands out of the torso, on the set's own noise draws (`--limit kinematic`)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from simulation.bodies.clip import ClipSkeleton, body_frames
from simulation.core.dofs import JOINT_RANGES_RAD, SIDES
from simulation.core.motion import Motion
from simulation.noise.signals import noise_rad

# The torso of the kinematic criterion: a capsule from the waist joint to the shoulders' midpoint
# of this radius (m), about an adult's chest half-depth; the hand a sphere at the wrist.
TORSO_RADIUS_M = 0.10


HAND_RADIUS_M = 0.035


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-12), 0, 1)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def hand_torso_clearance_m(skeleton: ClipSkeleton, motion: Motion) -> np.ndarray:
    """Per frame, the smaller distance (m) between a hand sphere and the torso capsule (< 0:
    the hand is inside the torso)."""
    rotations, origins = body_frames(skeleton, motion)
    base = origins["torso"]
    top = 0.5 * (origins["upperarm_l"] + origins["upperarm_r"])
    gaps = []
    for s in SIDES:
        wrist = origins[f"hand_{s}"]
        gaps.append(_segment_distance(wrist, base, top) - TORSO_RADIUS_M - HAND_RADIUS_M)
    del rotations
    return np.minimum(*gaps)


def kinematic_limit(
    skeleton: ClipSkeleton,
    motion: Motion,
    signals: Mapping[str, Any],
    scale: Mapping[str, float],
    *,
    ranges_rad: Mapping[str, tuple[float, float]] | None = None,
    step_rad: float = 0.005,
    max_rad: float = 3.0,
) -> dict[str, Any]:
    """The largest amplitude (rad p2p on the reference DOF) at which the noisy clip keeps every
    perturbed DOF inside its range of motion (`simulation.core.dofs.JOINT_RANGES_RAD`, widened to
    the
    clip's own excursion where the recording already exceeds it) and keeps both hands out of the
    torso (where the recording does), scanned in steps of `step_rad`. Returns rad_p2p, the
    criterion that bound it and where."""
    ranges = JOINT_RANGES_RAD if ranges_rad is None else ranges_rad
    dofs = tuple(signals)
    unit = noise_rad(
        signals, times_s=motion.times_s, cycle_u=motion.cycle_u,
        amplitude_rad_p2p=1.0, scale=scale, dofs=dofs,
    )  # fmt: skip
    # joint ranges: exact, since the perturbation is linear in the amplitude
    best = (max_rad, "none within max_rad", "")
    for j, dof in enumerate(dofs):
        q = motion.dof(dof)
        lo, hi = ranges[dof]
        lo, hi = min(lo, float(q.min())), max(hi, float(q.max()))
        u = unit[:, j]
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(u > 0, (hi - q) / u, np.where(u < 0, (lo - q) / u, np.inf))
        k = int(np.argmin(room))
        if room[k] < best[0]:
            best = (float(room[k]), "joint range", f"{dof} at t = {motion.times_s[k]:.3f} s")
    # hands in the torso: scanned (not linear in the amplitude)
    base_gap = hand_torso_clearance_m(skeleton, motion)
    allowed = base_gap >= 0

    for amplitude in np.arange(step_rad, best[0] + step_rad / 2, step_rad):
        angles = motion.angles_rad.copy()
        for j, dof in enumerate(dofs):
            angles[:, motion.dof_names.index(dof)] += amplitude * unit[:, j]
        gap = hand_torso_clearance_m(skeleton, replace(motion, angles_rad=angles))
        hit = np.flatnonzero(allowed & (gap < 0))
        if hit.size:
            best = (
                float(amplitude - step_rad),
                "hand in torso",
                f"t = {motion.times_s[hit[0]]:.3f} s",
            )
            break
    return {
        "rad_p2p": max(best[0], 0.0),
        "criterion": best[1],
        "where": best[2],
        "how": (
            "kinematic: largest amplitude keeping the perturbed DOFs in their range of motion "
            f"and the hands out of the torso (capsule radius {TORSO_RADIUS_M} m, hand "
            f"{HAND_RADIUS_M} m), scanned in {step_rad} rad steps; bound by {best[1]} "
            f"({best[2]})"
        ),
    }
