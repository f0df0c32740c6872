"""The male and female runners' bodies: anthropometric tables -> a MuJoCo model (MjSpec).

Segment masses, lengths, centres of mass and radii of gyration come from de Leva (1996),
"Adjustments to Zatsiorsky-Seluyanov's segment inertia parameters", J. Biomech. 29(9):1223-1230,
Table 4 (young adult athletes; male 73.0 kg / 1.741 m, female 61.9 kg / 1.735 m). The trunk is split
as de Leva's upper (UPT), middle (MPT) and lower (LPT) trunk: the pelvis body is the LPT, the torso
body above the waist joint is MPT + UPT. Breadths (hip and shoulder joint spacing, segment radii)
are not in de Leva's table; they are the values stated in `_BREADTHS_M` (typical adult values, e.g.
NASA-STD-3000 anthropometry rounded), used only for joint placement and collision shapes.

Joint layout and signs are those of `simulation.core.dofs`. Every DOF has one actuator named after
it:
a `general` actuator that is a PD servo at the physics rate, torque = kp (ctrl - q) - kd qdot,
clamped to the joint's human torque limit (`forcerange`). The feet touch the ground only through
four spheres each (heel and ball, medial and lateral; condim 4: torsional friction; contact
softness and whether the legs collide with each other are a runner's params' `[body]` table,
`Contact`); what is drawn of a foot is those spheres' hull. Arms collide with the torso, pelvis
and thighs; nothing else collides with the body itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from simulation.core.dofs import DOF_NAMES, JOINT_AXES, JOINT_RANGES_RAD, SIDES
from simulation.core.vocabulary import RUNNERS

# Physics step: 1/900 s divides the 30 fps video frame exactly (30 steps per frame).
TIMESTEP_S: float = 1.0 / 900.0
GRAVITY_M_S2: float = -9.81

FOOT_SPHERE_RADIUS_M = 0.025
# The feet's ground contact (time constant s, damping ratio): MuJoCo's default unless a runner's
# params say otherwise (`Contact`).
FOOT_CONTACT_SOLREF = (0.02, 1.0)
# Stiffer and more damped: under a 3-body-weight stance force the default lets the spheres sink
# 1.4 to 2.0 cm into the floor (95th percentile over stance frames), which a viewer sees as feet
# in the ground; this keeps them under 0.4 cm, and the damping keeps the stiffer contact's
# stance-force peaks near the default's (male 2.95, female 3.40 body weights). The time
# constant stays above twice the physics step, MuJoCo's lower bound for a stable contact.
FIRM_FOOT_CONTACT_SOLREF = (0.004, 2.0)


@dataclass(frozen=True)
class Contact:
    """The body's contact physics, a runner's params' `[body]` table (tuned with the controller:
    a gait tuned on one contact does not run on another)."""
    foot_solref: tuple[float, float] = FOOT_CONTACT_SOLREF
    # The legs collide with each other (thighs, shanks, the feet's drawn soles), so that the
    # drawn legs cannot pass through each other.
    leg_collisions: bool = False

    @classmethod
    def from_dict(cls, values: dict) -> Contact:
        unknown = sorted(set(values) - {"foot_solref", "leg_collisions"})
        if unknown:
            raise ValueError(f"unknown [body] setting(s): {', '.join(unknown)}")
        solref = tuple(float(v) for v in values.get("foot_solref", FOOT_CONTACT_SOLREF))
        if len(solref) != 2 or not (2 * TIMESTEP_S <= solref[0] <= 1.0 and solref[1] > 0):
            raise ValueError(
                f"[body] foot_solref: (time constant s >= {2 * TIMESTEP_S:.4f}, damping ratio "
                f"> 0), got {values.get('foot_solref')!r}")
        return cls(foot_solref=(solref[0], solref[1]),
                   leg_collisions=bool(values.get("leg_collisions", False)))

    def to_dict(self) -> dict:
        return {"foot_solref": list(self.foot_solref), "leg_collisions": self.leg_collisions}
FOOT_TORSIONAL_FRICTION = 0.02
FOOT_SLIDING_FRICTION = 1.0

# de Leva (1996) Table 4. Per segment: mass (% of body mass), length (mm), CoM (% of length from the
# proximal end point), radii of gyration (% of length) about the sagittal (x), transverse (y) and
# longitudinal (z) axes. End points: head VERT-CERV (CoM from VERT), UPT CERV-XYPH, MPT XYPH-OMPH,
# LPT OMPH-MIDH, upper arm SJC-EJC, forearm EJC-WJC, hand WJC-MET3, thigh HJC-KJC, shank KJC-LMAL,
# foot HEEL-TTIP.
_SEGMENTS = ("head", "upt", "mpt", "lpt", "upperarm", "forearm", "hand", "thigh", "shank", "foot")

DE_LEVA_1996: dict[str, dict[str, tuple[float, float, float, float, float, float]]] = {
    "male": {
        #             mass%  len_mm  com%   r_x%  r_y%  r_z%
        "head": (6.94, 242.9, 59.76, 36.2, 37.6, 31.2),
        "upt": (15.96, 242.1, 29.99, 71.6, 45.4, 65.9),
        "mpt": (16.33, 215.5, 45.02, 48.2, 38.3, 46.8),
        "lpt": (11.17, 145.7, 61.15, 61.5, 55.1, 58.7),
        "upperarm": (2.71, 281.7, 57.72, 28.5, 26.9, 15.8),
        "forearm": (1.62, 268.9, 45.74, 27.6, 26.5, 12.1),
        "hand": (0.61, 86.2, 79.00, 62.8, 51.3, 40.1),
        "thigh": (14.16, 422.2, 40.95, 32.9, 32.9, 14.9),
        "shank": (4.33, 434.0, 44.59, 25.5, 24.9, 10.3),
        "foot": (1.37, 258.1, 44.15, 25.7, 24.5, 12.4),
    },
    "female": {
        "head": (6.68, 243.7, 58.94, 33.0, 35.9, 31.8),
        "upt": (15.45, 228.0, 20.77, 74.6, 50.2, 71.8),
        "mpt": (14.65, 205.3, 45.12, 43.3, 35.4, 41.5),
        "lpt": (12.47, 181.5, 49.20, 43.3, 40.2, 44.4),
        "upperarm": (2.55, 275.1, 57.54, 27.8, 26.0, 14.8),
        "forearm": (1.38, 264.3, 45.59, 26.1, 25.7, 9.4),
        "hand": (0.56, 78.0, 74.74, 53.1, 45.4, 33.5),
        "thigh": (14.78, 368.5, 36.12, 36.9, 36.4, 16.2),
        "shank": (4.81, 432.3, 44.16, 27.1, 26.7, 9.3),
        "foot": (1.29, 228.3, 40.14, 29.9, 27.9, 13.9),
    },
}
BODY_MASS_KG = {"male": 73.0, "female": 61.9}
STATURE_M = {"male": 1.741, "female": 1.735}

# Not in de Leva: joint spacing and collision radii (m). Hip joint centres sit +-hip_half_width
# from the midline, shoulder joint centres +-shoulder_half_width and shoulder_drop below C7.
_BREADTHS_M = {
    "male": {
        "hip_half_width": 0.085, "shoulder_half_width": 0.185, "shoulder_drop": 0.045,
        "ankle_height": 0.070, "heel_back": 0.050, "foot_half_width": 0.040,
        "torso_half_depth": 0.095, "torso_half_width": 0.125, "pelvis_half_width": 0.13,
        "head_radius": 0.095, "upperarm_radius": 0.045, "forearm_radius": 0.037,
        "hand_radius": 0.035, "thigh_radius": 0.065, "shank_radius": 0.050,
    },
    "female": {
        "hip_half_width": 0.090, "shoulder_half_width": 0.165, "shoulder_drop": 0.045,
        "ankle_height": 0.066, "heel_back": 0.045, "foot_half_width": 0.036,
        "torso_half_depth": 0.090, "torso_half_width": 0.115, "pelvis_half_width": 0.14,
        "head_radius": 0.090, "upperarm_radius": 0.040, "forearm_radius": 0.033,
        "hand_radius": 0.032, "thigh_radius": 0.065, "shank_radius": 0.047,
    },
}  # fmt: skip

# Human-range torque limits (N m) for the male runner, after the feasibility study's limits
# (Anderson et al. 2007 isokinetic strength, rounded); the female runner's are scaled by body mass.
_TORQUE_LIMIT_MALE_NM = {
    "waist": 250.0, "neck": 30.0, "shoulder": 60.0, "elbow": 40.0, "wrist": 10.0,
    "hip_z": 100.0, "hip_x": 200.0, "hip_y": 250.0, "knee": 250.0,
    "ankle_y": 220.0, "ankle_x": 80.0,
}  # fmt: skip

# Default PD gains (kp N m/rad, kd N m s/rad) per joint kind; the controller's parameters
# scale them.
DEFAULT_GAINS = {
    "waist": (400.0, 40.0), "neck": (40.0, 4.0), "shoulder": (120.0, 8.0), "elbow": (60.0, 4.0),
    "wrist": (8.0, 0.5), "hip_z": (300.0, 20.0), "hip_x": (500.0, 40.0), "hip_y": (500.0, 40.0),
    "knee": (500.0, 35.0), "ankle_y": (300.0, 20.0), "ankle_x": (150.0, 10.0),
}  # fmt: skip

# Rotor-like inertia (kg m^2) added per joint: keeps the light distal segments stable under stiff
# servos at the 1/900 s step; small against the segments' own inertia.
_ARMATURE = {"wrist": 0.005, "neck": 0.01, "elbow": 0.01, "shoulder": 0.01}
_DEFAULT_ARMATURE = 0.02
_JOINT_DAMPING_NMS = 0.5

# Collision bits: the ground touches the feet's spheres and any fallen body part; arms touch the
# torso, pelvis and thighs; with `Contact.leg_collisions`, legs touch the other leg.
_GROUND_BIT, _ARM_BIT, _LEG_BIT = 1, 2, 4


class UnknownRunnerError(ValueError):
    """A runner name that is not one of RUNNERS."""


def check_runner(runner: str) -> str:
    if runner not in RUNNERS:
        raise UnknownRunnerError(f"runner must be one of {', '.join(RUNNERS)}; got {runner!r}")
    return runner


def joint_kind(dof: str) -> str:
    """The key of a DOF in the torque-limit and gain tables (`hip_l_y` -> `hip_y`)."""
    joint = dof.split("_")[0]
    if joint in ("hip", "ankle"):
        return f"{joint}_{dof.split('_')[-1]}"
    return joint


def torque_limit_nm(runner: str, dof: str) -> float:
    scale = BODY_MASS_KG[check_runner(runner)] / BODY_MASS_KG["male"]
    return _TORQUE_LIMIT_MALE_NM[joint_kind(dof)] * scale


@dataclass(frozen=True)
class Segment:
    mass_kg: float
    length_m: float
    com_frac: float
    inertia_kg_m2: tuple[float, float, float]


def segment(runner: str, name: str) -> Segment:
    """One de Leva segment in SI units, inertia about its CoM along the body axes (x, y, z)."""
    mass_pct, length_mm, com_pct, rx, ry, rz = DE_LEVA_1996[check_runner(runner)][name]
    mass = BODY_MASS_KG[runner] * mass_pct / 100.0
    length = length_mm / 1000.0
    inertia = tuple(mass * (r / 100.0 * length) ** 2 for r in (rx, ry, rz))
    return Segment(mass, length, com_pct / 100.0, inertia)  # type: ignore[arg-type]


def _combine(
    parts: list[tuple[float, np.ndarray, tuple[float, float, float]]],
) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, CoM and diagonal inertia about the CoM of rigidly joined parts (parallel axis)."""
    mass = sum(m for m, _, _ in parts)
    com = sum(m * c for m, c, _ in parts) / mass
    inertia = np.zeros(3)
    for m, c, i in parts:
        d = c - com
        inertia += np.asarray(i) + m * (np.dot(d, d) - d**2)
    return mass, com, inertia


@dataclass(frozen=True)
class Geometry:
    """Derived lengths of one runner (m): what the controller and the fall check need."""
    thigh_m: float
    shank_m: float
    ankle_height_m: float
    standing_pelvis_height_m: float
    lpt_m: float
    torso_m: float
    mass_kg: float


def geometry(runner: str) -> Geometry:
    br = _BREADTHS_M[check_runner(runner)]
    thigh, shank = segment(runner, "thigh").length_m, segment(runner, "shank").length_m
    upt, mpt = segment(runner, "upt").length_m, segment(runner, "mpt").length_m
    return Geometry(
        thigh_m=thigh,
        shank_m=shank,
        ankle_height_m=br["ankle_height"],
        standing_pelvis_height_m=thigh + shank + br["ankle_height"],
        lpt_m=segment(runner, "lpt").length_m,
        torso_m=upt + mpt,
        mass_kg=BODY_MASS_KG[runner],
    )


def _set_inertial(body: mujoco.MjsBody, mass: float, com: np.ndarray, inertia: np.ndarray) -> None:
    body.mass = float(mass)
    body.ipos = [float(v) for v in com]
    body.inertia = [float(v) for v in inertia]
    body.explicitinertial = True


def _add_hinges(body: mujoco.MjsBody, dofs: list[str]) -> None:
    for dof in dofs:
        kind = joint_kind(dof).split("_")[0]
        body.add_joint(
            name=dof,
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=list(JOINT_AXES[dof]),
            range=list(JOINT_RANGES_RAD[dof]),
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            armature=_ARMATURE.get(kind, _DEFAULT_ARMATURE),
            damping=_JOINT_DAMPING_NMS,
        )


def _capsule(
    body: mujoco.MjsBody,
    name: str,
    start: list[float],
    end: list[float],
    radius: float,
    contype: int,
    conaffinity: int,
) -> None:
    body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        fromto=[*start, *end],
        size=[radius, 0, 0],
        contype=contype,
        conaffinity=conaffinity,
        density=0.0,
        rgba=[0.75, 0.72, 0.68, 1.0],
    )


def build_spec(runner: str, contact: Contact | None = None) -> mujoco.MjSpec:
    """The runner's model with a floor: free root at the pelvis, DOFs and actuators as DOF_NAMES;
    `contact` its contact physics (default: `Contact()`)."""
    check_runner(runner)
    contact = contact or Contact()
    br = _BREADTHS_M[runner]
    geo = geometry(runner)
    spec = mujoco.MjSpec()
    spec.modelname = f"stridelab_{runner}"
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.compiler.degree = False  # joint ranges are in radians
    spec.option.timestep = TIMESTEP_S
    spec.option.gravity = [0.0, 0.0, GRAVITY_M_S2]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 720

    world = spec.worldbody
    world.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0, 0, 0.05],
        contype=_GROUND_BIT,
        conaffinity=_GROUND_BIT,
        friction=[FOOT_SLIDING_FRICTION, FOOT_TORSIONAL_FRICTION, 0.0001],
        solref=list(contact.foot_solref),
        rgba=[0.55, 0.6, 0.55, 1.0],
    )
    world.add_light(name="sun", pos=[0, 0, 6], dir=[0, 0, -1])

    body_only = (_GROUND_BIT, 0)
    arm_target = (_GROUND_BIT, _ARM_BIT)
    arm_geom = (_GROUND_BIT | _ARM_BIT, 0)

    # Pelvis (LPT): origin at MIDH, the midpoint of the hip joint centres.
    lpt = segment(runner, "lpt")
    pelvis = world.add_body(name="pelvis", pos=[0, 0, geo.standing_pelvis_height_m])
    pelvis.add_freejoint(name="root")
    _set_inertial(
        pelvis, lpt.mass_kg, np.array([0, 0, (1 - lpt.com_frac) * lpt.length_m]), lpt.inertia_kg_m2
    )
    pelvis.add_geom(
        name="pelvis_geom",
        type=mujoco.mjtGeom.mjGEOM_ELLIPSOID,
        pos=[0, 0, 0.5 * lpt.length_m],
        size=[br["torso_half_depth"], br["pelvis_half_width"], 0.6 * lpt.length_m],
        contype=arm_target[0],
        conaffinity=arm_target[1],
        density=0.0,
        rgba=[0.3, 0.35, 0.6, 1.0],
    )
    pelvis.add_site(name="pelvis_site", pos=[0, 0, 0])

    # Torso (MPT + UPT): origin at OMPH, where the waist joint is; C7 (CERV) at its top.
    upt, mpt = segment(runner, "upt"), segment(runner, "mpt")
    torso_len = geo.torso_m
    torso = pelvis.add_body(name="torso", pos=[0, 0, lpt.length_m])
    _add_hinges(torso, ["waist_z", "waist_x", "waist_y"])
    mass, com, inertia = _combine(
        [
            (mpt.mass_kg, np.array([0, 0, (1 - mpt.com_frac) * mpt.length_m]), mpt.inertia_kg_m2),
            (upt.mass_kg, np.array([0, 0, torso_len - upt.com_frac * upt.length_m]),
             upt.inertia_kg_m2),
        ]
    )  # fmt: skip
    _set_inertial(torso, mass, com, inertia)
    torso.add_geom(
        name="torso_geom",
        type=mujoco.mjtGeom.mjGEOM_ELLIPSOID,
        pos=[0, 0, 0.5 * torso_len],
        size=[br["torso_half_depth"], br["torso_half_width"], 0.5 * torso_len],
        contype=arm_target[0],
        conaffinity=arm_target[1],
        density=0.0,
        rgba=[0.3, 0.35, 0.6, 1.0],
    )
    torso.add_site(name="torso_site", pos=[0, 0, torso_len])

    head_seg = segment(runner, "head")
    head = torso.add_body(name="head", pos=[0, 0, torso_len])
    _add_hinges(head, ["neck_x", "neck_y"])
    head_com_up = (1 - head_seg.com_frac) * head_seg.length_m
    _set_inertial(head, head_seg.mass_kg, np.array([0, 0, head_com_up]), head_seg.inertia_kg_m2)
    head.add_geom(
        name="head_geom",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        pos=[0, 0, head_com_up + 0.02],
        size=[br["head_radius"], 0, 0],
        contype=body_only[0],
        conaffinity=body_only[1],
        density=0.0,
        rgba=[0.8, 0.7, 0.6, 1.0],
    )

    for side in SIDES:
        s = 1.0 if side == "l" else -1.0
        _build_arm(spec, torso, runner, side, s, br, torso_len, arm_geom)
        _build_leg(pelvis, runner, side, s, br, body_only, arm_target, contact)

    for dof in DOF_NAMES:
        kp, kd = DEFAULT_GAINS[joint_kind(dof)]
        limit = torque_limit_nm(runner, dof)
        act = spec.add_actuator(
            name=dof,
            target=dof,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            gaintype=mujoco.mjtGain.mjGAIN_FIXED,
            biastype=mujoco.mjtBias.mjBIAS_AFFINE,
            forcelimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            forcerange=[-limit, limit],
            ctrllimited=mujoco.mjtLimited.mjLIMITED_FALSE,
        )
        act.gainprm = [kp] + [0.0] * 9
        act.biasprm = [0.0, -kp, -kd] + [0.0] * 7
    for side in SIDES:
        spec.add_sensor(
            name=f"touch_{side}",
            type=mujoco.mjtSensor.mjSENS_TOUCH,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=f"foot_{side}_touch",
        )
    return spec


def _build_arm(
    spec: mujoco.MjSpec,
    torso: mujoco.MjsBody,
    runner: str,
    side: str,
    s: float,
    br: dict[str, float],
    torso_len: float,
    arm_geom: tuple[int, int],
) -> None:
    del spec
    ua, fa, hd = (segment(runner, n) for n in ("upperarm", "forearm", "hand"))
    upper = torso.add_body(
        name=f"upperarm_{side}",
        pos=[0, s * br["shoulder_half_width"], torso_len - br["shoulder_drop"]],
    )
    _add_hinges(upper, [f"shoulder_{side}_z", f"shoulder_{side}_x", f"shoulder_{side}_y"])
    _set_inertial(upper, ua.mass_kg, np.array([0, 0, -ua.com_frac * ua.length_m]), ua.inertia_kg_m2)
    r = br["upperarm_radius"]
    # The upper arm does not collide (it is the torso's child and overlaps the shoulder by design).
    _capsule(
        upper, f"upperarm_{side}_geom", [0, 0, -r], [0, 0, -ua.length_m + r], r, _GROUND_BIT, 0
    )

    fore = upper.add_body(name=f"forearm_{side}", pos=[0, 0, -ua.length_m])
    _add_hinges(fore, [f"elbow_{side}_y"])
    _set_inertial(fore, fa.mass_kg, np.array([0, 0, -fa.com_frac * fa.length_m]), fa.inertia_kg_m2)
    r = br["forearm_radius"]
    _capsule(fore, f"forearm_{side}_geom", [0, 0, -r], [0, 0, -fa.length_m], r, *arm_geom)

    hand = fore.add_body(name=f"hand_{side}", pos=[0, 0, -fa.length_m])
    _add_hinges(hand, [f"wrist_{side}_x", f"wrist_{side}_y"])
    _set_inertial(hand, hd.mass_kg, np.array([0, 0, -hd.com_frac * hd.length_m]), hd.inertia_kg_m2)
    hand.add_geom(
        name=f"hand_{side}_geom",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        pos=[0, 0, -hd.com_frac * hd.length_m],
        size=[br["hand_radius"], 0, 0],
        contype=arm_geom[0],
        conaffinity=arm_geom[1],
        density=0.0,
        rgba=[0.8, 0.7, 0.6, 1.0],
    )
    hand.add_site(name=f"hand_{side}_site", pos=[0, 0, -hd.com_frac * hd.length_m])


def _build_leg(
    pelvis: mujoco.MjsBody,
    runner: str,
    side: str,
    s: float,
    br: dict[str, float],
    body_only: tuple[int, int],
    arm_target: tuple[int, int],
    contact: Contact,
) -> None:
    leg = _LEG_BIT if contact.leg_collisions else 0
    th, sh, ft = (segment(runner, n) for n in ("thigh", "shank", "foot"))
    thigh = pelvis.add_body(name=f"thigh_{side}", pos=[0, s * br["hip_half_width"], 0])
    _add_hinges(thigh, [f"hip_{side}_z", f"hip_{side}_x", f"hip_{side}_y"])
    _set_inertial(thigh, th.mass_kg, np.array([0, 0, -th.com_frac * th.length_m]), th.inertia_kg_m2)
    r = br["thigh_radius"]
    _capsule(thigh, f"thigh_{side}_geom", [0, 0, -0.05], [0, 0, -th.length_m + r], r,
             arm_target[0] | leg, arm_target[1] | leg)  # fmt: skip

    shank = thigh.add_body(name=f"shank_{side}", pos=[0, 0, -th.length_m])
    _add_hinges(shank, [f"knee_{side}_y"])
    _set_inertial(shank, sh.mass_kg, np.array([0, 0, -sh.com_frac * sh.length_m]), sh.inertia_kg_m2)
    r = br["shank_radius"]
    _capsule(shank, f"shank_{side}_geom", [0, 0, -r], [0, 0, -sh.length_m + r], r,
             body_only[0] | leg, body_only[1] | leg)  # fmt: skip

    # Foot: origin at the ankle joint (LMAL), heel `heel_back` behind it, toe tip ahead.
    foot = shank.add_body(name=f"foot_{side}", pos=[0, 0, -sh.length_m])
    _add_hinges(foot, [f"ankle_{side}_y", f"ankle_{side}_x"])
    heel_x = -br["heel_back"]
    toe_x = heel_x + ft.length_m
    com = np.array([heel_x + ft.com_frac * ft.length_m, 0, -0.5 * br["ankle_height"]])
    # de Leva's foot axes: its long axis is x here, so longitudinal radius -> x, sagittal -> z.
    ix, iy, iz = ft.inertia_kg_m2
    _set_inertial(foot, ft.mass_kg, com, np.array([iz, iy, ix]))
    # Ground contact: spheres at the heel and the ball, medial and lateral, all centred at one
    # height. The drawn foot is their hull (a capsule along each edge through the spheres, a
    # plate between them up to the ankle's height), so no drawn part reaches lower than the
    # spheres that carry the weight, however the foot is pitched or rolled. It ends at the
    # ball's front, 3.5 cm short of the toe tip: the foot is one rigid body with no toe joint,
    # so drawn toes would pass through the floor at push-off, and toe contact spheres catch
    # the floor in swing (both tuned gaits fall within 5 s with them).
    rad = FOOT_SPHERE_RADIUS_M
    z = -br["ankle_height"] + rad
    heel_c, ball_c = heel_x + rad, toe_x - 0.06
    edge_y = br["foot_half_width"] - rad
    edges = (("in", -s * edge_y), ("out", s * edge_y))
    plate_top = -0.15 * br["ankle_height"]
    foot.add_geom(
        name=f"foot_{side}_geom",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[0.5 * (heel_c + ball_c), 0, 0.5 * (z + plate_top)],
        size=[0.5 * (ball_c - heel_c), edge_y, 0.5 * (plate_top - z)],
        contype=0,
        conaffinity=0,
        density=0.0,
        rgba=[0.25, 0.25, 0.25, 1.0],
    )
    for tag, x in (("heel", heel_c), ("ball", ball_c)):
        for edge, y in edges:
            foot.add_geom(
                name=f"foot_{side}_{tag}_{edge}",
                type=mujoco.mjtGeom.mjGEOM_SPHERE,
                pos=[x, y, z],
                size=[rad, 0, 0],
                contype=_GROUND_BIT,
                conaffinity=0,
                condim=4,
                friction=[FOOT_SLIDING_FRICTION, FOOT_TORSIONAL_FRICTION, 0.0001],
                solref=list(contact.foot_solref),
                density=0.0,
                rgba=[0.2, 0.2, 0.2, 1.0],
            )
    for edge, y in edges:
        foot.add_geom(
            name=f"foot_{side}_sole_{edge}",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[heel_c, y, z, ball_c, y, z],
            size=[rad, 0, 0],
            contype=leg,
            conaffinity=leg,
            density=0.0,
            rgba=[0.25, 0.25, 0.25, 1.0],
        )
    foot.add_site(name=f"foot_{side}_site", pos=[0.5 * (heel_x + ball_c), 0, -br["ankle_height"]])
    # The touch sensor's volume encloses the four spheres' ground contacts: it reads the foot's
    # normal ground force (N), which on the flat floor is its vertical ground reaction.
    foot.add_site(
        name=f"foot_{side}_touch",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[0.5 * (heel_x + ball_c), 0, -br["ankle_height"]],
        size=[0.5 * (ball_c - heel_x) + 2 * rad, br["foot_half_width"] + rad, 2 * rad],
        rgba=[0, 0, 0, 0],
    )


def build_model(runner: str) -> mujoco.MjModel:
    return build_spec(runner).compile()


def foot_geom_names(side: str) -> tuple[str, ...]:
    """The foot's ground-contact spheres."""
    return tuple(f"foot_{side}_{t}_{e}" for t in ("heel", "ball") for e in ("in", "out"))
