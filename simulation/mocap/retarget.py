"""A clip on a runner's body: joint angles copied, the root path scaled by the ratio of the legs
so the feet do not skate, and the position error of the result against the clip's own joints."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import mujoco
import numpy as np

from simulation.bodies.humanoid import build_spec, geometry
from simulation.core.dofs import SIDES
from simulation.core.motion import Motion
from simulation.mocap.clips import Clip
from simulation.mocap.convert import ClipError


def retarget(motion: Motion, clip: Clip, runner: str) -> tuple[Motion, float]:
    """The clip's motion on a runner's body (`simulation.bodies`): joint angles copied, the root's
    path scaled by the ratio of the legs (hip to ankle joint), then lifted so that the body's
    lowest foot sphere, over all frames, just touches the floor. Returns the motion and the
    scale."""



    geo = geometry(runner)
    ratio = (geo.thigh_m + geo.shank_m) / clip.leg_length_m
    moved = replace(motion, root_pos_m=motion.root_pos_m * ratio)
    model = build_spec(runner).compile()
    heights = _lowest_foot_geom_z(model, moved)
    lift = -float(np.min(heights))
    moved = replace(moved, root_pos_m=moved.root_pos_m + np.array([0.0, 0.0, lift]))
    return moved, ratio


def _qpos(model: Any, motion: Motion) -> np.ndarray:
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
