"""A joint-space motion: what every source (a looped clip, a simulated run) hands to the noise,
scaling, precompute and render stages.

Pure numpy; no MuJoCo import. Angles are in radians with the DOF names of DESIGN.md
(`shoulder_r_y`, `elbow_l_y`, ...). The root is the pelvis: position in metres in the world frame
(z up, x the running direction at the start) and orientation as a unit quaternion (w, x, y, z).

`cycle_u` is the gait's cycle coordinate: its integer part counts gait cycles since the first
recorded frame, its fractional part is the gait phase in [0, 1). The in-phase
noise places its knots in this coordinate, so it stays in phase
with the movement however the cycle duration varies.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

FloatArray = np.ndarray


class MotionError(ValueError):
    """A motion whose arrays are inconsistent; the message names the field."""


@dataclass(frozen=True)
class Motion:
    times_s: FloatArray
    dof_names: tuple[str, ...]
    angles_rad: FloatArray
    root_pos_m: FloatArray
    root_quat_wxyz: FloatArray
    cycle_u: FloatArray
    fell: bool = False
    fell_at_s: float | None = None
    meta: dict[str, float | str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = self.times_s.shape[0]
        checks = {
            "angles_rad": (self.angles_rad.shape, (n, len(self.dof_names))),
            "root_pos_m": (self.root_pos_m.shape, (n, 3)),
            "root_quat_wxyz": (self.root_quat_wxyz.shape, (n, 4)),
            "cycle_u": (self.cycle_u.shape, (n,)),
        }
        for name, (actual, expected) in checks.items():
            if actual != expected:
                raise MotionError(f"{name} has shape {actual}, expected {expected}")
        if len(set(self.dof_names)) != len(self.dof_names):
            raise MotionError("dof_names contains duplicates")
        if n > 1 and not np.all(np.diff(self.times_s) > 0):
            raise MotionError("times_s must increase strictly")

    @property
    def n_frames(self) -> int:
        return int(self.times_s.shape[0])

    def dof(self, name: str) -> FloatArray:
        """One DOF's angle series (rad)."""
        try:
            return self.angles_rad[:, self.dof_names.index(name)]
        except ValueError:
            raise MotionError(f"unknown DOF {name!r}; known: {', '.join(self.dof_names)}") from None

    def angles_dict(self) -> dict[str, FloatArray]:
        return {name: self.angles_rad[:, i] for i, name in enumerate(self.dof_names)}

    def save_npz(self, path: Path) -> None:
        """The trajectory file of a level: DOF angles at video rate and the root path."""
        np.savez_compressed(
            path,
            times_s=self.times_s,
            dof_names=np.array(self.dof_names),
            angles_rad=self.angles_rad,
            root_pos_m=self.root_pos_m,
            root_quat_wxyz=self.root_quat_wxyz,
            cycle_u=self.cycle_u,
            fell=np.array(self.fell),
            fell_at_s=np.array(np.nan if self.fell_at_s is None else self.fell_at_s),
        )

    @classmethod
    def load_npz(cls, path: Path) -> Motion:
        with np.load(path, allow_pickle=False) as data:
            fell_at = float(data["fell_at_s"])
            return cls(
                times_s=data["times_s"],
                dof_names=tuple(str(s) for s in data["dof_names"]),
                angles_rad=data["angles_rad"],
                root_pos_m=data["root_pos_m"],
                root_quat_wxyz=data["root_quat_wxyz"],
                cycle_u=data["cycle_u"],
                fell=bool(data["fell"]),
                fell_at_s=None if np.isnan(fell_at) else fell_at,
            )


class Perturbation(Protocol):
    """What simulate() adds to the arm servos while it runs.

    `injection` is "sensor" (paper Eq. 5: the value in rad enters the proportional term only) or
    "torque" (Eq. 4: the value in N m is added to the servo's torque). Called once per control
    step with the time since the first recorded frame (s; negative during the warm-up, where it
    must return zeros) and the controller's cycle coordinate u; returns one value per DOF in `dofs`.
    """
    injection: str
    dofs: tuple[str, ...]

    def __call__(self, t_s: float, cycle_u: float) -> FloatArray: ...
