"""Rendering, the geometric checks and H.264 encoding on a small synthetic body."""

from __future__ import annotations

import os
from dataclasses import replace

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from simulation.core.motion import Motion  # noqa: E402
from simulation.pipeline.encode import (
    EncodeError,
    VideoWriter,
    encode_frames,
    iter_decoded_rgb,
    probe_video,
    write_poster,
)
from simulation.pipeline.render import (
    FLOOR_NAME,
    MotionRenderer,
    QposMap,
    RenderError,
    build_scene,
    follow_lookat_m,
    load_render_settings,
)
from tests.simulation import _synthetic as syn  # noqa: E402

W, H, FPS = 160, 120, 30


def _red_body():
    spec = syn.body_spec()
    for geom in spec.geoms:
        geom.rgba = [1.0, 0.0, 0.0, 1.0]
    return spec


def _standing(n: int = 20, *, drop_m: float = 0.0, slide_m_s: float = 0.0) -> Motion:
    """The body standing straight with its soles 5 mm above the floor (or `drop_m` lower),
    optionally sliding forward rigidly."""
    t = np.arange(n) / FPS
    # Soles: hip height - 0.02 - 0.45 - 0.43 - 0.05 below the pelvis; put them at 5 mm.
    sole_below_pelvis = 0.02 + 0.45 + 0.43 + 0.05
    root = np.zeros((n, 3))
    root[:, 0] = slide_m_s * t
    root[:, 2] = sole_below_pelvis + 0.005 - drop_m
    return Motion(times_s=t, dof_names=syn.DOFS, angles_rad=np.zeros((n, len(syn.DOFS))),
                  root_pos_m=root, root_quat_wxyz=np.tile([1.0, 0, 0, 0], (n, 1)),
                  cycle_u=t / syn.CYCLE_S)


def _run_checks(motion: Motion):
    settings = load_render_settings()
    model = build_scene(syn.body_spec(), settings, width=W, height=H, x_range_m=(0.0, 5.0))
    with MotionRenderer(model, settings, width=W, height=H) as drawer:
        checks = drawer.new_checks()
        frames = list(drawer.frames(motion, FPS, checks))
    return checks, frames


def test_follow_lookat_is_a_centred_moving_average():
    t = np.arange(90) / FPS
    root = np.stack([3.0 * t, 0.05 * np.sin(2 * np.pi * 2.0 * t), np.ones_like(t)], axis=1)
    lookat = follow_lookat_m(root, FPS, 1.0)
    assert lookat.shape == (90, 2)
    # A straight run: the centred average of a line is the line, away from the ends.
    np.testing.assert_allclose(lookat[20:70, 0], root[20:70, 0], atol=1e-9)
    # The 2 Hz sway averages out over a 1 s window (two whole periods).
    assert np.max(np.abs(lookat[20:70, 1])) < 0.01 * 0.05 * 10
    # The ends shrink their window symmetrically, so the camera neither lags nor leads there.
    assert lookat[0, 0] == pytest.approx(root[0, 0])
    assert lookat[3, 0] == pytest.approx(root[3, 0])
    with pytest.raises(RenderError, match="fps"):
        follow_lookat_m(root, 0.0, 1.0)


def test_settings_name_the_bad_value(tmp_path):
    with pytest.raises(RenderError, match="view"):
        load_render_settings(view="overhead")
    bad = tmp_path / "render.toml"
    bad.write_text("[camera]\nview = 'side'\n")
    with pytest.raises(RenderError, match=r"\[camera\] lacks azimuth_deg"):
        load_render_settings(bad)
    manifest = load_render_settings(view="three_quarter").to_manifest()
    assert manifest["camera"]["view"] == "three_quarter"
    assert manifest["lighting"]["shadow_map"] == 1024
    assert "penetration_tolerance_m" in manifest["checks"]


def test_scene_has_floor_shadow_map_and_buffer():
    import mujoco

    settings = load_render_settings()
    model = build_scene(syn.body_spec(), settings, width=1920, height=1080)
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, FLOOR_NAME) >= 0
    assert model.vis.quality.shadowsize == 1024
    assert model.vis.global_.offwidth >= 1920 and model.vis.global_.offheight >= 1080
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_LIGHT, "stridelab_key")
    fill = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_LIGHT, "stridelab_fill")
    assert model.nlight == 2 and bool(model.light_castshadow[key])
    assert not model.light_castshadow[fill]


def test_qpos_map_places_root_and_dofs_by_name():
    import mujoco

    settings = load_render_settings()
    model = build_scene(syn.body_spec(), settings, width=W, height=H)
    motion = syn.motion(duration_s=0.2, fps=FPS)
    qmap = QposMap.build(model, motion.dof_names)
    qpos = qmap.qpos(model, motion)
    j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "shoulder_r_y")
    np.testing.assert_allclose(qpos[:, model.jnt_qposadr[j]], motion.dof("shoulder_r_y"))
    np.testing.assert_allclose(qpos[:, 0:3], motion.root_pos_m)
    with pytest.raises(RenderError, match="wrist_l_x"):
        QposMap.build(model, ("wrist_l_x",))


def test_camera_follows_the_runner():
    settings = load_render_settings()
    model = build_scene(_red_body(), settings, width=W, height=H, x_range_m=(0.0, 12.0))
    motion = syn.motion(duration_s=2.0, fps=FPS, speed_m_s=4.0)
    with MotionRenderer(model, settings, width=W, height=H) as drawer:
        frames = list(drawer.frames(motion, FPS))
    assert len(frames) == motion.n_frames
    assert frames[0].shape == (H, W, 3) and frames[0].dtype == np.uint8
    for frame in (frames[0], frames[30], frames[-1]):
        red = (frame[..., 0] > 120) & (frame[..., 1] < 60) & (frame[..., 2] < 60)
        assert red.sum() > 50, "the runner is in the picture"
        cols = np.nonzero(red)[1]
        assert abs(cols.mean() - W / 2) < 0.2 * W, "and near the middle of it"
    # The checkered floor moves past: the bottom rows change between frames.
    assert np.abs(frames[0][-20:].astype(int) - frames[-1][-20:].astype(int)).mean() > 5


def test_checks_standing_still_is_clean():
    checks, _ = _run_checks(_standing())
    assert not checks.penetration
    assert checks.foot_skate_cm() == pytest.approx(0.0, abs=1e-6)


def test_checks_measure_a_sliding_foot():
    n, slide = 20, 1.5
    checks, _ = _run_checks(_standing(n, slide_m_s=slide))
    # One stance per foot over the whole clip, slipping (n - 1) frames at slide m/s.
    assert checks.foot_skate_cm() == pytest.approx(100 * slide * (n - 1) / FPS, rel=1e-3)
    assert not checks.penetration


def test_checks_see_the_ground_and_body_penetration():
    checks, _ = _run_checks(_standing(drop_m=0.05))
    assert checks.penetration and checks.max_depth_m > 0.03
    assert checks.foot_depth_p95_cm() == pytest.approx(100 * checks.max_depth_m, rel=0.05)
    clean, _ = _run_checks(_standing())
    assert clean.foot_depth_p95_cm() < 0.05
    through = _standing()
    angles = through.angles_rad.copy()
    # Right elbow bent forward, upper arm turned inward: the forearm crosses the torso.
    angles[:, syn.DOFS.index("elbow_r_y")] = 1.5
    angles[:, syn.DOFS.index("shoulder_r_z")] = -1.2
    checks, _ = _run_checks(replace(through, angles_rad=angles))
    assert checks.penetration


def test_encode_h264_high_yuv420p_keyframes_faststart(tmp_path):
    settings = load_render_settings()
    model = build_scene(syn.body_spec(), settings, width=W, height=H)
    motion = syn.motion(duration_s=2.0, fps=FPS)
    with MotionRenderer(model, settings, width=W, height=H) as drawer:
        frames = list(drawer.frames(motion, FPS))
    path = tmp_path / "clip.mp4"
    assert encode_frames(path, frames, fps=FPS, width=W, height=H,
                         settings=settings.encode) == 60
    info = probe_video(path)
    assert info["codec"] == "h264" and info["profile"] == "High"
    assert info["pix_fmt"] == "yuv420p"
    assert (info["width"], info["height"], info["frames"]) == (W, H, 60)
    assert info["fps"] == pytest.approx(30.0)
    assert info["keyframes"] == [0, 30]
    assert info["faststart"]
    decoded = list(iter_decoded_rgb(path))
    # Lossy, but the picture is the one drawn (mean absolute error of a few levels).
    assert np.abs(decoded[10].astype(int) - frames[10].astype(int)).mean() < 8
    poster = tmp_path / "poster.jpg"
    write_poster(poster, frames[30], 90)
    assert poster.read_bytes()[:2] == b"\xff\xd8"


def test_encoder_rejects_bad_input(tmp_path):
    settings = load_render_settings().encode
    with pytest.raises(EncodeError, match="even"):
        VideoWriter(tmp_path / "a.mp4", fps=30, width=161, height=120, settings=settings)
    with pytest.raises(EncodeError, match="fps"):
        VideoWriter(tmp_path / "b.mp4", fps=0, width=160, height=120, settings=settings)
    with VideoWriter(tmp_path / "c.mp4", fps=30, width=160, height=120,
                     settings=settings) as writer, pytest.raises(EncodeError, match="shape"):
        writer.write(np.zeros((10, 10, 3), np.uint8))


def test_lowest_sole_point_is_found_over_the_frames():
    from simulation.pipeline.render import lowest_sole_m

    settings = load_render_settings()
    model = build_scene(syn.body_spec(), settings, width=W, height=H)
    standing = _standing(4)
    qpos = QposMap.build(model, standing.dof_names).qpos(model, standing)
    assert lowest_sole_m(model, qpos) == pytest.approx(0.005, abs=1e-9)
    # Raise the body 10 cm but drop it 3 cm in one frame: that frame is the lowest.
    qpos[:, 2] += 0.10
    qpos[2, 2] -= 0.13
    assert lowest_sole_m(model, qpos) == pytest.approx(0.005 - 0.03, abs=1e-9)
    # Tip the toes down by 0.3 rad: the box's front corner now reaches lowest.
    tipped = standing.angles_rad.copy()
    tipped[:, syn.DOFS.index("ankle_l_y")] = -0.3
    qmap = QposMap.build(model, standing.dof_names)
    qpos = qmap.qpos(model, replace(standing, angles_rad=tipped))
    assert lowest_sole_m(model, qpos) < 0.005 - 0.02


def test_the_same_frames_encode_to_the_same_bytes(tmp_path):
    """A set rebuilt from the same inputs is the same files: the encoder is deterministic (at a
    size that is not a multiple of 64, where x264's macroblock tree was not)."""
    from simulation.pipeline.encode import VideoWriter
    from simulation.pipeline.render import load_render_settings

    settings = load_render_settings().encode
    rng = np.random.default_rng(3)
    frames = [rng.integers(0, 256, (120, 160, 3), dtype=np.uint8) for _ in range(12)]
    out = []
    for k in range(2):
        path = tmp_path / f"{k}.mp4"
        with VideoWriter(path, fps=30, width=160, height=120, settings=settings,
                         threads=1) as writer:
            for frame in frames:
                writer.write(frame)
        out.append(path.read_bytes())
    assert out[0] == out[1]
