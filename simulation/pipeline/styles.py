"""How a style draws the body (`--style`, `simulation.core.vocabulary.STYLES`), on the same poses
and with the same checks whatever the style.

- `capsule`: the body's own geoms.
- `mannequin`: visual-only geoms made from the body's own ones (an ellipsoid along each limb
  capsule, inside it, so no part reaches past the capsule; a neck; the torso and pelvis shapes in
  a shirt and shorts colour; a shoe over each foot whose sole is the foot's lowest point), the
  body's geoms hidden but still checked. The render model is never stepped, so the physics does
  not change.
- `stick`: lines between the joint centres and a head, drawn into the scene each frame.
- `point_light`: a dot at each joint centre (13, or 15 with the feet) on black: no floor, no
  sky, no shadow, the dots self-lit (Johansson 1973).

The joint centres are the origins of the bodies the joints move (shoulder = upper arm, ...),
which both kinds of body (the simulated runners', a clip's) name alike; the head is its first
geom's centre.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

# Geom groups of the render scene: what is drawn and what only the checks see.
SHOWN_GROUP = 0
STYLE_GROUP = 2
HIDDEN_GROUP = 3

SIDES = ("l", "r")
# With the scene's lights off a geom still gets this much of its colour as ambient light
# (OpenGL's global 0.2 and the headlight's 0.1 that build_scene sets), so an emission of the
# rest draws a dot in exactly its colour (a test finds each dot by it).
UNLIT_AMBIENT = 0.3
EMISSION = 1.0 - UNLIT_AMBIENT
JOINT_BODIES: dict[str, str] = {
    **{f"shoulder_{s}": f"upperarm_{s}" for s in SIDES},
    **{f"elbow_{s}": f"forearm_{s}" for s in SIDES},
    **{f"wrist_{s}": f"hand_{s}" for s in SIDES},
    **{f"hip_{s}": f"thigh_{s}" for s in SIDES},
    **{f"knee_{s}": f"shank_{s}" for s in SIDES},
    **{f"ankle_{s}": f"foot_{s}" for s in SIDES},
}
# The feet's dots: a clip body's toe site, else the simulated runner's mid-sole site.
FOOT_SITES = {s: (f"site_toe_{s}", f"foot_{s}_site") for s in SIDES}
STICK_LINES: tuple[tuple[str, str], ...] = (
    ("head", "neck"), ("neck", "mid_hip"), ("shoulder_l", "shoulder_r"), ("hip_l", "hip_r"),
    *((f"shoulder_{s}", f"elbow_{s}") for s in SIDES),
    *((f"elbow_{s}", f"wrist_{s}") for s in SIDES),
    *((f"hip_{s}", f"knee_{s}") for s in SIDES),
    *((f"knee_{s}", f"ankle_{s}") for s in SIDES),
    *((f"ankle_{s}", f"foot_{s}") for s in SIDES),
)


class StyleError(ValueError):
    """A body a style cannot draw (a joint body it needs is missing)."""


def dot_names(feet: bool) -> tuple[str, ...]:
    """The point-light dots in a fixed order: head, then the joints left before right."""
    joints = ("shoulder", "elbow", "wrist", "hip", "knee", "ankle", *(("foot",) if feet else ()))
    return ("head", *(f"{j}_{s}" for j in joints for s in SIDES))


def _id(model: Any, kind: Any, name: str) -> int:
    return int(mujoco.mj_name2id(model, kind, name))


REQUIRED_POINTS = ("shoulder_l", "shoulder_r", "hip_l", "hip_r")


def joint_points(model: Any, data: Any, feet: bool = True) -> dict[str, np.ndarray]:
    """World positions (m) of the joint centres, the head, the feet and two derived points (the
    neck between the shoulders and mid_hip between the hips), after mj_kinematics. A body
    without hands or a head (a test body) has no dots there; one without shoulders and hips
    cannot be drawn (StyleError)."""
    out: dict[str, np.ndarray] = {}
    for point, body_name in JOINT_BODIES.items():
        body = _id(model, mujoco.mjtObj.mjOBJ_BODY, body_name)
        if body >= 0:
            out[point] = np.array(data.xpos[body])
    missing = [p for p in REQUIRED_POINTS if p not in out]
    if missing:
        raise StyleError(f"the body has no {', '.join(missing)} to draw a figure on")
    head = _id(model, mujoco.mjtObj.mjOBJ_BODY, "head")
    if head >= 0:
        geoms = [g for g in range(model.ngeom) if int(model.geom_bodyid[g]) == head]
        out["head"] = np.array(data.geom_xpos[geoms[0]] if geoms else data.xpos[head])
    if feet:
        for s in (s for s in SIDES if f"ankle_{s}" in out):
            site = next((i for i in (_id(model, mujoco.mjtObj.mjOBJ_SITE, n)
                                     for n in FOOT_SITES[s]) if i >= 0), -1)
            out[f"foot_{s}"] = (np.array(data.site_xpos[site]) if site >= 0
                                else out[f"ankle_{s}"].copy())
    out["neck"] = 0.5 * (out["shoulder_l"] + out["shoulder_r"])
    out["mid_hip"] = 0.5 * (out["hip_l"] + out["hip_r"])
    return out


def _push(scene: Any) -> Any:
    if scene.ngeom >= scene.maxgeom:
        raise StyleError("the scene has no room for the style's geoms")
    geom = scene.geoms[scene.ngeom]
    scene.ngeom += 1
    return geom


def _self_lit(geom: Any) -> None:
    # Shown as exactly their colour: no highlight, and emission up to full brightness.
    geom.emission = EMISSION
    geom.specular = 0.0
    geom.shininess = 0.0
    geom.reflectance = 0.0


def add_point_lights(scene: Any, points: dict[str, np.ndarray], names: tuple[str, ...],
                     radius_m: float, rgb: list[float] | dict[str, list[float]]) -> None:
    """One self-lit sphere per dot; `rgb` one colour, or a colour per dot name (tests)."""
    eye = np.eye(3).flatten()
    for name in (n for n in names if n in points):
        colour = rgb[name] if isinstance(rgb, dict) else rgb
        geom = _push(scene)
        mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_SPHERE, np.array([radius_m, 0, 0]),
                            points[name], eye, np.array([*colour, 1.0], dtype=np.float32))
        _self_lit(geom)


def add_stick_figure(scene: Any, points: dict[str, np.ndarray], line_radius_m: float,
                     head_radius_m: float, rgb: list[float]) -> None:
    rgba = np.array([*rgb, 1.0], dtype=np.float32)
    if "head" in points:
        head = _push(scene)
        mujoco.mjv_initGeom(head, mujoco.mjtGeom.mjGEOM_SPHERE, np.array([head_radius_m, 0, 0]),
                            points["head"], np.eye(3).flatten(), rgba)
    for start, end in STICK_LINES:
        if start not in points or end not in points:
            continue
        geom = _push(scene)
        mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3),
                            np.eye(3).flatten(), rgba)
        mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, line_radius_m,
                             points[start], points[end])


def _part_colour(body_name: str, colours: dict[str, Any]) -> list[float]:
    if body_name.startswith("foot"):
        return list(colours["shoe_rgb"])
    if body_name in ("torso",) or body_name.startswith("upperarm"):
        return list(colours["shirt_rgb"])
    if body_name == "pelvis" or body_name.startswith("thigh"):
        return list(colours["shorts_rgb"])
    return list(colours["skin_rgb"])


def add_mannequin(spec: Any, plain: Any, colours: dict[str, Any]) -> None:
    """Add the mannequin's visual-only geoms to `spec` (group STYLE_GROUP), from the compiled
    plain scene `plain` (the same body): per body, its geoms' shapes in the body's frame."""
    type_ = mujoco.mjtGeom
    bodies = {mujoco.mj_id2name(plain, mujoco.mjtObj.mjOBJ_BODY, b): b
              for b in range(1, plain.nbody)}
    for name, b in bodies.items():
        if not name:
            continue
        target = spec.body(name)
        if target is None:
            continue
        geoms = [g for g in range(plain.ngeom) if int(plain.geom_bodyid[g]) == b]
        if not geoms:
            continue
        rgba = [*_part_colour(name, colours), 1.0]
        if name.startswith("foot"):
            _add_shoe(target, plain, geoms, rgba)
            continue
        for g in geoms:
            kind = int(plain.geom_type[g])
            pos, quat, size = plain.geom_pos[g], plain.geom_quat[g], plain.geom_size[g]
            if kind == int(type_.mjGEOM_CAPSULE):
                # Inside the capsule (same ends, same girth): smooth, thickest mid-limb.
                semi = [size[0], size[0], size[1] + size[0]]
            elif kind == int(type_.mjGEOM_SPHERE):
                semi = [0.95 * size[0], 0.88 * size[0], 1.08 * size[0]]  # a head, not a ball
            elif kind == int(type_.mjGEOM_ELLIPSOID):
                semi = list(size)
            else:
                continue
            _visual(target, type_.mjGEOM_ELLIPSOID, semi, pos, quat, rgba)
        if name == "head":
            _add_neck(target, plain, geoms, colours)


def _visual(body: Any, kind: Any, size: list[float], pos: Any, quat: Any, rgba: list[float],
            ) -> None:
    geom = body.add_geom(type=kind, size=[float(v) for v in size], pos=[float(v) for v in pos],
                         quat=[float(v) for v in quat], rgba=rgba)
    geom.contype = 0
    geom.conaffinity = 0
    geom.density = 0.0
    geom.group = STYLE_GROUP


def _add_neck(head: Any, plain: Any, geoms: list[int], colours: dict[str, Any]) -> None:
    """A neck from the head body's origin (the neck joint) to the head's centre."""
    centre = plain.geom_pos[geoms[0]]
    radius = float(colours["neck_fraction"]) * float(plain.geom_size[geoms[0]][0])
    length = float(np.linalg.norm(centre))
    if length < 1e-6:
        return
    geom = head.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[radius, 0, 0],
                         fromto=[0.0, 0.0, 0.0, *(0.6 * np.asarray(centre, dtype=float))],
                         rgba=[*colours["skin_rgb"], 1.0])
    geom.contype = 0
    geom.conaffinity = 0
    geom.density = 0.0
    geom.group = STYLE_GROUP


def _add_shoe(foot: Any, plain: Any, geoms: list[int], rgba: list[float]) -> None:
    """A box over the foot's geoms in the foot's frame: their bounding box, so its sole is the
    foot's lowest point and the shoe rests on the floor exactly where the foot does."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for g in geoms:
        pos = np.asarray(plain.geom_pos[g], dtype=float)
        reach = float(plain.geom_rbound[g])
        kind = int(plain.geom_type[g])
        size = np.asarray(plain.geom_size[g], dtype=float)
        if kind == int(mujoco.mjtGeom.mjGEOM_BOX):
            half = np.abs(_rotation(plain.geom_quat[g])) @ size
        elif kind == int(mujoco.mjtGeom.mjGEOM_SPHERE):
            half = np.full(3, size[0])
        elif kind == int(mujoco.mjtGeom.mjGEOM_CAPSULE):
            axis = _rotation(plain.geom_quat[g])[:, 2]
            half = np.abs(axis) * size[1] + size[0]
        else:
            half = np.full(3, reach)
        lo, hi = np.minimum(lo, pos - half), np.maximum(hi, pos + half)
    _visual(foot, mujoco.mjtGeom.mjGEOM_BOX, list(0.5 * (hi - lo)), 0.5 * (hi + lo),
            [1.0, 0.0, 0.0, 0.0], rgba)


def _rotation(quat: Any) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, dtype=float))
    return out.reshape(3, 3)


def control_frame(frame: np.ndarray, control: str | None) -> np.ndarray:
    """A frame under a control: mirrored left-right or upside down (time reversal is the order
    the frames are drawn in, `MotionRenderer.frames(reverse=True)`)."""
    if control == "mirrored":
        return np.ascontiguousarray(frame[:, ::-1])
    if control == "inverted":
        return np.ascontiguousarray(frame[::-1])
    return frame
