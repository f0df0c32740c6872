"""The joint-space layout shared by every stridelab module: DOF names, order, axes and signs.

Body frame: x forward, y left, z up. Unsided joints are `<joint>_<axis>`, sided ones
`<joint>_<side>_<axis>` with side `l` or `r`. Shoulders and hips are three hinges in z, x, y order
from the parent (the paper's zxy Euler angles); ankles are y then x; wrists x then y.

Sign conventions (positive direction, identical for both sides):
- `*_y` of hip, shoulder, elbow, wrist: the distal segment swings FORWARD (flexion);
- `knee_*_y`: knee flexion (0 = straight, the shank swings backward);
- `ankle_*_y`: dorsiflexion (toes up);
- `waist_y`, `neck_y`: the upper body / head bends forward;
- `hip_*_x`, `shoulder_*_x`, `wrist_*_x`: abduction (the limb moves away from the midline);
- `ankle_*_x`: inversion (the sole turns toward the midline);
- `hip_*_z`, `shoulder_*_z`: external rotation (the front of the limb turns outward);
- `waist_z`: the upper body turns to the left; `waist_x`, `neck_x`: tilt toward the right side.

`JOINT_AXES` gives, per DOF, the MuJoCo hinge axis in the parent body frame (at zero angles all
frames are aligned with the world) that realises these signs under the right-hand rule.
"""

from __future__ import annotations

DOF_NAMES: tuple[str, ...] = (
    "waist_z", "waist_x", "waist_y", "neck_x", "neck_y",
    "shoulder_l_z", "shoulder_l_x", "shoulder_l_y", "elbow_l_y", "wrist_l_x", "wrist_l_y",
    "shoulder_r_z", "shoulder_r_x", "shoulder_r_y", "elbow_r_y", "wrist_r_x", "wrist_r_y",
    "hip_l_z", "hip_l_x", "hip_l_y", "knee_l_y", "ankle_l_y", "ankle_l_x",
    "hip_r_z", "hip_r_x", "hip_r_y", "knee_r_y", "ankle_r_y", "ankle_r_x",
)  # fmt: skip

# Shoulder x, y, z and elbow y on both sides: the paper's noise DOFs. The wrist is excluded as in
# the paper (its noise was imperceptible and lowered the stability limit).
ARM_NOISE_DOFS: tuple[str, ...] = (
    "shoulder_l_x", "shoulder_l_y", "shoulder_l_z", "elbow_l_y",
    "shoulder_r_x", "shoulder_r_y", "shoulder_r_z", "elbow_r_y",
)  # fmt: skip

SIDES: tuple[str, str] = ("l", "r")


def _side_sign(side: str) -> float:
    """+1 for the left side, -1 for the right: mirrors axes that change sense across the midline."""
    return 1.0 if side == "l" else -1.0


def _axes() -> dict[str, tuple[float, float, float]]:
    axes: dict[str, tuple[float, float, float]] = {
        "waist_z": (0.0, 0.0, 1.0),
        "waist_x": (1.0, 0.0, 0.0),
        # A positive rotation about +y tips +z toward +x: forward bend.
        "waist_y": (0.0, 1.0, 0.0),
        "neck_x": (1.0, 0.0, 0.0),
        "neck_y": (0.0, 1.0, 0.0),
    }
    for side in SIDES:
        s = _side_sign(side)
        # A hanging limb points along -z: a positive rotation about -y swings it toward +x.
        axes[f"shoulder_{side}_z"] = (0.0, 0.0, s)
        axes[f"shoulder_{side}_x"] = (s, 0.0, 0.0)
        axes[f"shoulder_{side}_y"] = (0.0, -1.0, 0.0)
        axes[f"elbow_{side}_y"] = (0.0, -1.0, 0.0)
        axes[f"wrist_{side}_x"] = (s, 0.0, 0.0)
        axes[f"wrist_{side}_y"] = (0.0, -1.0, 0.0)
        axes[f"hip_{side}_z"] = (0.0, 0.0, s)
        axes[f"hip_{side}_x"] = (s, 0.0, 0.0)
        axes[f"hip_{side}_y"] = (0.0, -1.0, 0.0)
        # The shank swings backward in flexion: a positive rotation about +y moves -z toward -x.
        axes[f"knee_{side}_y"] = (0.0, 1.0, 0.0)
        # The foot points along +x: a positive rotation about -y lifts the toes.
        axes[f"ankle_{side}_y"] = (0.0, -1.0, 0.0)
        axes[f"ankle_{side}_x"] = (-s, 0.0, 0.0)
    return axes


JOINT_AXES: dict[str, tuple[float, float, float]] = _axes()

# Human ranges of motion (rad), rounded from standard clinical tables (AAOS; Soucie et al. 2011),
# widened slightly where running needs it (shoulder extension, knee flexion in swing).
JOINT_RANGES_RAD: dict[str, tuple[float, float]] = {
    "waist_z": (-0.6, 0.6),
    "waist_x": (-0.5, 0.5),
    "waist_y": (-0.5, 1.3),
    "neck_x": (-0.6, 0.6),
    "neck_y": (-0.8, 1.0),
}
for _side in SIDES:
    JOINT_RANGES_RAD.update(
        {
            f"shoulder_{_side}_z": (-1.5, 1.5),
            f"shoulder_{_side}_x": (-0.4, 2.8),
            f"shoulder_{_side}_y": (-1.1, 3.0),
            f"elbow_{_side}_y": (0.0, 2.6),
            f"wrist_{_side}_x": (-0.4, 0.5),
            f"wrist_{_side}_y": (-1.2, 1.2),
            f"hip_{_side}_z": (-0.7, 0.7),
            f"hip_{_side}_x": (-0.5, 0.8),
            f"hip_{_side}_y": (-0.55, 2.1),
            f"knee_{_side}_y": (0.0, 2.6),
            f"ankle_{_side}_y": (-0.9, 0.55),
            f"ankle_{_side}_x": (-0.45, 0.45),
        }
    )
del _side


def dof_index(name: str) -> int:
    """Position of a DOF in `DOF_NAMES`; ValueError naming the DOF if unknown."""
    try:
        return DOF_NAMES.index(name)
    except ValueError:
        raise ValueError(f"unknown DOF {name!r}; known: {', '.join(DOF_NAMES)}") from None


def mirror(name: str) -> str:
    """The same DOF on the other side (`hip_l_y` <-> `hip_r_y`); unsided DOFs map to themselves."""
    parts = name.split("_")
    if len(parts) == 3 and parts[1] in SIDES:
        parts[1] = "r" if parts[1] == "l" else "l"
        return "_".join(parts)
    return name
