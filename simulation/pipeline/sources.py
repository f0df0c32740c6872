"""A set's source resolved to its unperturbed motion at video rate: a looped motion-capture clip
(on its own body or retargeted onto a runner's), a simulated run, or a motion the caller
prepared."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from simulation.bodies.clip import clip_body_spec
from simulation.bodies.humanoid import build_spec
from simulation.core.manifest import jsonable, sha256_file
from simulation.core.motion import Motion
from simulation.core.request import PrecomputeError, SetRequest
from simulation.mocap.clips import load_clip
from simulation.mocap.looping import loop_clip
from simulation.mocap.retarget import retarget, retarget_error_cm
from simulation.noise.injection import simulation_rng
from simulation.pipeline.render import QposMap, lowest_sole_m
from simulation.runner.simulate import params_path, simulate

# A loop's scale table and knots are measured over at least this many of its cycles (three hold
# two whole ones wherever the loop starts).
REFERENCE_CYCLES = 3.0


@dataclass(frozen=True)
class Source:
    """A resolved source: its unperturbed motion at video rate and how to draw and perturb it."""
    manifest: dict[str, Any]
    id_inputs: dict[str, Any]
    nominal: Motion
    body_xml: str
    runner: str | None = None
    sim_seed: int = 0
    # For the kinematic maximum of a clip: its skeleton and its looped motion on that skeleton
    # (the criterion is the clip's own body, whichever body the set is drawn on).
    skeleton: Any = None
    skeleton_motion: Motion | None = None
    # What the scale table and the in-phase knots are measured on, where the set's own motion may
    # hold no whole gait cycle (a short loop of a clip): the same loop, long enough for two.
    reference: Motion | None = None

    @property
    def noise_motion(self) -> Motion:
        """The motion the noise's scale table and knots are measured on."""
        return self.nominal if self.reference is None else self.reference


def _body_xml(body: str, clip: Any = None) -> str:
    if body == "clip":

        return clip_body_spec(clip).to_xml()

    return build_spec(body).to_xml()


def _mocap_source(request: SetRequest) -> Source:
    try:
        clip = load_clip(request.mocap)
        looped = loop_clip(clip, request.duration_s, float(request.fps))
    except ValueError as exc:
        raise PrecomputeError(f"mocap: {request.mocap}: {exc}") from None
    motion = looped.motion
    if motion.n_frames != request.n_frames:
        raise PrecomputeError(
            f"mocap: the looped clip has {motion.n_frames} frames, expected {request.n_frames}")
    seam = jsonable(dict(looped.seam))
    body_xml = _body_xml(request.body, clip)
    if request.body != "clip":
        # Joint angles copied, the root path scaled by the ratio of the legs so the feet do not
        # skate; the noise is added to these angles afterwards, so every level has the same
        # root path. retarget() lifts the lowest foot sphere to the floor; the render's sole
        # (every foot geom) may sit a little lower, hence the residual shift.
        try:
            motion, leg_scale = retarget(looped.motion, clip, str(request.body))
            error_cm = retarget_error_cm(clip, str(request.body))
        except ValueError as exc:
            raise PrecomputeError(f"body: retargeting onto {request.body}: {exc}") from None
        motion, seam["body_floor_shift_m"] = _stand_on_floor(motion, body_xml)
        error_cm.pop("leg_ratio", None)
        seam["retarget"] = jsonable({
            "body": request.body,
            "leg_scale": float(leg_scale),
            "root_path": "scaled by leg_scale (body's hip-to-ankle over the clip's)",
            "position_error_cm": {k: round(float(v), 3) for k, v in error_cm.items()},
            "position_error": "RMS over the clip's frames, per joint kind, to the clip's joints "
                              "scaled by leg_scale about the root (simulation.mocap."
                              "retarget_error_cm); *_from_shoulder: the arm chain alone",
        })
    manifest = {
        "kind": "mocap",
        "clip": str(clip.name),
        "clip_sha256": str(clip.sha256),
        "body": request.body,
        "loop": {"cycle_s": float(looped.cycle_s), "seam": seam},
    }
    id_inputs = {k: manifest[k] for k in ("kind", "clip_sha256", "body")}
    long_s = max(request.duration_s, REFERENCE_CYCLES * looped.cycle_s)
    reference = loop_clip(clip, long_s, float(request.fps)).motion
    return Source(manifest=manifest, id_inputs=id_inputs, nominal=motion, body_xml=body_xml,
                  skeleton=clip.skeleton, skeleton_motion=looped.motion, reference=reference)


def _stand_on_floor(motion: Motion, body_xml: str) -> tuple[Motion, float]:
    """A clip drawn on a runner's body has that body's leg lengths, not the clip's: shift the root
    up or down so the lowest sole point over the loop touches the floor. Returns the motion and
    the shift (m, added to the root height)."""


    model = mujoco.MjSpec.from_string(body_xml).compile()
    qpos = QposMap.build(model, motion.dof_names).qpos(model, motion)
    shift = -lowest_sole_m(model, qpos)
    root = motion.root_pos_m.copy()
    root[:, 2] += shift
    return replace(motion, root_pos_m=root), float(shift)


def params_sha256_of(runner: str) -> str:
    """sha256 of the runner's tuned parameters file (what `simulate.load_params` reports)."""
    path = params_path(runner)
    if not path.is_file():
        raise PrecomputeError(f"runner: {path} is missing; tune the runner (`stridelab tune`)")
    return sha256_file(path)


def simulate_runner(runner: str, request: SetRequest, seed: int, perturbation: Any) -> Any:
    return simulate(runner, duration_s=request.duration_s, rng=simulation_rng(seed),
                    perturbation=perturbation)


def video_frames(trajectory: Any, request: SetRequest) -> Motion:
    """The first duration x fps video frames of a run (simulate() also records the frame at
    t = duration). A run that fell stops early: its last pose is held to the clip's end, the
    motion says it fell, and the manifest's level says so too."""
    motion = trajectory.video_motion(float(request.fps))
    n = request.n_frames
    if motion.n_frames >= n:
        return take_frames(motion, slice(0, n))
    if not motion.fell or motion.n_frames == 0:
        raise PrecomputeError(
            f"runner: the simulation gave {motion.n_frames} video frames, expected {n}")
    hold = np.r_[np.arange(motion.n_frames), np.full(n - motion.n_frames, motion.n_frames - 1)]
    return take_frames(motion, hold, times_s=np.arange(n) / float(request.fps) + motion.times_s[0],
                 meta={**motion.meta, "held_after_fall_frames": float(n - motion.n_frames)})


def take_frames(motion: Motion, idx: Any, **changes: Any) -> Motion:
    fields = {"times_s": motion.times_s[idx], "angles_rad": motion.angles_rad[idx],
              "root_pos_m": motion.root_pos_m[idx], "root_quat_wxyz": motion.root_quat_wxyz[idx],
              "cycle_u": motion.cycle_u[idx]}
    return replace(motion, **{**fields, **changes})


def _simulation_source(request: SetRequest) -> Source:
    runner = str(request.runner)
    trajectory = simulate_runner(runner, request, request.seed, None)
    if trajectory.fell:
        raise PrecomputeError(
            f"runner: the unperturbed {runner} run with seed {request.seed} falls at "
            f"t = {trajectory.fell_at_s:.2f} s ({trajectory.fall_reason}; negative times are the "
            f"warm-up), so it cannot be level 0; another --seed draws another initial state, "
            f"or check simulation/params/{runner}.toml")
    motion = video_frames(trajectory, request)
    manifest = {
        "kind": "simulation",
        "runner": runner,
        "params_sha256": params_sha256_of(runner),
        "timestep_s": float(trajectory.timestep_s),
        "warmup_s": float(trajectory.warmup_s),
        "command_speed_m_s": float(trajectory.command_speed_m_s),
    }
    id_inputs = {"kind": "simulation", "runner": runner, "params_sha256": manifest["params_sha256"]}
    return Source(manifest=manifest, id_inputs=id_inputs, nominal=motion,
                  body_xml=_body_xml(runner), runner=runner, sim_seed=request.seed)


def resolve_source(request: SetRequest) -> Source:
    if request.mocap is not None:
        return _mocap_source(request)
    return _simulation_source(request)


def prepared_source(nominal: Motion, body_xml: str, *, name: str) -> Source:
    """A source from a motion and body made by the caller (tests, studies of new bodies): it is
    recorded as a clip named `name` whose sha256 is that of the motion's arrays and the body."""
    digest = hashlib.sha256()
    for array in (nominal.times_s, nominal.angles_rad, nominal.root_pos_m, nominal.root_quat_wxyz,
                  nominal.cycle_u):
        digest.update(np.ascontiguousarray(array, dtype=float).tobytes())
    digest.update(json.dumps(list(nominal.dof_names)).encode() + body_xml.encode())
    manifest = {"kind": "mocap", "clip": name, "clip_sha256": digest.hexdigest(), "body": "clip",
                "loop": {"cycle_s": 1.0, "seam": {"prepared": True}}}
    id_inputs = {k: manifest[k] for k in ("kind", "clip_sha256", "body")}
    return Source(manifest=manifest, id_inputs=id_inputs, nominal=nominal, body_xml=body_xml)


def source_id_inputs(request: SetRequest) -> dict[str, Any]:
    """What identifies the source without loading or simulating it: the clip file's sha256 and
    the body it is drawn on, or the runner and the sha256 of its parameters file."""
    if request.mocap is not None:
        return {"kind": "mocap", "clip_sha256": sha256_file(Path(request.mocap)),
                "body": request.body}
    return {"kind": "simulation", "runner": request.runner,
            "params_sha256": params_sha256_of(str(request.runner))}
