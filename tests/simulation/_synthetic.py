"""A small synthetic runner for the render and precompute tests: a capsule body with the DOF names
of simulation.core.dofs (arms, legs, waist) and a periodic joint-space motion."""

from __future__ import annotations

import numpy as np

from simulation.core.motion import Motion

ARM = ("shoulder_{s}_z", "shoulder_{s}_x", "shoulder_{s}_y", "elbow_{s}_y")
LEG = ("hip_{s}_y", "knee_{s}_y", "ankle_{s}_y")
DOFS = ("waist_y", *[d.format(s=s) for s in "lr" for d in ARM + LEG])
CYCLE_S = 0.45
HIP_HEIGHT_M = 0.95


def body_spec():
    import mujoco

    hinge = mujoco.mjtJoint.mjJNT_HINGE
    capsule = mujoco.mjtGeom.mjGEOM_CAPSULE
    spec = mujoco.MjSpec()
    pelvis = spec.worldbody.add_body(name="pelvis", pos=[0, 0, HIP_HEIGHT_M])
    pelvis.add_freejoint(name="root")
    pelvis.add_geom(type=capsule, size=[0.1, 0, 0], fromto=[0, -0.08, 0, 0, 0.08, 0])
    torso = pelvis.add_body(name="torso", pos=[0, 0, 0.12])
    torso.add_joint(name="waist_y", type=hinge, axis=[0, 1, 0])
    torso.add_geom(type=capsule, size=[0.1, 0, 0], fromto=[0, 0, 0.05, 0, 0, 0.45])
    torso.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.1, 0, 0], pos=[0, 0, 0.68])
    for side, y in (("l", 1.0), ("r", -1.0)):
        upper = torso.add_body(name=f"upperarm_{side}", pos=[0, 0.22 * y, 0.45])
        for dof, axis in zip(ARM[:3], ([0, 0, y], [y, 0, 0], [0, -1, 0]), strict=True):
            upper.add_joint(name=dof.format(s=side), type=hinge, axis=axis)
        upper.add_geom(type=capsule, size=[0.04, 0, 0], fromto=[0, 0, -0.02, 0, 0, -0.28])
        fore = upper.add_body(name=f"forearm_{side}", pos=[0, 0, -0.3])
        fore.add_joint(name=f"elbow_{side}_y", type=hinge, axis=[0, -1, 0])
        fore.add_geom(type=capsule, size=[0.035, 0, 0], fromto=[0, 0, -0.02, 0, 0, -0.26])
        thigh = pelvis.add_body(name=f"thigh_{side}", pos=[0, 0.1 * y, -0.02])
        thigh.add_joint(name=f"hip_{side}_y", type=hinge, axis=[0, -1, 0])
        thigh.add_geom(type=capsule, size=[0.06, 0, 0], fromto=[0, 0, -0.05, 0, 0, -0.4])
        shank = thigh.add_body(name=f"shank_{side}", pos=[0, 0, -0.45])
        shank.add_joint(name=f"knee_{side}_y", type=hinge, axis=[0, 1, 0])
        shank.add_geom(type=capsule, size=[0.045, 0, 0], fromto=[0, 0, -0.04, 0, 0, -0.38])
        foot = shank.add_body(name=f"foot_{side}", pos=[0, 0, -0.43])
        foot.add_joint(name=f"ankle_{side}_y", type=hinge, axis=[0, -1, 0])
        foot.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.1, 0.04, 0.02], pos=[0.05, 0, -0.03])
    return spec


def motion(duration_s: float = 1.0, fps: float = 30.0, speed_m_s: float = 3.0,
           slide_m_s: float = 0.0) -> Motion:
    """Arms and legs swinging in antiphase; with `slide_m_s` the whole body also slides, so the
    planted foot skates at that speed."""
    n = int(round(duration_s * fps))
    t = np.arange(n) / fps
    u = t / CYCLE_S
    phase = 2 * np.pi * u
    angles = np.zeros((n, len(DOFS)))
    col = {d: i for i, d in enumerate(DOFS)}
    for side, sign in (("l", 1.0), ("r", -1.0)):
        angles[:, col[f"shoulder_{side}_y"]] = sign * 0.6 * np.sin(phase)
        angles[:, col[f"shoulder_{side}_x"]] = 0.15 + 0.05 * np.sin(2 * phase)
        angles[:, col[f"shoulder_{side}_z"]] = 0.1 * np.cos(phase)
        angles[:, col[f"elbow_{side}_y"]] = 1.4 + 0.3 * np.sin(phase + 0.5)
        angles[:, col[f"hip_{side}_y"]] = -sign * 0.5 * np.sin(phase)
        angles[:, col[f"knee_{side}_y"]] = 0.6 + 0.4 * np.sin(phase + sign * 1.0)
    root = np.zeros((n, 3))
    root[:, 0] = (speed_m_s + slide_m_s) * t
    root[:, 2] = HIP_HEIGHT_M - 0.02 + 0.02 * np.cos(2 * phase)
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    return Motion(times_s=t, dof_names=DOFS, angles_rad=angles, root_pos_m=root,
                  root_quat_wxyz=quat, cycle_u=u)
