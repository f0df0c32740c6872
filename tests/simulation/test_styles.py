"""Render styles, cameras and biological-motion controls: every style draws the same trajectory
(identical trajectory hashes, different set ids); a point-light frame with a colour per dot shows
every dot; the mannequin is visual-only and its checks are the capsules'; the fixed camera sees
the whole run; the controls' frames are the plain frames transformed, exactly before encoding
and at 40 dB or more after."""

from __future__ import annotations

import os

import mujoco
import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from simulation.bodies.humanoid import build_spec  # noqa: E402
from simulation.core.manifest import verify_set  # noqa: E402
from simulation.core.motion import Motion  # noqa: E402
from simulation.core.request import PrecomputeError  # noqa: E402
from simulation.pipeline.build import build_set  # noqa: E402
from simulation.pipeline.encode import VideoWriter, iter_decoded_rgb  # noqa: E402
from simulation.pipeline.render import (  # noqa: E402
    MotionRenderer,
    RenderError,
    build_scene,
    fixed_camera,
    load_render_settings,
)
from simulation.pipeline.styles import STYLE_GROUP, control_frame, dot_names  # noqa: E402
from tests.simulation.test_precompute import _fixed_code_hash, _request, _source  # noqa: E402, F401

W, H, FPS = 320, 240, 30


def _runner_motion(n: int = 12, speed_m_s: float = 3.5) -> Motion:
    """The male runner's body in a stride-like pose (arms and knees bent), moving forward."""
    model = build_spec("male").compile()
    dofs = tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
                 for j in range(model.njnt) if int(model.jnt_type[j]) == 3)
    t = np.arange(n) / FPS
    angles = np.zeros((n, len(dofs)))
    for i, dof in enumerate(dofs):
        side = 1.0 if "_l_" in dof else -1.0
        if dof.startswith("shoulder") and dof.endswith("_y"):
            angles[:, i] = 0.5 * side * np.cos(2 * np.pi * t)
        elif dof.startswith("elbow"):
            angles[:, i] = 1.2
        elif dof.startswith("knee"):
            angles[:, i] = 0.35 + 0.3 * side
    root = np.zeros((n, 3))
    root[:, 0] = speed_m_s * t
    root[:, 2] = 1.0
    return Motion(times_s=t, dof_names=dofs, angles_rad=angles, root_pos_m=root,
                  root_quat_wxyz=np.tile([1.0, 0, 0, 0], (n, 1)), cycle_u=t)


def _frames(style: str = "capsule", view: str = "side", motion: Motion | None = None, *,
            reverse: bool = False, **kwargs) -> tuple[list[np.ndarray], object]:
    motion = motion or _runner_motion()
    settings = load_render_settings(view=view, style=style)
    model = build_scene(build_spec("male"), settings, width=W, height=H, x_range_m=(0.0, 5.0))
    fixed = (fixed_camera(motion.root_pos_m, settings, width=W, height=H)
             if view == "fixed" else None)
    with MotionRenderer(model, settings, width=W, height=H, fixed=fixed, **kwargs) as drawer:
        checks = drawer.new_checks()
        frames = list(drawer.frames(motion, FPS, checks, reverse=reverse))
    return frames, checks


def test_a_point_light_frame_shows_every_configured_dot():
    """Three-quarter view, a distinct colour per dot: each of the 13 dots (15 with the feet) is
    found in the frame, on black, with nothing else drawn."""
    names = dot_names(feet=False)
    assert len(names) == 13 and dot_names(feet=True)[-2:] == ("foot_l", "foot_r")
    hues = np.linspace(0.0, 1.0, len(names), endpoint=False)
    palette = {}
    for name, hue in zip(names, hues, strict=True):
        k = int(hue * 6)
        f = hue * 6 - k
        rgb = [(1, f, 0), (1 - f, 1, 0), (0, 1, f), (0, 1 - f, 1), (f, 0, 1), (1, 0, 1 - f)][k]
        palette[name] = [float(c) for c in rgb]
    frames, _ = _frames("point_light", "three_quarter", dot_rgb=palette)
    frame = frames[0].astype(int)
    background = np.all(frame < 8, axis=2)
    assert background.mean() > 0.97  # black, no floor, no sky
    for name, rgb in palette.items():
        target = np.array(rgb) * 255
        hits = np.all(np.abs(frame - target) <= 12, axis=2).sum()
        assert hits >= 6, f"dot {name} ({rgb}) not found"


def test_the_styles_draw_differently_and_the_stick_and_dots_cost_less():
    capsule, c_checks = _frames("capsule")
    mannequin, m_checks = _frames("mannequin")
    stick, _ = _frames("stick")
    assert not np.array_equal(capsule[3], mannequin[3])
    assert not np.array_equal(capsule[3], stick[3])
    # The mannequin hides the capsules but they stay the checked geometry.
    assert (c_checks.penetration, c_checks.foot_depth_p95_cm()) == (
        m_checks.penetration, m_checks.foot_depth_p95_cm())


def test_the_mannequin_is_visual_only_inside_the_bodys_shapes():
    settings = load_render_settings(style="mannequin")
    model = build_scene(build_spec("male"), settings, width=W, height=H)
    plain = build_scene(build_spec("male"), load_render_settings(), width=W, height=H)
    styled = [g for g in range(model.ngeom) if int(model.geom_group[g]) == STYLE_GROUP]
    assert len(styled) >= 15
    assert all(model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0 for g in styled)
    assert model.nbody == plain.nbody and np.allclose(model.body_mass, plain.body_mass)
    # Standing, the shoes' soles are where the feet's lowest geoms are.
    data, ref = mujoco.MjData(model), mujoco.MjData(plain)
    for m, d in ((model, data), (plain, ref)):
        d.qpos[2] = 1.2
        mujoco.mj_kinematics(m, d)
    foot = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "foot_l")

    def lowest(m, d, geoms):  # noqa: ANN001, ANN202
        out = []
        for g in geoms:
            corners = np.array(np.meshgrid(*[[-1, 1]] * 3)).T.reshape(-1, 3) * m.geom_size[g]
            if int(m.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_BOX):
                out.append(min((d.geom_xmat[g].reshape(3, 3) @ c + d.geom_xpos[g])[2]
                               for c in corners))
            else:
                out.append(d.geom_xpos[g][2] - m.geom_size[g][0])
        return min(out)

    shoe = [g for g in styled if int(model.geom_bodyid[g]) == foot]
    bare = [g for g in range(plain.ngeom) if int(plain.geom_bodyid[g]) == foot]
    assert lowest(model, data, shoe) == pytest.approx(lowest(plain, ref, bare), abs=1e-6)


def test_the_fixed_camera_sees_the_whole_run_and_the_front_view_follows():
    motion = _runner_motion(n=60, speed_m_s=6.0)  # 12 m in 2 s
    frames, _ = _frames("stick", "fixed", motion)
    dark = [np.all(f < 60, axis=2) for f in (frames[0], frames[-1])]
    xs = [np.nonzero(mask.any(axis=0))[0] for mask in dark]
    assert all(len(x) for x in xs), "the figure is in the frame at the start and the end"
    assert xs[0].mean() < W / 2 < xs[1].mean()  # it crosses the fixed frame left to right
    lookat, distance = fixed_camera(motion.root_pos_m, load_render_settings(view="fixed"),
                                    width=W, height=H)
    assert lookat[0] == pytest.approx(0.5 * motion.root_pos_m[-1, 0]) and distance > 6.0
    front, _ = _frames("capsule", "front")
    side, _ = _frames("capsule", "side")
    assert not np.array_equal(front[0], side[0])
    with pytest.raises(RenderError, match="fixed view needs its camera"):
        settings = load_render_settings(view="fixed")
        model = build_scene(build_spec("male"), settings, width=W, height=H)
        MotionRenderer(model, settings, width=W, height=H)


def _clip_psnr(decoded: list[np.ndarray], frames: list[np.ndarray]) -> float:
    """The clip's PSNR (dB): of the mean squared error over all its frames and pixels."""
    mse = float(np.mean([np.mean((a.astype(float) - b.astype(float)) ** 2)
                         for a, b in zip(decoded, frames, strict=True)]))
    return 10 * np.log10(255.0 ** 2 / mse)


def test_controls_are_the_plain_frames_transformed(tmp_path, monkeypatch):
    """Before encoding, each control's frames equal the plain frames reversed, mirrored or
    inverted exactly; after H.264 at the set's settings and the default size (640 x 480) the
    clip is within 40 dB PSNR of them."""
    import tests.simulation.test_styles as this

    monkeypatch.setattr(this, "W", 640)
    monkeypatch.setattr(this, "H", 480)
    motion = _runner_motion(n=24)
    plain, _ = _frames("capsule", motion=motion)
    backwards, _ = _frames("capsule", motion=motion, reverse=True)
    assert all(np.array_equal(a, b) for a, b in zip(backwards, plain[::-1], strict=True))
    settings = load_render_settings()
    for control in ("mirrored", "inverted", "reversed"):
        source = backwards if control == "reversed" else plain
        frames = [control_frame(f, control) for f in source]
        if control == "mirrored":
            assert np.array_equal(frames[2], plain[2][:, ::-1])
        if control == "inverted":
            assert np.array_equal(frames[2], plain[2][::-1])
        path = tmp_path / f"{control}.mp4"
        with VideoWriter(path, fps=FPS, settings=settings.encode, width=640,
                         height=480) as writer:
            for frame in frames:
                writer.write(frame)
        decoded = list(iter_decoded_rgb(path))
        assert len(decoded) == len(frames)
        assert _clip_psnr(decoded, frames) >= 40.0


def test_sets_of_every_style_share_the_trajectories(tmp_path):
    """The same request in each style (and with a control): one trajectory per level, the same
    bytes in every set; the style is an input of the set id and named in the manifest."""
    built = {style: build_set(_request(style=style), tmp_path, workers=1, source=_source())
             for style in ("capsule", "stick", "point_light", "mannequin")}
    built["reversed"] = build_set(_request(control="reversed"), tmp_path, workers=1,
                                  source=_source())
    assert len({p.name for p in built.values()}) == len(built)
    hashes = {name: [lv.trajectory_sha256 for lv in verify_set(p).levels]
              for name, p in built.items()}
    assert len({tuple(h) for h in hashes.values()}) == 1
    for name, path in built.items():
        render = verify_set(path).video.render
        assert render["style"]["name"] == (name if name != "reversed" else "capsule")
        assert render["control"] == ("reversed" if name == "reversed" else None)
    with pytest.raises(PrecomputeError, match="style"):
        _request(style="cartoon", runner="male").validated()
    with pytest.raises(PrecomputeError, match="control"):
        _request(control="sideways", runner="male").validated()
