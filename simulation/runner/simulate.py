"""Run a runner (body + controller) for a duration: the physics side of every simulated stimulus.

`simulate()` builds the body, loads its tuned parameters (`simulation/params/<runner>.toml`),
draws the initial state from the caller's generator, and steps MuJoCo at the physics rate with the
controller at its lower control rate. Nothing but the joint actuators acts on the body: no applied
forces, no equality constraints, no actuator on the free root, no gravity compensation.

Falls: the pelvis below half its standing height, the torso tilted over 60 degrees from vertical,
or any body other than a foot touching the ground. The run stops at the fall.

Times: the warm-up runs first (t < 0); t = 0 is the first recorded frame of the clip, so
perturbations see t_s >= 0 only after the warm-up and must return zeros before it.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from simulation.bodies.humanoid import TIMESTEP_S, Contact, build_spec, check_runner, geometry
from simulation.core.dofs import DOF_NAMES, JOINT_RANGES_RAD
from simulation.core.motion import Motion, Perturbation
from simulation.core.paths import params_path
from simulation.runner.controller import Controller, ControllerParams

DEFAULT_WARMUP_S = 5.0
VIDEO_STEP_CHECK_FPS = 30.0
INIT_ANGLE_JITTER_RAD = 0.02
INIT_VELOCITY_JITTER_M_S = 0.1
FALL_TILT_RAD = math.radians(60.0)


class SimulationError(ValueError):
    """Bad arguments to simulate() or a params file that does not fit; the message names it."""


class MujocoVersionError(SimulationError):
    """The runner was tuned on another MuJoCo version: its chaotic gait would not reproduce."""


@dataclass(frozen=True)
class RunnerParams:
    controller: ControllerParams
    meta: dict[str, object]
    sha256: str | None
    path: Path | None
    contact: Contact = field(default_factory=Contact)  # the file's [body] table


def _read_params(path: Path) -> tuple[bytes, dict]:
    try:
        raw = path.read_bytes()
        return raw, tomllib.loads(raw.decode("utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise SimulationError(f"{path}: not a readable params TOML: {exc}") from None


def runner_contact(runner: str) -> Contact:
    """The contact physics of the runner's own params file (its [body] table; the default
    contact where the file has none or is missing). A run given bare ControllerParams keeps
    its runner's feet: the male's gait falls on the default contact."""
    path = params_path(check_runner(runner))
    if not path.exists():
        return Contact()
    try:
        return Contact.from_dict(dict(_read_params(path)[1].get("body", {})))
    except (TypeError, ValueError) as exc:
        raise SimulationError(f"{path.name}: {exc}") from None


def load_params(runner: str, path: Path | None = None) -> RunnerParams:
    """The runner's tuned parameters; refuses a file tuned under another MuJoCo version."""
    path = params_path(check_runner(runner)) if path is None else path
    if not path.exists():
        raise SimulationError(
            f"no parameters for runner {runner!r}: {path} is missing (run `stridelab tune`)"
        )
    raw, data = _read_params(path)
    meta = dict(data.get("meta", {}))
    version = meta.get("mujoco_version")
    if version != mujoco.__version__:
        raise MujocoVersionError(
            f"{path.name} was tuned with MuJoCo {version}, this is MuJoCo {mujoco.__version__}; "
            "install the pinned version or re-tune the runner"
        )
    try:
        ctrl = ControllerParams.from_dict(dict(data.get("controller", {})))
        contact = Contact.from_dict(dict(data.get("body", {})))
    except (TypeError, ValueError) as exc:
        raise SimulationError(f"{path.name}: {exc}") from None
    return RunnerParams(ctrl, meta, hashlib.sha256(raw).hexdigest(), path, contact)


@dataclass
class Trajectory:
    """One simulated run at the physics rate, from the initial state (t = -warmup) to its end."""
    runner: str
    timestep_s: float
    warmup_s: float
    times_s: np.ndarray  # (N,) s, 0 at the end of the warm-up
    qpos: np.ndarray  # (N, nq)
    qvel: np.ndarray  # (N, nv)
    foot_force_n: np.ndarray  # (N, 2) normal ground force on the left, right foot
    cycle_u: np.ndarray  # (N,) the controller's gait phase coordinate
    fell: bool
    fell_at_s: float | None
    fall_reason: str | None
    touchdowns: list[tuple[float, str]]
    model_xml: str
    params_sha256: str | None
    command_speed_m_s: float
    qpos_adr: dict[str, int] = field(default_factory=dict)
    qvel_adr: dict[str, int] = field(default_factory=dict)
    arm_desired_rad: np.ndarray | None = None  # (N, 8) at the physics rate, ARM order below

    @property
    def n_steps(self) -> int:
        return int(self.times_s.shape[0])

    def model(self) -> mujoco.MjModel:
        """The MjModel the run used (for rendering)."""
        return mujoco.MjModel.from_xml_string(self.model_xml)

    def angles_rad(self) -> np.ndarray:
        """(N, 29) every DOF's angle, DOF_NAMES order."""
        return self.qpos[:, [self.qpos_adr[n] for n in DOF_NAMES]]

    def velocities_rad_s(self) -> np.ndarray:
        return self.qvel[:, [self.qvel_adr[n] for n in DOF_NAMES]]

    def contacts(self, debounce_s: float = 0.005, threshold_n: float = 1.0) -> np.ndarray:
        """(N, 2) bool foot contact (left, right), a change kept only if it lasts debounce_s."""
        raw = self.foot_force_n > threshold_n
        return _debounce(raw, max(1, round(debounce_s / self.timestep_s)))

    def _recorded(self) -> np.ndarray:
        return np.flatnonzero(self.times_s >= -0.5 * self.timestep_s)

    def _motion(self, idx: np.ndarray) -> Motion:
        u = self.cycle_u[idx]
        if u.size:
            u = u - math.floor(u[0])
        return Motion(
            times_s=self.times_s[idx].copy(),
            dof_names=DOF_NAMES,
            angles_rad=self.angles_rad()[idx],
            root_pos_m=self.qpos[idx, 0:3].copy(),
            root_quat_wxyz=self.qpos[idx, 3:7].copy(),
            cycle_u=u,
            fell=self.fell,
            fell_at_s=self.fell_at_s,
            meta={"runner": self.runner, "source": "simulation", "timestep_s": self.timestep_s,
                  "warmup_s": self.warmup_s},
        )  # fmt: skip

    def video_indices(self, fps: float) -> np.ndarray:
        steps_per_frame = 1.0 / (fps * self.timestep_s)
        k = round(steps_per_frame)
        if abs(steps_per_frame - k) > 1e-9 or k < 1:
            raise SimulationError(
                f"fps={fps} does not divide the physics rate {1 / self.timestep_s}"
            )
        rec = self._recorded()
        return rec[::k]

    def video_motion(self, fps: float = 30.0) -> Motion:
        """The frames after the warm-up at the video rate (exact physics steps)."""
        return self._motion(self.video_indices(fps))

    @property
    def physics_motion(self) -> Motion:
        """Every physics step after the warm-up."""
        return self._motion(self._recorded())

    def qpos_at_video_rate(self, fps: float = 30.0) -> np.ndarray:
        return self.qpos[self.video_indices(fps)]


def _debounce(raw: np.ndarray, n: int) -> np.ndarray:
    out = raw.copy()
    for col in range(raw.shape[1]):
        state = bool(raw[0, col])
        run = 0
        for i in range(raw.shape[0]):
            v = bool(raw[i, col])
            if v != state:
                run += 1
                if run >= n:
                    state = v
                    out[i - n + 1 : i + 1, col] = v
                    run = 0
                    continue
            else:
                run = 0
            out[i, col] = state
    return out


def initial_state(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    params: ControllerParams,
    speed_m_s: float,
    rng: np.random.Generator,
) -> None:
    """A running pose at the top of a flight, right foot about to land, plus seeded jitter."""
    mujoco.mj_resetData(model, data)
    pose = {
        "hip_r_y": 0.35, "knee_r_y": 0.3, "ankle_r_y": 0.1,
        "hip_l_y": -0.25, "knee_l_y": 1.0, "ankle_l_y": 0.0,
        "shoulder_r_y": -0.4, "shoulder_l_y": 0.5, "elbow_r_y": 1.3, "elbow_l_y": 1.5,
        "shoulder_r_x": 0.15, "shoulder_l_x": 0.15, "waist_y": params.waist_lean_rad,
    }  # fmt: skip
    for i, name in enumerate(DOF_NAMES):
        adr = model.jnt_qposadr[model.joint(name).id]
        lo, hi = JOINT_RANGES_RAD[name]
        jitter = rng.uniform(-INIT_ANGLE_JITTER_RAD, INIT_ANGLE_JITTER_RAD)
        data.qpos[adr] = float(np.clip(pose.get(name, 0.0) + jitter, lo, hi))
        del i
    half = 0.5 * params.lean_rad
    data.qpos[3:7] = [math.cos(half), 0.0, math.sin(half), 0.0]
    mujoco.mj_kinematics(model, data)
    lowest = min(
        data.geom_xpos[g, 2] - model.geom_size[g, 0]
        for g in range(model.ngeom)
        if model.geom(g).name.startswith("foot_")
        and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
    )
    data.qpos[2] += 0.02 - lowest
    vel = np.array([speed_m_s, 0.0, 0.0]) + rng.uniform(
        -INIT_VELOCITY_JITTER_M_S, INIT_VELOCITY_JITTER_M_S, size=3
    )
    data.qvel[0:3] = vel
    mujoco.mj_forward(model, data)


class _FallCheck:
    def __init__(self, model: mujoco.MjModel, runner: str) -> None:
        self.min_pelvis_z_m = 0.5 * geometry(runner).standing_pelvis_height_m
        self.pelvis = model.body("pelvis").id
        self.torso = model.body("torso").id
        self.floor = model.geom("floor").id
        allowed = np.zeros(model.ngeom, dtype=bool)
        for g in range(model.ngeom):
            name = model.geom(g).name
            if name.startswith("foot_") and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE:
                allowed[g] = True
        allowed[self.floor] = True
        self.allowed = allowed
        self.allowed_list = allowed.tolist()
        self._data: mujoco.MjData | None = None
        self._pelvis_z, self._torso_zz = 3 * self.pelvis + 2, 9 * self.torso + 8
        self._cos_tilt = math.cos(FALL_TILT_RAD)
        self.names = [model.geom(g).name for g in range(model.ngeom)]

    def __call__(self, data: mujoco.MjData) -> str | None:
        if data is not self._data:
            # Flat views of the data's buffers, fetched once (they stay valid for its life).
            self._data = data
            self._xpos, self._xmat = data.xpos.reshape(-1), data.xmat.reshape(-1)
        if self._xpos[self._pelvis_z] < self.min_pelvis_z_m:
            return "pelvis below half its standing height"
        if self._xmat[self._torso_zz] < self._cos_tilt:
            return "torso tilted over 60 degrees"
        n = data.ncon
        if n:
            # A plain loop over a handful of contacts costs less than numpy's per-call overhead.
            floor, allowed = self.floor, self.allowed_list
            for a, b in data.contact.geom[:n].tolist():
                if a == floor or b == floor:
                    other = b if a == floor else a
                    if not allowed[other]:
                        return f"{self.names[other]} touched the ground"
        return None


ARM_DESIRED_DOFS = (
    "shoulder_l_z", "shoulder_l_x", "shoulder_l_y", "elbow_l_y",
    "shoulder_r_z", "shoulder_r_x", "shoulder_r_y", "elbow_r_y",
)  # fmt: skip


def simulate(
    runner: str,
    *,
    duration_s: float,
    rng: np.random.Generator,
    perturbation: Perturbation | None = None,
    command_speed_m_s: float | None = None,
    warmup_s: float | None = None,
    params: RunnerParams | ControllerParams | None = None,
    record_arm_desired: bool = False,
    step_hook: Callable[[mujoco.MjModel, mujoco.MjData], None] | None = None,
    perturbation_rate: str = "control",
    contact: Contact | None = None,
) -> Trajectory:
    """Simulate `runner` for warm-up + duration_s seconds; stops early at a fall.

    `params` overrides the runner's params file (tuning uses it); `step_hook(model, data)` is called
    before every physics step (the tests use it to check that nothing but the joints acts).
    `contact` overrides the params' contact physics (tuning passes its candidates'); bare
    ControllerParams run on the runner's own file's contact (`runner_contact`).
    `perturbation_rate` is "control" (the perturbation is evaluated once per control step and
    held) or "physics" (evaluated before every physics step: torque noise redrawn every step, as
    the paper's; it costs a Python call per step, so only that comparison uses it).
    """
    check_runner(runner)
    if not (isinstance(duration_s, int | float) and duration_s > 0 and math.isfinite(duration_s)):
        raise SimulationError(
            f"duration_s must be a positive number of seconds; got {duration_s!r}"
        )
    if not isinstance(rng, np.random.Generator):
        raise SimulationError("rng must be a numpy.random.Generator")
    warmup = DEFAULT_WARMUP_S if warmup_s is None else float(warmup_s)
    if warmup < 0 or not math.isfinite(warmup):
        raise SimulationError(f"warmup_s must be >= 0; got {warmup_s!r}")
    if params is None:
        params = load_params(runner)
    if isinstance(params, RunnerParams):
        ctrl_params, params_sha = params.controller, params.sha256
        contact = contact or params.contact
    else:
        ctrl_params, params_sha = params, None
        contact = contact or runner_contact(runner)
    if command_speed_m_s is not None:
        if not (0.5 <= command_speed_m_s <= 8.0):
            raise SimulationError(f"command_speed_m_s must be in [0.5, 8]; got {command_speed_m_s}")
        ctrl_params = ControllerParams.from_dict(
            {**ctrl_params.to_dict(), "speed_m_s": float(command_speed_m_s)}
        )
    if perturbation is not None:
        if perturbation.injection not in ("sensor", "torque"):
            raise SimulationError(
                "perturbation.injection must be 'sensor' or 'torque'; "
                f"got {perturbation.injection!r}"
            )
        unknown = [d for d in perturbation.dofs if d not in DOF_NAMES]
        if unknown:
            raise SimulationError(f"perturbation.dofs has unknown DOF(s): {', '.join(unknown)}")
    if perturbation_rate not in ("control", "physics"):
        raise SimulationError(
            f"perturbation_rate must be 'control' or 'physics'; got {perturbation_rate!r}"
        )
    per_physics_step = perturbation is not None and perturbation_rate == "physics"

    spec = build_spec(runner, contact)
    model = spec.compile()
    xml = spec.to_xml()
    data = mujoco.MjData(model)
    controller = Controller(runner, model, ctrl_params)
    initial_state(model, data, ctrl_params, ctrl_params.speed_m_s, rng)
    fall_check = _FallCheck(model, runner)

    warm_steps = round(warmup / TIMESTEP_S)
    total = warm_steps + round(duration_s / TIMESTEP_S)
    every = ctrl_params.control_every_steps
    qpos = np.empty((total + 1, model.nq))
    qvel = np.empty((total + 1, model.nv))
    force = np.empty((total + 1, 2))
    cyc = np.empty(total + 1)
    arm_des = np.empty((total + 1, len(ARM_DESIRED_DOFS))) if record_arm_desired else None
    touch_adr = [int(model.sensor_adr[model.sensor(f"touch_{s}").id]) for s in ("l", "r")]
    # A slice when the two touch sensors are adjacent: a view costs less than fancy indexing.
    touch: list[int] | slice = (
        slice(touch_adr[0], touch_adr[0] + 2) if touch_adr[1] == touch_adr[0] + 1 else touch_adr
    )
    pert_acts = (
        np.array([model.actuator(d).id for d in perturbation.dofs]) if perturbation else None
    )
    arm_acts = [model.actuator(d).id for d in ARM_DESIRED_DOFS]

    fell_reason: str | None = None
    last = total
    # Views of the MjData buffers, fetched once (they stay valid for the data's life; fetching
    # them each physics step costs as much as the recording itself). mj_step is looked up once
    # per run, after any wrapper (the benchmark's timer) is in place.
    d_qpos, d_qvel, d_sensor, d_ctrl = data.qpos, data.qvel, data.sensordata, data.ctrl
    mj_step = mujoco.mj_step
    cycle_u = controller.cycle_u
    arm_des_now = None
    for i in range(total + 1):
        if i % every == 0:
            t_s = (i - warm_steps) * TIMESTEP_S
            controller.step(model, data, t_s)
            cycle_u = controller.cycle_u
            if arm_des is not None:
                arm_des_now = d_ctrl[arm_acts].copy()
            if per_physics_step:
                # The controller's own targets for the perturbed servos, before any perturbation.
                pert_base = d_ctrl[pert_acts].copy()
            elif perturbation is not None:
                value = np.asarray(perturbation(t_s, cycle_u), dtype=float)
                if t_s < 0:
                    value = np.zeros_like(value)
                if perturbation.injection == "sensor":
                    # Eq. 5: the servo senses theta + theta_p in its proportional term only.
                    d_ctrl[pert_acts] -= value
                else:
                    # Eq. 4: a torque tau_p added to the servo's torque (before its limit); with
                    # torque = gain * ctrl + bias, shifting ctrl by tau_p / gain is exactly that.
                    d_ctrl[pert_acts] += value / model.actuator_gainprm[pert_acts, 0]
            reason = fall_check(data)
            if reason is not None:
                fell_reason = reason
                last = i
        qpos[i] = d_qpos
        qvel[i] = d_qvel
        force[i] = d_sensor[touch]
        cyc[i] = cycle_u
        if arm_des is not None:
            arm_des[i] = arm_des_now
        if fell_reason is not None or i == total:
            break
        if per_physics_step:
            t_s = (i - warm_steps) * TIMESTEP_S
            if t_s >= 0:
                value = np.asarray(perturbation(t_s, cycle_u), dtype=float)
                if perturbation.injection == "sensor":
                    d_ctrl[pert_acts] = pert_base - value
                else:
                    d_ctrl[pert_acts] = pert_base + value / model.actuator_gainprm[pert_acts, 0]
        if step_hook is not None:
            step_hook(model, data)
        mj_step(model, data)
    n = last + 1
    times = (np.arange(n) - warm_steps) * TIMESTEP_S
    return Trajectory(
        runner=runner,
        timestep_s=TIMESTEP_S,
        warmup_s=warm_steps * TIMESTEP_S,
        times_s=times,
        qpos=qpos[:n],
        qvel=qvel[:n],
        foot_force_n=force[:n],
        cycle_u=cyc[:n],
        fell=fell_reason is not None,
        fell_at_s=float(times[-1]) if fell_reason is not None else None,
        fall_reason=fell_reason,
        touchdowns=list(controller.touchdowns),
        model_xml=xml,
        params_sha256=params_sha,
        command_speed_m_s=ctrl_params.speed_m_s,
        qpos_adr={d: int(model.jnt_qposadr[model.joint(d).id]) for d in DOF_NAMES},
        qvel_adr={d: int(model.jnt_dofadr[model.joint(d).id]) for d in DOF_NAMES},
        arm_desired_rad=None if arm_des is None else arm_des[:n],
    )
