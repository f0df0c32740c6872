"""The per-DOF scaling law (paper section 3.2, Table 1).

Noise on a DOF is scaled by how far that DOF moves in the unperturbed run (after Schmidt et al.'s
W_e = k D / T: the longer the movement, the larger its variability). For each perturbed DOF we take
its peak-to-peak range in every full gait cycle of the unperturbed trajectory and average over the
cycles; a DOF *type* (`shoulder_y`: the left and right `shoulder_l_y`, `shoulder_r_y`) gets the
mean of its sides' ranges; a type's scale is its range over the largest type's range, so the
reference type has exactly 1.0.

Pure numpy. Works on any `Motion`: a looped clip, a simulated run, a synthetic test motion.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from simulation.core.dofs import ARM_NOISE_DOFS, DOF_NAMES
from simulation.core.motion import Motion


class ScalingError(ValueError):
    """Input the scaling law cannot use; the message names the parameter."""


def dof_type(dof: str) -> str:
    """`shoulder_r_y` -> `shoulder_y`; an unsided DOF (`waist_z`) is its own type."""
    parts = dof.split("_")
    if len(parts) == 3 and parts[1] in ("l", "r"):
        return f"{parts[0]}_{parts[2]}"
    return dof


def check_dofs(dofs: Sequence[str], parameter: str = "dofs") -> tuple[str, ...]:
    """A non-empty tuple of known, distinct DOF names, or a ValueError naming `parameter`."""
    if isinstance(dofs, str):
        raise ScalingError(
            f"{parameter}: expected a sequence of DOF names, got the string {dofs!r}"
        )
    names = tuple(dofs)
    if not names:
        raise ScalingError(f"{parameter}: needs at least one DOF")
    unknown = [d for d in names if d not in DOF_NAMES]
    if unknown:
        raise ScalingError(
            f"{parameter}: unknown DOF {unknown[0]!r}; known: {', '.join(DOF_NAMES)}"
        )
    if len(set(names)) != len(names):
        raise ScalingError(f"{parameter}: contains duplicates")
    return names


def full_cycles(cycle_u: np.ndarray) -> list[np.ndarray]:
    """Sample indices of every full gait cycle: cycle c is the samples with c <= u < c + 1, and it
    is full when the trajectory reaches both its start (some u <= c) and its end (some u >= c + 1).

    Raises ScalingError naming `cycle_u` when it is not finite and non-decreasing, or covers no full
    cycle.
    """
    u = np.asarray(cycle_u, dtype=float)
    if u.ndim != 1 or u.size < 2:
        raise ScalingError(
            f"cycle_u: needs a 1-D series of at least 2 samples, got shape {u.shape}"
        )
    if not np.all(np.isfinite(u)):
        raise ScalingError("cycle_u: contains NaN or infinite values")
    if np.any(np.diff(u) < 0):
        raise ScalingError("cycle_u: must not decrease")
    first = math.ceil(u[0])
    last = math.floor(u[-1]) - 1
    if last < first:
        raise ScalingError(
            f"cycle_u: no full gait cycle (spans u = {u[0]:.3f} to {u[-1]:.3f}; a full cycle needs "
            "some integer c with the whole of [c, c + 1] covered)"
        )
    cycle = np.floor(u).astype(np.int64)
    return [np.flatnonzero(cycle == c) for c in range(first, last + 1)]


def per_cycle_p2p_rad(cycle_u: np.ndarray, angles_rad: np.ndarray) -> np.ndarray:
    """Peak-to-peak range (rad) of one DOF in each full cycle."""
    values = np.asarray(angles_rad, dtype=float)
    if values.shape != np.shape(cycle_u):
        raise ScalingError(
            f"angles_rad: shape {values.shape} does not match cycle_u's {np.shape(cycle_u)}"
        )
    if not np.all(np.isfinite(values)):
        raise ScalingError("angles_rad: contains NaN or infinite values")
    return np.array([np.ptp(values[idx]) for idx in full_cycles(cycle_u)])


@dataclass(frozen=True)
class ScaleTable:
    """The scale table of one unperturbed trajectory.

    `side_p2p_rad`: each DOF's own mean per-cycle peak-to-peak (rad). `type_p2p_rad`: a DOF type's
    range, the mean over its sides. `scale`: per DOF, its type's range / the largest type range.
    `reference_dof`: the first DOF (in `dofs` order) of the type with the largest range; its scale
    is exactly 1.0 and `reference_p2p_rad` is its type's range, the denominator of every
    amplitude percentage.
    """
    dofs: tuple[str, ...]
    n_cycles: int
    side_p2p_rad: dict[str, float]
    type_p2p_rad: dict[str, float]
    type_scale: dict[str, float]
    scale: dict[str, float]
    reference_dof: str

    @property
    def reference_type(self) -> str:
        return dof_type(self.reference_dof)

    @property
    def reference_p2p_rad(self) -> float:
        return self.type_p2p_rad[self.reference_type]

    def nominal_p2p_rad(self, dof: str) -> float:
        """The range the scale of `dof` is computed from: its type's mean over sides (rad)."""
        return self.type_p2p_rad[dof_type(dof)]

    def to_manifest(self) -> dict[str, object]:
        """The manifest's `scaling` section. `nominal_p2p_rad` holds each DOF's type range (the mean
        of its sides), so that scale[d] == nominal_p2p_rad[d] / nominal_p2p_rad[reference_dof]."""
        return {
            "reference_dof": self.reference_dof,
            "nominal_p2p_rad": {d: self.nominal_p2p_rad(d) for d in self.dofs},
            "scale": dict(self.scale),
        }


def scale_table(motion: Motion, dofs: Sequence[str] = ARM_NOISE_DOFS) -> ScaleTable:
    """The scale table (Table 1) of an unperturbed trajectory over its full gait cycles."""
    names = check_dofs(dofs)
    missing = [d for d in names if d not in motion.dof_names]
    if missing:
        raise ScalingError(
            f"dofs: the motion has no DOF {missing[0]!r} (it has {', '.join(motion.dof_names)})"
        )
    n_cycles = len(full_cycles(motion.cycle_u))
    side: dict[str, float] = {}
    for name in names:
        try:
            side[name] = float(np.mean(per_cycle_p2p_rad(motion.cycle_u, motion.dof(name))))
        except ScalingError as exc:
            raise ScalingError(f"motion DOF {name!r}: {exc}") from None

    by_type: dict[str, list[float]] = {}
    for name in names:
        by_type.setdefault(dof_type(name), []).append(side[name])
    type_p2p = {t: float(np.mean(v)) for t, v in by_type.items()}

    # The first type with the largest range (dict order follows `dofs`) is the reference.
    reference_type = max(type_p2p, key=lambda t: type_p2p[t])
    largest = type_p2p[reference_type]
    if not largest > 0:
        raise ScalingError("motion: every perturbed DOF has zero range; nothing to scale by")
    type_scale = {t: (1.0 if t == reference_type else r / largest) for t, r in type_p2p.items()}
    reference_dof = next(d for d in names if dof_type(d) == reference_type)
    return ScaleTable(
        dofs=names,
        n_cycles=n_cycles,
        side_p2p_rad=side,
        type_p2p_rad=type_p2p,
        type_scale=type_scale,
        scale={d: type_scale[dof_type(d)] for d in names},
        reference_dof=reference_dof,
    )
