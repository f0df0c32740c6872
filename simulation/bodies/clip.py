"""A body with a motion-capture clip's own bone lengths, in the DOF layout of
`simulation.core.dofs`.

`ClipSkeleton` is the pure description (body tree, joint offsets in metres, hinge axes); `points_fk`
is its forward kinematics in numpy (used for foot contacts, skate and the kinematic noise limit);
`clip_body_spec` builds the same body as a `mujoco.MjSpec` for playback and rendering (capsules,
no tuned dynamics: it is never simulated).

At zero angles every body frame is aligned with the world (x forward, y left, z up), limbs hang
straight down and the feet are flat, as in `simulation.bodies`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from simulation.core.dofs import JOINT_AXES, JOINT_RANGES_RAD, SIDES
from simulation.core.motion import Motion
from simulation.core.rotations import axis_rotation, quat_wxyz_to_matrix


def _sided(side: str) -> list[tuple[str, str, tuple[str, ...]]]:
    s = side
    return [
        (f"upperarm_{s}", "torso", (f"shoulder_{s}_z", f"shoulder_{s}_x", f"shoulder_{s}_y")),
        (f"forearm_{s}", f"upperarm_{s}", (f"elbow_{s}_y",)),
        (f"hand_{s}", f"forearm_{s}", (f"wrist_{s}_x", f"wrist_{s}_y")),
        (f"thigh_{s}", "pelvis", (f"hip_{s}_z", f"hip_{s}_x", f"hip_{s}_y")),
        (f"shank_{s}", f"thigh_{s}", (f"knee_{s}_y",)),
        (f"foot_{s}", f"shank_{s}", (f"ankle_{s}_y", f"ankle_{s}_x")),
    ]


# (body, parent, its hinges in order from the parent); parents precede children.
BODY_TREE: tuple[tuple[str, str | None, tuple[str, ...]], ...] = tuple(
    [
        ("pelvis", None, ()),
        ("torso", "pelvis", ("waist_z", "waist_x", "waist_y")),
        ("head", "torso", ("neck_x", "neck_y")),
    ]
    + [row for side in SIDES for row in _sided(side)]
)

# Points carried by a body besides its children's joints (for checks and geometry): name -> body.
END_POINTS: dict[str, str] = {
    "head_top": "head",
    **{f"toe_{s}": f"foot_{s}" for s in SIDES},
    **{f"toe_tip_{s}": f"foot_{s}" for s in SIDES},
    **{f"hand_tip_{s}": f"hand_{s}" for s in SIDES},
}

# The joint point at each body's origin, as the FK checks name them.
JOINT_POINT: dict[str, str] = {
    "pelvis": "pelvis",
    "torso": "waist",
    "head": "neck",
    **{f"upperarm_{s}": f"shoulder_{s}" for s in SIDES},
    **{f"forearm_{s}": f"elbow_{s}" for s in SIDES},
    **{f"hand_{s}": f"wrist_{s}" for s in SIDES},
    **{f"thigh_{s}": f"hip_{s}" for s in SIDES},
    **{f"shank_{s}": f"knee_{s}" for s in SIDES},
    **{f"foot_{s}": f"ankle_{s}" for s in SIDES},
}


def hinge_rotation(dof: str, angle_rad: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of one hinge about its signed axis in `JOINT_AXES`."""
    axis = np.asarray(JOINT_AXES[dof], dtype=float)
    k = int(np.argmax(np.abs(axis)))
    return axis_rotation(k, np.sign(axis[k]) * np.asarray(angle_rad, dtype=float))


@dataclass(frozen=True)
class ClipSkeleton:
    """Joint offsets (m) of each body's origin in its parent's frame, and end points in their
    body's frame; radii (m) for the capsules."""
    offsets_m: dict[str, np.ndarray]
    end_points_m: dict[str, np.ndarray]
    radii_m: dict[str, float] = field(default_factory=dict)
    name: str = "clip"

    def bone_lengths_m(self) -> dict[str, float]:
        """Distance (m) from each body's origin to its child joint or main end point."""
        lengths: dict[str, float] = {}
        for body, parent, _ in BODY_TREE:
            if parent is not None and parent not in ("pelvis", "torso"):
                lengths[parent] = float(np.linalg.norm(self.offsets_m[body]))
        for side in SIDES:
            lengths[f"foot_{side}"] = float(np.linalg.norm(self.end_points_m[f"toe_{side}"]))
            lengths[f"hand_{side}"] = float(np.linalg.norm(self.end_points_m[f"hand_tip_{side}"]))
        lengths["torso"] = float(np.linalg.norm(self.offsets_m["head"]))
        lengths["head"] = float(np.linalg.norm(self.end_points_m["head_top"]))
        lengths["pelvis_width"] = float(
            np.linalg.norm(self.offsets_m["thigh_l"] - self.offsets_m["thigh_r"])
        )
        return lengths


def body_frames(skeleton: ClipSkeleton, motion: Motion) -> tuple[dict[str, Any], dict[str, Any]]:
    """World rotation (T, 3, 3) and origin (T, 3) of every body, for the motion's frames."""
    rotations: dict[str, np.ndarray] = {}
    origins: dict[str, np.ndarray] = {}
    for body, parent, dofs in BODY_TREE:
        if parent is None:
            rotations[body] = quat_wxyz_to_matrix(motion.root_quat_wxyz)
            origins[body] = np.asarray(motion.root_pos_m, dtype=float)
            continue
        rot = rotations[parent]
        origins[body] = origins[parent] + rot @ skeleton.offsets_m[body]
        for dof in dofs:
            rot = rot @ hinge_rotation(dof, motion.dof(dof))
        rotations[body] = rot
    return rotations, origins


def points_fk(skeleton: ClipSkeleton, motion: Motion) -> dict[str, np.ndarray]:
    """World positions (T, 3) in metres of every joint point (`knee_l`, `wrist_r`, ...) and end
    point (`toe_l`, `head_top`, ...)."""
    rotations, origins = body_frames(skeleton, motion)
    points = {JOINT_POINT[b]: origins[b] for b in origins}
    for name, body in END_POINTS.items():
        points[name] = origins[body] + rotations[body] @ skeleton.end_points_m[name]
    return points


def _capsule(body: Any, name: str, start: np.ndarray, end: np.ndarray, radius: float) -> None:
    body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        fromto=[*map(float, start), *map(float, end)],
        size=[radius, 0, 0],
        rgba=[0.75, 0.72, 0.68, 1.0],
    )


_DEFAULT_RADII_M = {
    "pelvis": 0.08, "torso": 0.10, "head": 0.095, "upperarm": 0.045, "forearm": 0.037,
    "hand": 0.033, "thigh": 0.055, "shank": 0.045, "foot": 0.035,
}  # fmt: skip


def radius_m(skeleton: ClipSkeleton, body: str) -> float:
    kind = body.split("_")[0]
    return float(skeleton.radii_m.get(kind, _DEFAULT_RADII_M[kind]))


def clip_body_spec(clip_or_skeleton: Any) -> Any:
    """A `mujoco.MjSpec` for a `Clip` (or its `ClipSkeleton`): free root `root` at the pelvis,
    one hinge per DOF named as in `simulation.core.dofs` (axes and ranges from there; limits off, so
    playback never clamps a recorded angle), capsules along the bones, sites at every joint and
    end point (`site_knee_l`, `site_toe_l`, ...) for the forward-kinematics checks."""
    skeleton: ClipSkeleton = getattr(clip_or_skeleton, "skeleton", clip_or_skeleton)
    if not isinstance(skeleton, ClipSkeleton):
        raise TypeError(f"expected a Clip or ClipSkeleton, got {type(clip_or_skeleton).__name__}")

    spec = mujoco.MjSpec()
    spec.modelname = f"stridelab_clip_{skeleton.name}"
    spec.option.gravity = [0.0, 0.0, -9.81]
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 720
    spec.worldbody.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
        rgba=[0.55, 0.6, 0.55, 1.0],
    )  # fmt: skip
    spec.worldbody.add_light(name="sun", pos=[0, 0, 6], dir=[0, 0, -1])
    children: dict[str, list[str]] = {}
    for body, parent, _ in BODY_TREE:
        if parent is not None:
            children.setdefault(parent, []).append(body)
    made: dict[str, Any] = {}
    for body, parent, dofs in BODY_TREE:
        if parent is None:
            mj_body = spec.worldbody.add_body(name=body, pos=[0, 0, 1.0])
            mj_body.add_freejoint(name="root")
        else:
            mj_body = made[parent].add_body(name=body, pos=[*map(float, skeleton.offsets_m[body])])
            for dof in dofs:
                mj_body.add_joint(
                    name=dof,
                    type=mujoco.mjtJoint.mjJNT_HINGE,
                    axis=list(JOINT_AXES[dof]),
                    range=list(JOINT_RANGES_RAD[dof]),
                    # Clips may exceed clinical ranges slightly; playback must not clamp them.
                    limited=mujoco.mjtLimited.mjLIMITED_FALSE,
                )
        made[body] = mj_body
        mj_body.add_site(name=f"site_{JOINT_POINT[body]}", pos=[0, 0, 0])
        radius = radius_m(skeleton, body)
        targets = [skeleton.offsets_m[c] for c in children.get(body, [])]
        targets += [skeleton.end_points_m[p] for p, b in END_POINTS.items() if b == body]
        if body == "pelvis":
            hips = [skeleton.offsets_m["thigh_l"], skeleton.offsets_m["thigh_r"]]
            _capsule(mj_body, "pelvis_geom", hips[0], hips[1], radius)
            _capsule(mj_body, "pelvis_waist_geom", np.zeros(3), skeleton.offsets_m["torso"], radius)
        elif body == "torso":
            shoulders = [skeleton.offsets_m["upperarm_l"], skeleton.offsets_m["upperarm_r"]]
            mid = 0.5 * (shoulders[0] + shoulders[1])
            _capsule(mj_body, "torso_geom", np.zeros(3), mid - [0, 0, radius], radius)
            _capsule(mj_body, "shoulders_geom", shoulders[0], shoulders[1], 0.6 * radius)
        elif body == "head":
            top = skeleton.end_points_m["head_top"]
            _capsule(mj_body, "head_geom", 0.45 * top, 0.75 * top, radius)
        else:
            for k, target in enumerate(targets):
                if np.linalg.norm(target) > 1e-6:
                    _capsule(mj_body, f"{body}_geom{k}", np.zeros(3), target, radius)
        for point, owner in END_POINTS.items():
            if owner == body:
                mj_body.add_site(
                    name=f"site_{point}", pos=[*map(float, skeleton.end_points_m[point])]
                )
    return spec
