"""Motion-capture clips: a BVH file -> a `Motion` in the DOF layout of `simulation.dofs`.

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
   `simulation.dofs`. What a chain cannot express (the twist of a 2-DOF joint, a knee's off-axis
   residual) is dropped and reported in `Clip.residual_rad`.
5. Root. The pelvis origin is the midpoint of the hip joint centres (as in `simulation.bodies`).
   Joints between our bodies that we do not model (the CMU spine's three joints, clavicles, two
   neck joints) are folded into constant offsets: each body's joint offset is the mean over the
   clip of the child joint's position in the parent's frame (the least-squares rigid fit).

The first frame of a CMU BVH is a calibration pose, not part of the motion; such leading frames are
found by their jump (see `leading_outliers`) and dropped.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from simulation.bvh import (
    Bvh,
    BvhError,
    euler_from_matrix,
    forward_kinematics,
    local_transforms,
    read_bvh,
)
from simulation.clip_body import ClipSkeleton, points_fk
from simulation.dofs import DOF_NAMES, SIDES
from simulation.motion import Motion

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


class ClipError(ValueError):
    """A clip that cannot be converted; the message names the file and what is missing."""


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


def rotation_log(matrix: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) of rotation matrices (..., 3, 3)."""
    from scipy.spatial.transform import Rotation

    flat = matrix.reshape(-1, 3, 3)
    return Rotation.from_matrix(flat).as_rotvec().reshape(matrix.shape[:-2] + (3,))


def matrix_to_quat_wxyz(matrix: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    quat = Rotation.from_matrix(matrix.reshape(-1, 3, 3)).as_quat(scalar_first=True)
    # One hemisphere, continuous in time: the renderer interpolates between frames.
    for k in range(1, quat.shape[0]):
        if np.dot(quat[k], quat[k - 1]) < 0:
            quat[k] = -quat[k]
    return quat.reshape(matrix.shape[:-2] + (4,))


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
    `simulation.dofs`); return the angles and the RMS (rad) of what the chain cannot express."""
    from simulation.dofs import JOINT_AXES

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
    from simulation.bvh import axis_rotation

    return axis_rotation(axis, angle)


# ------------------------------------------------------------------------------------ conversion


def leading_outliers(bvh: Bvh, joints: Mapping[str, str] = CMU_JOINTS, max_frames: int = 5) -> int:
    """How many leading frames are not part of the motion, like the calibration pose (repeated up
    to four times) that opens CMU's BVH files. The pose step between two frames is the largest
    rotation, over the joints we use and their ancestors, between their local rotations; if one of
    the first `max_frames` steps exceeds LEADING_OUTLIER_FACTOR times the 99th-percentile step of
    the frames after it (and LEADING_MIN_STEP_DEG), the frames up to that step are dropped."""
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
        threshold = max(
            LEADING_OUTLIER_FACTOR * float(np.percentile(step[j + 1 :], 99)), LEADING_MIN_STEP_DEG
        )
        if step[j] > threshold:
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
    from dataclasses import replace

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
            # knee flexion is about +y, elbow flexion about -y (simulation.dofs)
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
    from simulation.looping import point_contacts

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

    from simulation.clip_body import BODY_TREE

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


def load_clip(
    path: Path | str,
    *,
    leg_length_m: float = DEFAULT_LEG_LENGTH_M,
    joints: Mapping[str, str] = CMU_JOINTS,
) -> Clip:
    """Read and convert a BVH clip; its motion carries the gait's cycle coordinate (phase 0 at
    right-foot touchdown, from the clip's foot contacts)."""
    from dataclasses import replace

    from simulation.looping import LoopError, clip_cycle_u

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
    from simulation.looping import LoopError, periodicity_frames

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


def clip_body_spec(clip: Clip) -> Any:
    """The clip-proportioned body as a `mujoco.MjSpec` (see `simulation.clip_body`)."""
    from simulation.clip_body import clip_body_spec as build

    return build(clip.skeleton)


# ------------------------------------------------------------------------- noise on the clip


def apply_kinematic_noise(
    motion: Motion,
    signals: Mapping[str, Any],
    amplitude_rad_p2p: float,
    scale: Mapping[str, float],
) -> Motion:
    """The motion with `amplitude_rad_p2p * scale[dof] * signal(x)` added to each signal's DOF
    (injection `kinematic`): x is the motion's time (s) or cycle coordinate by the signal's domain.
    Nothing smooths it afterwards, which is why the paper prefers a sinusoid for motion capture."""
    from dataclasses import replace

    from simulation.noise import noise_rad

    dofs = tuple(signals)
    unknown = [d for d in dofs if d not in motion.dof_names]
    if unknown:
        raise ClipError(f"signals: the motion has no DOF {unknown[0]!r}")
    added = noise_rad(
        signals,
        times_s=motion.times_s,
        cycle_u=motion.cycle_u,
        amplitude_rad_p2p=amplitude_rad_p2p,
        scale=scale,
        dofs=dofs,
    )
    angles = motion.angles_rad.copy()
    for j, dof in enumerate(dofs):
        angles[:, motion.dof_names.index(dof)] += added[:, j]
    meta = dict(motion.meta)
    meta.update(injection="kinematic", amplitude_rad_p2p=float(amplitude_rad_p2p))
    return replace(motion, angles_rad=angles, meta=meta)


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
    from simulation.clip_body import body_frames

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
    perturbed DOF inside its range of motion (`simulation.dofs.JOINT_RANGES_RAD`, widened to the
    clip's own excursion where the recording already exceeds it) and keeps both hands out of the
    torso (where the recording does), scanned in steps of `step_rad`. Returns rad_p2p, the
    criterion that bound it and where."""
    from simulation.dofs import JOINT_RANGES_RAD
    from simulation.noise import noise_rad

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
    from dataclasses import replace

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


# ------------------------------------------------------------------------------ retargeting


def retarget(motion: Motion, clip: Clip, runner: str) -> tuple[Motion, float]:
    """The clip's motion on a runner's body (`simulation.bodies`): joint angles copied, the root's
    path scaled by the ratio of the legs (hip to ankle joint), then lifted so that the body's
    lowest foot sphere, over all frames, just touches the floor. Returns the motion and the
    scale."""
    from dataclasses import replace

    import mujoco

    from simulation.bodies import build_spec, geometry

    geo = geometry(runner)
    ratio = (geo.thigh_m + geo.shank_m) / clip.leg_length_m
    moved = replace(motion, root_pos_m=motion.root_pos_m * ratio)
    model = build_spec(runner).compile()
    heights = _lowest_foot_geom_z(model, moved)
    lift = -float(np.min(heights))
    moved = replace(moved, root_pos_m=moved.root_pos_m + np.array([0.0, 0.0, lift]))
    del mujoco
    return moved, ratio


def _qpos(model: Any, motion: Motion) -> np.ndarray:
    import mujoco

    out = np.tile(np.asarray(model.qpos0, dtype=float), (motion.n_frames, 1))
    root = model.jnt_qposadr[0]
    out[:, root : root + 3] = motion.root_pos_m
    out[:, root + 3 : root + 7] = motion.root_quat_wxyz
    for j, dof in enumerate(motion.dof_names):
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, dof)
        if jid < 0:
            raise ClipError(f"the body has no joint {dof!r}")
        out[:, model.jnt_qposadr[jid]] = motion.angles_rad[:, j]
    return out


def _lowest_foot_geom_z(model: Any, motion: Motion) -> np.ndarray:
    """Per frame, the lowest point (m) of the foot geoms (spheres: centre minus radius)."""
    import mujoco

    data = mujoco.MjData(model)
    foot_geoms = [
        g for g in range(model.ngeom)
        if (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or "").startswith("foot_")
        and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
    ]  # fmt: skip
    out = np.empty(motion.n_frames)
    for k, qpos in enumerate(_qpos(model, motion)):
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        out[k] = min(data.geom_xpos[g, 2] - model.geom_size[g, 0] for g in foot_geoms)
    return out


def body_points_m(model: Any, motion: Motion) -> dict[str, np.ndarray]:
    """World positions (T, 3) of the knee, ankle, elbow and wrist joints of a MuJoCo body whose
    bodies are named as in `simulation.bodies` (shank_l's origin is the knee, ...)."""
    import mujoco

    data = mujoco.MjData(model)
    names = {"knee": "shank", "ankle": "foot", "elbow": "forearm", "wrist": "hand",
             "hip": "thigh", "shoulder": "upperarm"}  # fmt: skip
    ids = {
        f"{p}_{s}": mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{b}_{s}")
        for p, b in names.items()
        for s in SIDES
    }
    out = {k: np.empty((motion.n_frames, 3)) for k in ids}
    for k, qpos in enumerate(_qpos(model, motion)):
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        for name, bid in ids.items():
            out[name][k] = data.xpos[bid]
    return out


def retarget_error_cm(clip: Clip, runner: str) -> dict[str, float]:
    """RMS distance (cm), per joint kind, between the runner's joints under the retargeted clip
    and the clip's own joints scaled by the same leg ratio about the root (what a body of the
    runner's proportions would have to reach to reproduce the clip exactly)."""
    from simulation.bodies import build_spec

    moved, ratio = retarget(clip.motion, clip, runner)
    model = build_spec(runner).compile()
    ours = body_points_m(model, moved)
    ref = clip.reference_points_m()
    root_ref = clip.motion.root_pos_m
    out: dict[str, float] = {}
    for kind in ("hip", "knee", "ankle", "shoulder", "elbow", "wrist"):
        errs = []
        for s in SIDES:
            target = moved.root_pos_m + ratio * (ref[f"{kind}_{s}"] - root_ref)
            errs.append(np.sum((ours[f"{kind}_{s}"] - target) ** 2, axis=1))
        out[kind] = float(np.sqrt(np.mean(np.concatenate(errs)))) * 100.0
    # the arm chain alone: elbow and wrist relative to the shoulder (torso proportions removed)
    for kind in ("elbow", "wrist"):
        errs = []
        for s in SIDES:
            ours_rel = ours[f"{kind}_{s}"] - ours[f"shoulder_{s}"]
            ref_rel = ratio * (ref[f"{kind}_{s}"] - ref[f"shoulder_{s}"])
            errs.append(np.sum((ours_rel - ref_rel) ** 2, axis=1))
        out[f"{kind}_from_shoulder"] = float(np.sqrt(np.mean(np.concatenate(errs)))) * 100.0
    out["leg_ratio"] = ratio
    return out
