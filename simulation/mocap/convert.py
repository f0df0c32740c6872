"""Motion-capture clips: a BVH file -> a `Motion` in the DOF layout of `simulation.core.dofs`.

Conversion (`convert`):
1. Axes. Up is the rest skeleton's direction from the hips to the head, left the direction from
   the right to the left hip joint, each snapped to the nearest file axis (BVH files are Y-up or
   Z-up; snapping keeps gravity vertical); forward = left x up.
2. Units. The file's length unit is found from a known length, the leg (hip joint centre to ankle
   joint centre, mean of both sides): `unit_m = leg_length_m / leg length in file units`.
3. Segment frames. Each of our bodies follows one BVH joint's global frame through a constant
   rotation C (our segment axes in that joint's local frame). For the pelvis, torso, head and feet
   C is the axis change: at the BVH rest pose they are aligned with the world, which is our zero
   pose. For thigh/shank and upper arm/forearm, C puts the bone along -z (a hanging limb) and the
   y axis on the knee's or elbow's hinge axis, estimated from the clip (the principal axis of that
   joint's rotation vectors): so knee and elbow are exact hinges whatever the rest pose (T-pose
   arms, splayed legs) and the file's Euler order.
4. Angles. Each joint's relative rotation is decomposed into its hinge chain (shoulder/hip z-x-y,
   waist z-x-y, knee/elbow y, ankle y-x, wrist x-y, neck x-y) with the signed axes of
   `simulation.core.dofs`. What a chain cannot express (the twist of a 2-DOF joint, a knee's
   off-axis
   residual) is dropped and reported in `Clip.residual_rad`.
5. Root. The pelvis origin is the midpoint of the hip joint centres (as in `simulation.bodies`).
   Joints between our bodies that we do not model (the CMU spine's three joints, clavicles, two
   neck joints) are folded into constant offsets: each body's joint offset is the mean over the
   clip of the child joint's position in the parent's frame (the least-squares rigid fit).

The first frame of a CMU BVH is a calibration pose, not part of the motion; such leading frames are
found by their jump (see `leading_outliers`) and dropped.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from simulation.bodies.clip import BODY_TREE, ClipSkeleton
from simulation.core.dofs import DOF_NAMES, JOINT_AXES, SIDES
from simulation.core.motion import Motion
from simulation.core.rotations import axis_rotation, matrix_to_quat_wxyz, rotation_log
from simulation.mocap.bvh import (
    Bvh,
    BvhError,
    euler_from_matrix,
    forward_kinematics,
    local_transforms,
)
from simulation.mocap.contacts import point_contacts

# CMU subject 09's leg (hip joint centre to ankle joint centre, mean of both sides) is 15.23
# database units; the database's unit is 1/0.45 inch (its ASF files declare `length 0.45`), so
# the leg is 15.23 * 0.0254 / 0.45 = 0.860 m. Other subjects: pass their own leg length.
CMU_UNIT_M = 0.0254 / 0.45


DEFAULT_LEG_LENGTH_M = 0.860


# Our bodies -> the BVH joint whose frame they follow (CMU names, the BVH conversion's).
CMU_JOINTS: dict[str, str] = {
    "pelvis": "Hips",
    "torso": "Spine1",
    "head": "Head",
    "neck": "Neck1",
    "waist": "Spine",
    **{
        f"{part}_{s}": f"{side}{bvh}"
        for s, side in (("l", "Left"), ("r", "Right"))
        for part, bvh in (
            ("upperarm", "Arm"),
            ("forearm", "ForeArm"),
            ("hand", "Hand"),
            ("thigh", "UpLeg"),
            ("shank", "Leg"),
            ("foot", "Foot"),
            ("toe", "ToeBase"),
        )
    },
}


# A leading frame is a calibration pose if its largest channel step to the next frame exceeds
# this many times the clip's 99th-percentile step (and LEADING_MIN_STEP_DEG).
LEADING_OUTLIER_FACTOR = 4.0
LEADING_MIN_STEP_DEG = 10.0
# ... or this many times the median step and LEADING_JUMP_MIN_DEG: the motion's steps grow as the
# frame rate falls while the jump to the calibration pose does not, so at 30 Hz the jump is no
# longer 4 times the 99th percentile, but still over 5 times the median; 45 degrees in one frame
# is over 1300 deg/s at 30 Hz, faster than any joint of a runner turns.
LEADING_MEDIAN_FACTOR = 5.0
LEADING_JUMP_MIN_DEG = 45.0


class ClipError(ValueError):
    """A clip that cannot be converted; the message names the file and what is missing."""


def _unit(v: np.ndarray, what: str) -> np.ndarray:
    norm = float(np.linalg.norm(v))
    if norm < 1e-9:
        raise ClipError(f"{what} has zero length")
    return v / norm


def _snap(v: np.ndarray, what: str) -> np.ndarray:
    """The signed coordinate axis nearest to `v`; ClipError if it is more than 30 degrees off."""
    v = _unit(v, what)
    k = int(np.argmax(np.abs(v)))
    if abs(v[k]) < math.cos(math.radians(30.0)):
        raise ClipError(f"{what} is not near a coordinate axis of the file ({np.round(v, 3)})")
    out = np.zeros(3)
    out[k] = np.sign(v[k])
    return out


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector a to unit vector b."""
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    if np.linalg.norm(v) < 1e-12:
        if c > 0:
            return np.eye(3)
        raise ClipError("cannot level a foot that is upside down")
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k / (1.0 + c)


def hinge_axis(local_rotations: np.ndarray, what: str) -> np.ndarray:
    """The fixed axis a joint rotates about (unit, in its parent's frame), signed so that the mean
    rotation about it is positive: the principal axis of the rotation vectors."""
    vectors = rotation_log(local_rotations)
    scatter = vectors.T @ vectors
    values, axes = np.linalg.eigh(scatter)
    if values[-1] <= 1e-12:
        raise ClipError(f"{what} does not rotate in this clip; its hinge axis is undefined")
    axis = axes[:, -1]
    if np.mean(vectors @ axis) < 0:
        axis = -axis
    return axis


def twist_angle(relative: np.ndarray, axis: int) -> np.ndarray:
    """The angle (rad) of the rotation about coordinate axis `axis` in a swing-twist split."""
    i, j = (axis + 1) % 3, (axis + 2) % 3
    return np.arctan2(
        relative[..., j, i] - relative[..., i, j], relative[..., i, i] + relative[..., j, j]
    )


def _chain_angles(relative: np.ndarray, dofs: tuple[str, ...]) -> tuple[list[np.ndarray], float]:
    """Decompose relative rotations (T, 3, 3) into the DOFs' hinge chain (signed axes of
    `simulation.core.dofs`); return the angles and the RMS (rad) of what the chain cannot
    express."""
    axes = [np.asarray(JOINT_AXES[d]) for d in dofs]
    letters = ["XYZ"[int(np.argmax(np.abs(a)))] for a in axes]
    signs = [float(np.sign(a[int(np.argmax(np.abs(a)))])) for a in axes]
    if len(dofs) == 1:
        k = "XYZ".index(letters[0])
        angle = twist_angle(relative, k)
        swing = rotation_log(np.einsum("fij,fjk->fik", relative, _axis_matrices(k, -angle)))
        return [signs[0] * angle], float(np.sqrt(np.mean(np.sum(swing**2, axis=-1))))
    order = "".join(letters)
    if len(order) == 2:
        order += next(c for c in "XYZ" if c not in order)
    euler = euler_from_matrix(relative, order)
    residual = 0.0 if len(dofs) == 3 else float(np.sqrt(np.mean(euler[:, 2] ** 2)))
    return [signs[k] * euler[:, k] for k in range(len(dofs))], residual


@dataclass(frozen=True)
class RigidFit:
    rotations: np.ndarray  # (F, 3, 3) the body's fitted world rotations
    pivot_in_parent_m: np.ndarray  # (3,) the joint in the parent's frame
    points_in_body_m: list[np.ndarray]  # each point's constant position in the body's frame
    rms_m: float  # RMS distance of the fitted points from the recorded ones


def _kabsch(body_points: np.ndarray, world_vectors: np.ndarray) -> np.ndarray:
    """Per frame, the rotation R minimising sum |R b_j - w_j|^2; body (J, 3), world (F, J, 3)."""
    h = np.einsum("jk,fjl->fkl", body_points, world_vectors)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.einsum("fij,fjk->fik", u, vt)))
    fix = np.broadcast_to(np.eye(3), h.shape).copy()
    fix[:, 2, 2] = d
    return np.einsum("fji,fjk,flk->fil", vt, fix, u)


def fit_rigid_torso(
    parent_rot: np.ndarray,
    parent_origin: np.ndarray,
    initial_rot: np.ndarray,
    points: list[np.ndarray],
    iterations: int = 6,
) -> RigidFit:
    """A rigid body hinged to its parent: the pivot (constant in the parent's frame), the points'
    constant positions in the body and the body's rotation per frame that best reproduce the
    recorded points (F, 3) each, by alternating linear least squares (pivot and points, given the
    rotations) and Kabsch (rotations, given the rest), from `initial_rot`."""
    n_f, n_p = parent_origin.shape[0], len(points)
    targets = np.stack([p - parent_origin for p in points], axis=1)  # (F, J, 3)
    rot = initial_rot
    for _ in range(iterations):
        # unknowns: pivot w (3) then v_j (3 each); rows: parent_rot w + rot v_j = target_j
        design = np.zeros((n_f, n_p, 3, 3 + 3 * n_p))
        for j in range(n_p):
            design[:, j, :, :3] = parent_rot
            design[:, j, :, 3 + 3 * j : 6 + 3 * j] = rot
        solution, *_ = np.linalg.lstsq(
            design.reshape(-1, 3 + 3 * n_p), targets.reshape(-1), rcond=None
        )
        pivot = solution[:3]
        body_points = solution[3:].reshape(n_p, 3)
        world = targets - np.einsum("fij,j->fi", parent_rot, pivot)[:, None, :]
        rot = _kabsch(body_points, world)
    fitted = (
        np.einsum("fij,kj->fki", rot, body_points)
        + np.einsum("fij,j->fi", parent_rot, pivot)[:, None, :]
    )
    rms = float(np.sqrt(np.mean(np.sum((fitted - targets) ** 2, axis=-1))))
    return RigidFit(rot, pivot, list(body_points), rms)


def _axis_matrices(axis: int, angle: np.ndarray) -> np.ndarray:
    return axis_rotation(axis, angle)


def leading_outliers(bvh: Bvh, joints: Mapping[str, str] = CMU_JOINTS, max_frames: int = 5) -> int:
    """How many leading frames are not part of the motion, like the calibration pose (repeated up
    to four times) that opens CMU's BVH files. The pose step between two frames is the largest
    rotation, over the joints we use and their ancestors, between their local rotations; if one of
    the first `max_frames` steps exceeds LEADING_OUTLIER_FACTOR times the 99th-percentile step of
    the frames after it (and LEADING_MIN_STEP_DEG), or LEADING_MEDIAN_FACTOR times their median
    step (and LEADING_JUMP_MIN_DEG), the frames up to that step are dropped."""
    if bvh.n_frames < 10 + max_frames:
        return 0
    used: set[int] = set()
    for name in joints.values():
        index = bvh.index(name)
        while index >= 0 and index not in used:
            used.add(index)
            index = bvh.joints[index].parent
    local, _ = local_transforms(bvh)
    local = local[:, sorted(used)]
    # angle of R_k^T R_(k+1) per joint, from its trace
    rel_trace = np.einsum("fjik,fjik->fj", local[:-1], local[1:])
    angles = np.degrees(np.arccos(np.clip((rel_trace - 1.0) / 2.0, -1.0, 1.0)))
    step = np.max(angles, axis=1)  # (F-1,)
    for j in range(max_frames - 1, -1, -1):
        after = step[j + 1 :]
        outlier = max(LEADING_OUTLIER_FACTOR * float(np.percentile(after, 99)),
                      LEADING_MIN_STEP_DEG)  # fmt: skip
        jump = max(LEADING_MEDIAN_FACTOR * float(np.median(after)), LEADING_JUMP_MIN_DEG)
        if step[j] > min(outlier, jump):
            return j + 1
    return 0


def _axes(bvh: Bvh, joints: Mapping[str, str], rest: np.ndarray) -> np.ndarray:
    def at(key: str) -> np.ndarray:
        return rest[bvh.index(joints[key])]

    up = _snap(at("head") - at("pelvis"), "the rest skeleton's hips-to-head direction")
    left = at("thigh_l") - at("thigh_r")
    left = _snap(left - np.dot(left, up) * up, "the rest skeleton's right-to-left hip direction")
    forward = np.cross(left, up)
    return np.stack([forward, left, up])  # rows: our x, y, z in file coordinates


def _rest_positions(bvh: Bvh) -> np.ndarray:
    positions = np.zeros((len(bvh.joints), 3))
    for index, joint in enumerate(bvh.joints):
        if joint.parent >= 0:
            positions[index] = positions[joint.parent] + joint.offset
    return positions


def leg_length_units(bvh: Bvh, joints: Mapping[str, str] = CMU_JOINTS) -> float:
    """Hip joint centre to ankle joint centre along the bones (file units), mean of both sides."""
    total = 0.0
    for s in SIDES:
        for body in ("shank", "foot"):
            total += float(np.linalg.norm(bvh.joints[bvh.index(joints[f"{body}_{s}"])].offset))
    return total / 2.0


def convert(
    bvh: Bvh,
    *,
    leg_length_m: float = DEFAULT_LEG_LENGTH_M,
    joints: Mapping[str, str] = CMU_JOINTS,
    name: str = "clip",
) -> tuple[Motion, ClipSkeleton, dict[str, Any]]:
    """The motion, skeleton and conversion facts of a parsed BVH (see the module docstring)."""
    if not (math.isfinite(leg_length_m) and leg_length_m > 0):
        raise ClipError(f"leg_length_m must be positive, got {leg_length_m}")
    for key, joint in joints.items():
        try:
            bvh.index(joint)
        except BvhError:
            raise ClipError(
                f"{bvh.source}: no joint {joint!r} for our {key!r}; pass a joint map"
            ) from None
    dropped = leading_outliers(bvh, joints)
    frames = bvh.frames[dropped:]
    if frames.shape[0] < 4:
        raise ClipError(f"{bvh.source}: fewer than 4 frames of motion")

    motion_bvh = replace(bvh, frames=frames)
    positions, rotations = forward_kinematics(motion_bvh)
    axes = _axes(bvh, joints, _rest_positions(bvh))
    unit_m = leg_length_m / leg_length_units(bvh, joints)

    def joint_index(key: str) -> int:
        return bvh.index(joints[key])

    def world_points(key: str) -> np.ndarray:  # (F, 3) metres, our axes
        return positions[:, joint_index(key)] @ axes.T * unit_m

    def world_rot(key: str) -> np.ndarray:  # BVH global rotation in our axes (F, 3, 3)
        return np.einsum("ij,fjk->fik", axes, rotations[:, joint_index(key)])

    # C per body: our segment axes (columns) in the followed joint's local frame.
    constant: dict[str, np.ndarray] = {}
    for body in ("pelvis", "torso", "head"):
        constant[body] = axes.T
    residual: dict[str, float] = {}
    hinge_dirs: dict[str, np.ndarray] = {}
    for s in SIDES:
        for proximal, distal, flex_sign in (("thigh", "shank", 1.0), ("upperarm", "forearm", -1.0)):
            p_idx, d_idx = joint_index(f"{proximal}_{s}"), joint_index(f"{distal}_{s}")
            local = np.einsum("fji,fjk->fik", rotations[:, p_idx], rotations[:, d_idx])
            a = hinge_axis(local, f"joint {bvh.joints[d_idx].name!r}")
            bone = bvh.joints[d_idx].offset
            z = -_unit(bone, f"bone of {bvh.joints[p_idx].name!r}")
            # knee flexion is about +y, elbow flexion about -y (simulation.core.dofs)
            y = _unit(flex_sign * (a - np.dot(a, z) * z), f"hinge axis of {distal}_{s}")
            x = np.cross(y, z)
            constant[f"{proximal}_{s}"] = np.stack([x, y, z], axis=1)
            constant[f"{distal}_{s}"] = constant[f"{proximal}_{s}"]
            hinge_dirs[f"{distal}_{s}"] = a
            # how far the estimated hinge axis is from perpendicular to the bone (degrees)
            residual[f"{distal}_{s}_axis_tilt_deg"] = float(
                np.degrees(np.arcsin(min(1.0, abs(float(np.dot(a, z))))))
            )
        constant[f"hand_{s}"] = constant[f"forearm_{s}"]

    # The feet: a BVH rest pose need not have them flat (CMU's ASF-derived rest rolls them about
    # 20 degrees). Our foot frame is the shank's, turned so that its z axis is vertical on average
    # over the frames where heel and ball are both on the ground: zero ankle angles = a flat foot
    # under a vertical shank.

    foot_points = {}
    for s in SIDES:
        foot_points[f"ankle_{s}"] = world_points(f"foot_{s}")
        foot_points[f"toe_{s}"] = world_points(f"toe_{s}")
    contacts = point_contacts(foot_points, bvh.frame_rate_hz)
    for s in SIDES:
        base = world_rot(f"foot_{s}") @ constant[f"shank_{s}"]
        flat = contacts[f"heel_{s}"] & contacts[f"ball_{s}"]
        level = np.eye(3)
        if np.any(flat):
            up_local = _unit(np.mean(base[flat, 2, :], axis=0), f"foot_{s} up direction")
            level = _rotation_between(np.array([0.0, 0.0, 1.0]), up_local)
        constant[f"foot_{s}"] = constant[f"shank_{s}"] @ level
        residual[f"foot_{s}_flat_frames"] = float(np.sum(flat))

    frame = {b: world_rot(b) @ c for b, c in constant.items()}  # our bodies' world rotations

    def relative(parent: str, child: str) -> np.ndarray:
        return np.einsum("fji,fjk->fik", frame[parent], frame[child])

    # Points (F, 3) in metres: joint centres and end points.
    hip_l, hip_r = world_points("thigh_l"), world_points("thigh_r")
    origin = {"pelvis": 0.5 * (hip_l + hip_r)}
    point_of = {
        "torso": world_points("waist"),
        "head": world_points("neck"),
        **{f"{b}_{s}": world_points(f"{b}_{s}") for s in SIDES
           for b in ("upperarm", "forearm", "hand", "thigh", "shank", "foot")},
    }  # fmt: skip
    origin.update(point_of)

    # The torso is rigid in our layout but bends over three joints in CMU's: fit the waist pivot
    # and the torso's orientation so that the shoulders and neck move as recorded (least squares).
    torso_fit = fit_rigid_torso(
        frame["pelvis"],
        origin["pelvis"],
        frame["torso"],
        [origin["upperarm_l"], origin["upperarm_r"], origin["head"]],
    )
    frame["torso"] = torso_fit.rotations
    residual["torso_fit_rms_m"] = torso_fit.rms_m


    angles: dict[str, np.ndarray] = {}
    for body, parent, dofs in BODY_TREE:
        if parent is None:
            continue
        values, rms = _chain_angles(relative(parent, body), dofs)
        # continuous in time: an Euler angle that crosses +-pi must not jump by 2 pi
        angles.update(zip(dofs, (np.unwrap(v) for v in values), strict=True))
        residual[f"{body}_rms_rad"] = rms

    def mean_in(parent: str, point: np.ndarray) -> np.ndarray:
        rel = point - origin[parent]
        return np.mean(np.einsum("fji,fj->fi", frame[parent], rel), axis=0)

    offsets = {}
    for body, parent, _ in BODY_TREE:
        if parent is not None:
            offsets[body] = mean_in(parent, origin[body])
    # the fitted pivot and torso points replace the means (the rigid fit minimises their error)
    offsets["torso"] = torso_fit.pivot_in_parent_m
    offsets["upperarm_l"], offsets["upperarm_r"], offsets["head"] = torso_fit.points_in_body_m
    end_points: dict[str, np.ndarray] = {}
    head_idx = joint_index("head")
    head_end = bvh.joints[head_idx].end_site
    end_points["head_top"] = (
        mean_in("head", world_points("head") + np.einsum(
            "fij,j->fi", world_rot("head"), head_end * unit_m))
        if head_end is not None else np.array([0.0, 0.0, 0.2])
    )  # fmt: skip
    for s in SIDES:
        toe_idx = joint_index(f"toe_{s}")
        toe = world_points(f"toe_{s}")
        end_points[f"toe_{s}"] = mean_in(f"foot_{s}", toe)
        tip = bvh.joints[toe_idx].end_site
        toe_rot = world_rot(f"toe_{s}")
        tip_pts = toe + (np.einsum("fij,j->fi", toe_rot, tip * unit_m) if tip is not None else 0.0)
        end_points[f"toe_tip_{s}"] = mean_in(f"foot_{s}", tip_pts)
        hand_idx = joint_index(f"hand_{s}")
        kids = bvh.children(hand_idx)
        # the hand's length: to its farthest descendant end site (CMU: the index finger's tip)
        tips = [world_points(f"hand_{s}")]
        stack = list(kids)
        while stack:
            k = stack.pop()
            stack.extend(bvh.children(k))
            end = bvh.joints[k].end_site
            if end is not None:
                tips.append(positions[:, k] @ axes.T * unit_m
                            + np.einsum("fij,j->fi", np.einsum("ij,fjk->fik", axes,
                                        rotations[:, k]), end * unit_m))  # fmt: skip
        hand_tips = [mean_in(f"hand_{s}", t) for t in tips]
        end_points[f"hand_tip_{s}"] = max(hand_tips, key=lambda v: float(np.linalg.norm(v)))

    skeleton = ClipSkeleton(offsets_m=offsets, end_points_m=end_points, name=name)
    n = frames.shape[0]
    times = np.arange(n) * bvh.frame_time_s
    motion = Motion(
        times_s=times,
        dof_names=DOF_NAMES,
        angles_rad=np.stack([angles[d] for d in DOF_NAMES], axis=1),
        root_pos_m=origin["pelvis"],
        root_quat_wxyz=matrix_to_quat_wxyz(frame["pelvis"]),
        cycle_u=np.zeros(n),
        meta={"source": "mocap", "clip": name},
    )
    facts = {
        "unit_m": unit_m,
        "dropped_leading_frames": dropped,
        "residual": residual,
        "axes": axes,
        "hinge_axes": hinge_dirs,
    }
    return motion, skeleton, facts
