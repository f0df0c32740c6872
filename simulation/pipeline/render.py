"""Render a `Motion` on a MuJoCo body: the stimulus scene, the camera that follows the runner, and
the per-frame geometry checks (penetration, foot skate) computed on the same poses that are drawn.

The motion's root and DOF angles are written into qpos by joint name, so any body whose hinge
joints carry DOF names (a clip body, the simulated runners) renders the same way. Rendering needs
`MUJOCO_GL=egl` set before MuJoCo is imported; EGL contexts break under fork, so worker processes
are spawned (see `simulation.pipeline`).
"""

from __future__ import annotations

import copy
import math
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from simulation.core.motion import Motion
from simulation.core.paths import RENDER_TOML
from simulation.core.vocabulary import CONTROLS, STYLES, VIEWS
from simulation.pipeline import styles as style_draw

FLOOR_NAME = "stridelab_floor"
# A geom more than this deep in the ground or in a body part it does not touch at rest counts as
# a penetration; below it, capsule contacts at the feet and joints are modelling slack.
PENETRATION_TOLERANCE_M = 0.01
# A foot within this distance of the ground counts as in stance for the skate measure.
STANCE_GAP_M = 0.01


class RenderError(ValueError):
    """Bad render settings or a motion that does not fit the body; the message names the field."""


@dataclass(frozen=True)
class RenderSettings:
    """The contents of render.toml (see there for the meaning and units of each value)."""
    raw: dict[str, Any]
    view: str = "side"
    style: str = "capsule"
    control: str | None = None  # a biological-motion control (vocabulary.CONTROLS) or None

    @property
    def camera(self) -> dict[str, Any]:
        return self.raw["camera"]

    @property
    def azimuth_deg(self) -> float:
        return float(self.camera["azimuth_deg"][self.view])

    @property
    def shadow_map(self) -> int:
        return int(self.raw["lighting"]["shadow_map"])

    @property
    def shadows(self) -> bool:
        return bool(self.raw["lighting"]["shadows"])

    @property
    def encode(self) -> dict[str, Any]:
        return self.raw["encode"]

    def to_manifest(self) -> dict[str, Any]:
        """What goes into the manifest's `video.render` (and the set id): every setting, the
        chosen view and the check thresholds."""
        out = copy.deepcopy(self.raw)
        out["camera"]["view"] = self.view
        out["style"]["name"] = self.style
        out["control"] = self.control
        out["checks"] = {
            "penetration_tolerance_m": PENETRATION_TOLERANCE_M,
            "stance_gap_m": STANCE_GAP_M,
        }
        return out


_REQUIRED = {
    "camera": ("azimuth_deg", "elevation_deg", "distance_m", "fovy_deg", "follow_window_s",
               "lookat_height_m", "fixed_margin_m"),
    "style": ("name", "mannequin", "stick", "point_light"),
    "lighting": ("shadows", "shadow_map", "light_offset_m", "light_cutoff_deg", "diffuse",
                 "ambient", "headlight_diffuse", "fill_diffuse"),
    "ground": ("check_m", "rgb1", "rgb2", "margin_m"),
    "sky": ("rgb",),
    "poster": ("fraction", "quality"),
    "encode": ("codec", "profile", "pix_fmt", "crf", "preset", "keyframe_interval"),
}


def load_render_settings(path: Path | None = None, *, view: str | None = None,
                         style: str | None = None, control: str | None = None
                         ) -> RenderSettings:
    """Read render.toml (the package's own unless `path` is given); `view` and `style` override
    its camera and style; `control` applies a biological-motion control."""
    path = RENDER_TOML if path is None else path
    try:
        raw = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise RenderError(f"render settings {path}: {exc}") from None
    for section, keys in _REQUIRED.items():
        if section not in raw:
            raise RenderError(f"render settings {path}: missing section [{section}]")
        missing = [k for k in keys if k not in raw[section]]
        if missing:
            raise RenderError(f"render settings {path}: [{section}] lacks {', '.join(missing)}")
    chosen = view or raw["camera"].get("view", "side")
    if chosen not in VIEWS:
        raise RenderError(f"view must be one of {', '.join(VIEWS)}, got {chosen!r}")
    if int(raw["lighting"]["shadow_map"]) <= 0:
        raise RenderError("lighting.shadow_map must be positive")
    drawn = style or raw["style"]["name"]
    if drawn not in STYLES:
        raise RenderError(f"style must be one of {', '.join(STYLES)}, got {drawn!r}")
    if control is not None and control not in CONTROLS:
        raise RenderError(f"control must be one of {', '.join(CONTROLS)}, got {control!r}")
    return RenderSettings(raw=raw, view=chosen, style=drawn, control=control)


def fixed_camera(root_pos_m: np.ndarray, settings: RenderSettings, *, width: int, height: int
                 ) -> tuple[tuple[float, float, float], float]:
    """The fixed camera (lookat in m, distance in m) that sees the whole root path, with the
    camera's margin at each end, across the frame's width at the camera's field of view."""
    xy = np.asarray(root_pos_m, dtype=float)[:, :2]
    cam = settings.camera
    half_m = 0.5 * float(xy[:, 0].max() - xy[:, 0].min()) + float(cam["fixed_margin_m"])
    half_fov = math.radians(float(cam["fovy_deg"])) / 2.0
    half_hfov = math.atan(math.tan(half_fov) * width / height)
    distance = max(half_m / math.tan(half_hfov), float(cam["distance_m"]))
    lookat = (0.5 * float(xy[:, 0].max() + xy[:, 0].min()), float(xy[:, 1].mean()),
              float(cam["lookat_height_m"]))
    return lookat, distance


def follow_lookat_m(root_pos_m: np.ndarray, fps: float, window_s: float) -> np.ndarray:
    """Camera target per frame: the centred moving average of the root's x and y over `window_s`,
    the window shrinking symmetrically at the ends (a one-sided window would lead or lag a runner
    at the first and last frames); shape (T, 2)."""
    if fps <= 0:
        raise RenderError(f"fps must be positive, got {fps}")
    xy = np.asarray(root_pos_m, dtype=float)[:, :2]
    n = xy.shape[0]
    half = max(int(round(window_s * fps / 2.0)), 0)
    cumsum = np.vstack([np.zeros((1, 2)), np.cumsum(xy, axis=0)])
    idx = np.arange(n)
    reach = np.minimum(np.minimum(idx, n - 1 - idx), half)
    lo = idx - reach
    hi = idx + reach + 1
    return (cumsum[hi] - cumsum[lo]) / (hi - lo)[:, None]


def _root_body(spec: Any) -> Any:
    for body in spec.bodies:
        for joint in body.joints:
            if joint.type == mujoco.mjtJoint.mjJNT_FREE:
                return body
    raise RenderError("the body has no free joint at its root; cannot place the runner")


def build_scene(body_spec: Any, settings: RenderSettings, *, width: int, height: int,
                x_range_m: tuple[float, float] = (-10.0, 50.0)) -> Any:
    """Compile the stimulus scene: the body plus a checkered floor, sky, a light that follows the
    runner with shadows, and an offscreen buffer of the video size. Returns an `mujoco.MjModel`.

    The body's own floor planes are removed (the scene brings its own); every remaining geom is
    made collidable so the checks see every body part (no physics is stepped on this model)."""
    spec = body_spec.copy()
    for geom in list(spec.geoms):
        if geom.type == mujoco.mjtGeom.mjGEOM_PLANE:
            spec.delete(geom)
    for geom in spec.geoms:
        geom.contype = 1
        geom.conaffinity = 1
        geom.margin = 0.0
        geom.gap = 0.0
    for light in list(spec.lights):
        spec.delete(light)

    ground = settings.raw["ground"]
    lighting = settings.raw["lighting"]
    sky = settings.raw["sky"]["rgb"]
    spec.add_texture(name="stridelab_sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, rgb1=sky, rgb2=sky,
                     width=32, height=192)
    spec.add_texture(name="stridelab_checker", type=mujoco.mjtTexture.mjTEXTURE_2D,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, rgb1=ground["rgb1"],
                     rgb2=ground["rgb2"], width=256, height=256)
    material = spec.add_material(name="stridelab_checker")
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "stridelab_checker"
    material.texuniform = True
    # A builtin checker texture holds 2 x 2 checks; with texuniform the repeat is per metre.
    repeat = 1.0 / (2.0 * float(ground["check_m"]))
    material.texrepeat = [repeat, repeat]
    material.reflectance = 0.0

    lo, hi = x_range_m
    margin = float(ground["margin_m"])
    half_x = (hi - lo) / 2.0 + margin
    floor = spec.worldbody.add_geom(
        name=FLOOR_NAME, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[half_x, margin + 10.0, 0.05],
        pos=[(lo + hi) / 2.0, 0.0, 0.0], material="stridelab_checker",
    )
    floor.contype = 1
    floor.conaffinity = 1
    # The floor's margin makes "within STANCE_GAP_M of the ground" a contact (the skate check).
    floor.margin = STANCE_GAP_M

    _style_scene(spec, floor, settings)
    root = _root_body(spec)
    light = root.add_light(
        name="stridelab_key", pos=list(lighting["light_offset_m"]),
        dir=_unit([-v for v in lighting["light_offset_m"]]),
        cutoff=float(lighting["light_cutoff_deg"]), diffuse=list(lighting["diffuse"]),
        ambient=list(lighting["ambient"]), castshadow=bool(lighting["shadows"]),
    )
    light.mode = mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM
    fill = spec.worldbody.add_light(name="stridelab_fill", pos=[0.0, 0.0, 10.0], dir=[0, 0, -1],
                                    diffuse=list(lighting["fill_diffuse"]), castshadow=False)
    fill.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    spec.visual.headlight.diffuse = list(lighting["headlight_diffuse"])
    spec.visual.headlight.ambient = [0.1, 0.1, 0.1]
    spec.visual.quality.shadowsize = settings.shadow_map
    spec.visual.global_.offwidth = max(int(width), int(spec.visual.global_.offwidth))
    spec.visual.global_.offheight = max(int(height), int(spec.visual.global_.offheight))
    spec.visual.map.zfar = max(float(spec.visual.map.zfar), 200.0)
    try:
        if settings.style == "mannequin":
            style_draw.add_mannequin(spec, spec.copy().compile(),
                                     settings.raw["style"]["mannequin"])
        return spec.compile()
    except (ValueError, style_draw.StyleError) as exc:
        raise RenderError(f"the scene does not compile: {exc}") from None


def _style_scene(spec: Any, floor: Any, settings: RenderSettings) -> None:
    """Every style but `capsule` hides the body's geoms from the camera (the checks still see
    them); `point_light` hides the floor as well."""
    if settings.style == "capsule":
        return
    for geom in spec.geoms:
        if geom.name != FLOOR_NAME:
            geom.group = style_draw.HIDDEN_GROUP
    if settings.style == "point_light":
        floor.group = style_draw.HIDDEN_GROUP


def _unit(vector: list[float]) -> list[float]:
    norm = math.sqrt(sum(v * v for v in vector)) or 1.0
    return [v / norm for v in vector]


_ONE_DOF_JOINTS = (3, 2)  # mjJNT_HINGE, mjJNT_SLIDE


@dataclass(frozen=True)
class QposMap:
    """Where the motion's root and DOFs go in the model's qpos."""
    root_qpos_adr: int
    dof_qpos_adr: tuple[int, ...]
    unused_dofs: tuple[str, ...] = field(default=())

    @classmethod
    def build(cls, model: Any, dof_names: tuple[str, ...]) -> QposMap:
        free_type = int(mujoco.mjtJoint.mjJNT_FREE)
        free = [j for j in range(model.njnt) if int(model.jnt_type[j]) == free_type]
        if len(free) != 1:
            raise RenderError(f"the body needs exactly one free joint, it has {len(free)}")
        hinges: dict[str, int] = {}
        for j in range(model.njnt):
            if int(model.jnt_type[j]) in _ONE_DOF_JOINTS:
                hinges[mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)] = j
        missing = [name for name in dof_names if name not in hinges]
        if missing:
            raise RenderError(f"the body has no joint for DOF(s) {', '.join(missing)}")
        return cls(
            root_qpos_adr=int(model.jnt_qposadr[free[0]]),
            dof_qpos_adr=tuple(int(model.jnt_qposadr[hinges[n]]) for n in dof_names),
        )

    def qpos(self, model: Any, motion: Motion) -> np.ndarray:
        """qpos per frame, shape (T, nq); joints the motion does not name keep their rest value."""
        out = np.tile(np.asarray(model.qpos0, dtype=float), (motion.n_frames, 1))
        out[:, self.root_qpos_adr:self.root_qpos_adr + 3] = motion.root_pos_m
        out[:, self.root_qpos_adr + 3:self.root_qpos_adr + 7] = motion.root_quat_wxyz
        out[:, list(self.dof_qpos_adr)] = motion.angles_rad
        return out


@dataclass
class FrameChecks:
    """Accumulates the geometric checks over the frames of one clip."""
    model: Any
    floor_id: int
    foot_bodies: dict[int, int]  # body id -> foot index (0 left, 1 right, 2.. unnamed)
    rest_pairs: frozenset[tuple[int, int]]
    penetration: bool = False
    max_depth_m: float = 0.0
    # The deepest penetration (m) of each pair of bodies ("floor" for the ground) over the clip.
    depth_by_pair_m: dict[str, float] = field(default_factory=dict)
    # foot -> (contact point in the foot body's frame, that body, contact point in the world)
    _last: dict[int, tuple[np.ndarray, int, np.ndarray]] = field(default_factory=dict)
    _stance_slip_m: dict[int, float] = field(default_factory=dict)
    _stances: list[float] = field(default_factory=list)
    # Per frame and foot on the floor, the deepest any of that foot's drawn geoms reaches (m).
    _foot_depths_m: list[float] = field(default_factory=list)

    def observe(self, data: Any) -> None:
        """Record one frame (after mj_forward): penetrations and the slip of each foot's contact."""
        contacts_by_foot: dict[int, tuple[float, np.ndarray, int]] = {}
        for i in range(data.ncon):
            con = data.contact[i]
            g1, g2 = int(con.geom[0]), int(con.geom[1])
            dist = float(con.dist)
            if self.floor_id in (g1, g2):
                other = g2 if g1 == self.floor_id else g1
                if dist < -PENETRATION_TOLERANCE_M:
                    self._penetrate(dist, other, None)
                body = int(self.model.geom_bodyid[other])
                foot = self.foot_bodies.get(body)
                if foot is not None and (foot not in contacts_by_foot
                                         or dist < contacts_by_foot[foot][0]):
                    contacts_by_foot[foot] = (dist, np.array(con.pos), body)
            elif dist < -PENETRATION_TOLERANCE_M and (
                    (min(g1, g2), max(g1, g2)) not in self.rest_pairs):
                self._penetrate(dist, g1, g2)
        for dist, _, _ in contacts_by_foot.values():
            self._foot_depths_m.append(max(0.0, -dist))
        for foot in set(self._last) | set(contacts_by_foot):
            if foot in self._last and foot in contacts_by_foot:
                point_local, body, was = self._last[foot]
                # Where the material point that touched the ground last frame is now: its
                # horizontal travel is slip, not the heel-to-toe roll of the contact point.
                now = data.xmat[body].reshape(3, 3) @ point_local + data.xpos[body]
                self._stance_slip_m[foot] = self._stance_slip_m.get(foot, 0.0) + float(
                    np.linalg.norm((now - was)[:2]))
            if foot in contacts_by_foot:
                _, pos, body = contacts_by_foot[foot]
                local = data.xmat[body].reshape(3, 3).T @ (pos - data.xpos[body])
                self._last[foot] = (local, body, pos)
            else:
                self._last.pop(foot, None)
                self._stances.append(self._stance_slip_m.pop(foot, 0.0))

    def _penetrate(self, dist: float, g1: int, g2: int | None) -> None:
        self.penetration = True
        self.max_depth_m = max(self.max_depth_m, -dist)
        names = sorted(
            "floor" if g is None else
            mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, int(self.model.geom_bodyid[g]))
            or f"body{int(self.model.geom_bodyid[g])}"
            for g in (g1, g2))
        key = " / ".join(names)
        self.depth_by_pair_m[key] = max(self.depth_by_pair_m.get(key, 0.0), -dist)

    def foot_depth_p95_cm(self) -> float:
        """95th percentile (cm) over the frames a foot is on the floor of its drawn depth below
        it; 0 when no foot touches the floor."""
        if not self._foot_depths_m:
            return 0.0
        return 100.0 * float(np.percentile(self._foot_depths_m, 95))

    def foot_skate_cm(self) -> float:
        """Mean horizontal slip of the ground-contact point per stance (cm); 0 with no stance."""
        stances = self._stances + list(self._stance_slip_m.values())
        return 100.0 * float(np.mean(stances)) if stances else 0.0


def _foot_bodies(model: Any) -> dict[int, int]:
    """Bodies that count as feet: those moved by the ankle joints, and their children."""
    roots: dict[int, int] = {}
    for foot, side in enumerate(("l", "r")):
        for axis in ("y", "x"):
            j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"ankle_{side}_{axis}")
            if j >= 0:
                roots.setdefault(int(model.jnt_bodyid[j]), foot)
    feet: dict[int, int] = {}
    for body in range(model.nbody):
        walk = body
        while walk > 0:
            if walk in roots:
                feet[body] = roots[walk]
                break
            walk = int(model.body_parentid[walk])
    return feet


def lowest_sole_m(model: Any, qpos: np.ndarray) -> float:
    """The lowest height (m) any foot geom reaches over the frames `qpos` (T, nq): spheres,
    capsules and boxes exactly, other shapes by their bounding sphere. Used to stand a clip drawn
    on another body's legs on the floor."""
    feet = _foot_bodies(model)
    if not feet:
        raise RenderError("the body has no ankle joints, so it has no feet to stand on")
    geoms = [g for g in range(model.ngeom) if int(model.geom_bodyid[g]) in feet]
    data = mujoco.MjData(model)
    lowest = math.inf
    for frame in np.asarray(qpos, dtype=float):
        data.qpos[:] = frame
        mujoco.mj_kinematics(model, data)
        for g in geoms:
            size = model.geom_size[g]
            z_axis = data.geom_xmat[g].reshape(3, 3)[2]  # the world z row of the geom's frame
            kind = int(model.geom_type[g])
            if kind == int(mujoco.mjtGeom.mjGEOM_SPHERE):
                reach = size[0]
            elif kind == int(mujoco.mjtGeom.mjGEOM_CAPSULE):
                reach = size[0] + abs(z_axis[2]) * size[1]
            elif kind == int(mujoco.mjtGeom.mjGEOM_BOX):
                reach = float(np.abs(z_axis) @ size)
            else:
                reach = float(model.geom_rbound[g])
            lowest = min(lowest, float(data.geom_xpos[g][2]) - reach)
    return lowest


def _rest_pairs(model: Any, floor_id: int) -> frozenset[tuple[int, int]]:
    """Geom pairs that already overlap in the rest pose: designed overlaps at joints, not events."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    pairs = set()
    for i in range(data.ncon):
        g1, g2 = (int(g) for g in data.contact[i].geom)
        if floor_id not in (g1, g2):
            pairs.add((min(g1, g2), max(g1, g2)))
    return frozenset(pairs)


class MotionRenderer:
    """Draws a motion on a compiled scene, frame by frame, and checks every drawn pose."""

    def __init__(self, model: Any, settings: RenderSettings, *, width: int, height: int,
                 fixed: tuple[tuple[float, float, float], float] | None = None,
                 dot_rgb: dict[str, list[float]] | None = None) -> None:
        """`fixed`: the fixed camera's lookat and distance (`fixed_camera`, from the set's
        unperturbed motion, so every level has the same); `dot_rgb`: a colour per point-light
        dot instead of the style's one (tests find each dot by it)."""
        self.model = model
        self.settings = settings
        self.width = int(width)
        self.height = int(height)
        self.data = mujoco.MjData(model)
        self.renderer = mujoco.Renderer(model, height=self.height, width=self.width)
        self.floor_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, FLOOR_NAME)
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam = settings.camera
        self.camera.azimuth = settings.azimuth_deg
        self.camera.elevation = float(cam["elevation_deg"])
        self.camera.distance = float(cam["distance_m"])
        model.vis.global_.fovy = float(cam["fovy_deg"])
        self._options = mujoco.MjvOption()
        # Sites mark joints and sensors for the checks; participants see only the body.
        self._options.sitegroup[:] = 0
        self._options.geomgroup[style_draw.HIDDEN_GROUP] = 0
        if settings.view == "fixed" and fixed is None:
            raise RenderError("the fixed view needs its camera (render.fixed_camera)")
        self.fixed = fixed
        self.dot_rgb = dot_rgb
        self._rest = _rest_pairs(model, self.floor_id)
        self._feet = _foot_bodies(model)

    def close(self) -> None:
        self.renderer.close()

    def __enter__(self) -> MotionRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def frames(self, motion: Motion, fps: float, checks: FrameChecks | None = None, *,
               reverse: bool = False) -> Iterator[np.ndarray]:
        """Yield one RGB frame (height, width, 3) uint8 per motion frame; `reverse`: from the
        last frame to the first (each frame is a function of its pose alone, so these are the
        forward frames in reverse order)."""
        qmap = QposMap.build(self.model, motion.dof_names)
        qpos = qmap.qpos(self.model, motion)
        window_s = float(self.settings.camera["follow_window_s"])
        lookat = follow_lookat_m(motion.root_pos_m, fps, window_s)
        height_m = float(self.settings.camera["lookat_height_m"])
        if self.fixed is not None:
            self.camera.distance = self.fixed[1]
        order = range(motion.n_frames - 1, -1, -1) if reverse else range(motion.n_frames)
        for t in order:
            self.data.qpos[:] = qpos[t]
            mujoco.mj_forward(self.model, self.data)
            if checks is not None:
                checks.observe(self.data)
            if self.fixed is not None:
                self.camera.lookat[:] = self.fixed[0]
            else:
                self.camera.lookat[:] = (lookat[t, 0], lookat[t, 1], height_m)
            self.renderer.update_scene(self.data, camera=self.camera, scene_option=self._options)
            self._draw_style()
            yield self.renderer.render()

    def _draw_style(self) -> None:
        """The stick figure's or point-light display's geoms, on this frame's pose."""
        style = self.settings.style
        if style not in ("stick", "point_light"):
            return
        try:
            self._draw_figure(style)
        except style_draw.StyleError as exc:
            raise RenderError(f"style {style}: {exc}") from None

    def _draw_figure(self, style: str) -> None:
        conf = self.settings.raw["style"][style]
        scene = self.renderer.scene
        if style == "stick":
            points = style_draw.joint_points(self.model, self.data, feet=True)
            style_draw.add_stick_figure(scene, points, float(conf["line_radius_m"]),
                                        float(conf["head_radius_m"]), list(conf["rgb"]))
            return
        feet = bool(conf["feet"])
        points = style_draw.joint_points(self.model, self.data, feet=feet)
        style_draw.add_point_lights(scene, points, style_draw.dot_names(feet),
                                    float(conf["dot_radius_m"]),
                                    self.dot_rgb or list(conf["rgb"]))
        scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0
        scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        # Unlit: each dot is exactly its colour, as a light on a dark suit is.
        scene.nlight = 0

    def new_checks(self) -> FrameChecks:
        return FrameChecks(model=self.model, floor_id=self.floor_id, foot_bodies=self._feet,
                           rest_pairs=self._rest)
