"""Cycle detection, seam blending and looping of every shared clip."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

from simulation.core.paths import mocap_dir
from simulation.mocap.clips import Clip, load_clip
from simulation.mocap.contacts import (
    LoopError,
    foot_contacts,
    merge_gaps,
    runs,
    skate_cm,
    touchdowns,
)
from simulation.mocap.looping import LoopedClip, loop_clip, reference_angles
from simulation.mocap.resample import LOOP_LOWPASS_HZ, clip_curves

CLIPS = mocap_dir()
CLIP_PATHS = sorted(CLIPS.glob("*.bvh"))


@functools.cache
def clip(name: str) -> Clip:
    return load_clip(CLIPS / f"{name}.bvh")


@functools.cache
def looped_at_clip_rate(name: str) -> LoopedClip:
    c = clip(name)
    return loop_clip(c, 4.0, c.frame_rate_hz)


@functools.cache
def looped_at_cycle_rate(name: str) -> LoopedClip:
    """Sampled at the cycle's own rate (a whole number of samples per period)."""
    return loop_clip(clip(name), 4.0, looped_at_clip_rate(name).cycle.rate_hz)


@pytest.mark.parametrize("path", CLIP_PATHS, ids=lambda p: p.stem)
def test_every_clip_loops_seamlessly(path: Path) -> None:
    """Across the cycle's wrap, every DOF's angle step and velocity change are within the 99th
    percentile of the clip's own sample-to-sample values at the cycle's rate, measured on the
    looped motion itself; the loop repeats and stays close to the recording."""
    c = clip(path.stem)
    looped = looped_at_cycle_rate(path.stem)
    cycle = looped.cycle
    n = cycle.samples
    assert 0.6 < looped.cycle_s < 0.9  # a running gait cycle (two steps)
    assert looped.cycle_s == pytest.approx(looped_at_clip_rate(path.stem).cycle_s, abs=0)
    curves = clip_curves(c, LOOP_LOWPASS_HZ)
    raw = reference_angles(curves, cycle.rate_hz)
    p99_step = np.percentile(np.abs(np.diff(raw, axis=0)), 99, axis=0)
    p99_change = np.percentile(np.abs(np.diff(raw, n=2, axis=0)), 99, axis=0)
    q = looped.motion.angles_rad
    a = cycle.angles_rad
    wrapped = np.vstack([a[-2:], a[:2]])  # ..., N-2, N-1 | 0, 1
    step = np.abs(wrapped[2] - wrapped[1])
    assert np.all(step <= p99_step + 1e-12), np.max(step / p99_step)
    for k in (1, 2):
        change = np.abs(wrapped[k + 1] - 2 * wrapped[k] + wrapped[k - 1])
        assert np.all(change <= p99_change + 1e-12), np.max(change / p99_change)
    assert looped.seam["meets_bound"] and looped.seam["seam_in_flight"]
    assert looped.seam["cuts"] >= 1
    # the blend stays close to the recording: each cut's correction is at most twice its
    # mismatch, and a cut that starts after a sample time shows the next cycle there
    times = cycle.start_s + np.arange(n) / cycle.rate_hz
    recorded = curves.angles(times)
    later = curves.angles(np.minimum(times + looped.cycle_s, curves.end_s))
    inside = times + looped.cycle_s <= curves.end_s
    spread = np.max(np.abs(later[inside] - recorded[inside])) if np.any(inside) else 0.0
    bound = 2.0 * cycle.max_cut_mismatch_rad + spread
    assert np.max(np.abs(a - recorded)) <= bound + 1e-9
    # the loop repeats: angles periodic, root advanced by the cycle's displacement along +x
    np.testing.assert_allclose(q[n : 2 * n], q[:n], atol=1e-9)
    pos = looped.motion.root_pos_m
    advance = pos[n : 2 * n] - pos[:n]
    np.testing.assert_allclose(advance[:, 1:], 0.0, atol=1e-9)
    np.testing.assert_allclose(advance[:, 0], advance[0, 0], atol=1e-9)
    assert 3.2 < looped.speed_m_s < 3.9


@pytest.mark.parametrize(("duration_s", "fps"), [(10.0, 30.0), (7.3, 24.0), (1.0, 60.0)])
def test_any_duration_and_frame_rate(duration_s: float, fps: float) -> None:
    looped = loop_clip(clip("09_03"), duration_s, fps)
    m = looped.motion
    assert m.n_frames == round(duration_s * fps)
    np.testing.assert_allclose(m.times_s, np.arange(m.n_frames) / fps)
    assert m.times_s[0] == 0.0
    assert np.all(np.diff(m.cycle_u) > 0)
    assert m.cycle_u[-1] - m.cycle_u[0] == pytest.approx(m.times_s[-1] / looped.cycle_s)
    # heading straight: no lateral drift over the whole run
    assert np.max(np.abs(m.root_pos_m[:, 1])) < 0.1
    norms = np.linalg.norm(m.root_quat_wxyz, axis=1)
    np.testing.assert_allclose(norms, 1.0, atol=1e-9)


def test_resampled_loop_matches_the_clip_rate_loop() -> None:
    """30 fps frames are every fourth frame of the 120 Hz loop (integer ratio: no interpolation)."""
    c = clip("09_06")
    fast = loop_clip(c, 4.0, 120.0).motion
    slow = loop_clip(c, 4.0, 30.0).motion
    np.testing.assert_allclose(slow.angles_rad, fast.angles_rad[::4], atol=1e-9)
    np.testing.assert_allclose(slow.root_pos_m, fast.root_pos_m[::4], atol=1e-9)


def test_phase_zero_is_right_foot_touchdown() -> None:
    c = clip("09_09")
    looped = looped_at_clip_rate("09_09")
    contacts = foot_contacts(_points(c, looped), c.frame_rate_hz)
    td = touchdowns(contacts["r"])
    assert td.size >= 3
    phase = looped.motion.cycle_u[td] % 1.0
    distance = np.minimum(phase, 1.0 - phase)
    assert np.all(distance < 0.05), phase


def _points(c: Clip, looped: LoopedClip) -> dict[str, np.ndarray]:
    from simulation.bodies.clip import points_fk

    return points_fk(c.skeleton, looped.motion)


def test_feet_touch_the_floor_and_skate_is_measured() -> None:
    c = clip("09_02")
    looped = looped_at_clip_rate("09_02")
    points = _points(c, looped)
    from simulation.bodies.clip import radius_m

    sole = [points[f"{p}_{s}"][:, 2] for p in ("toe_tip", "toe", "ankle") for s in "lr"]
    lowest = np.min(sole, axis=0) - radius_m(c.skeleton, "foot_l")
    # the foot capsules stand on z = 0 in stance; the floor is set at the cycle's samples, and
    # frames between them (the clip's rate is not the cycle's) dip below it by under 0.2 mm
    assert np.min(lowest) == pytest.approx(0.0, abs=2e-4)
    assert np.percentile(lowest, 10) < 0.02
    assert 0.0 < looped.skate_clip_cm < 15.0 and 0.0 < looped.skate_cm < 15.0
    assert looped.seam["skate_cm_loop"] == looped.skate_cm


def test_skate_of_a_still_and_a_sliding_foot() -> None:
    n, rate = 60, 120.0
    still = np.zeros((n, 3))
    slide = np.column_stack([np.linspace(0, 0.05, n), np.zeros(n), np.zeros(n)])
    lifted = np.zeros((n, 3))
    lifted[:, 2] = 0.3
    lifted[20:40, 2] = 0.0  # one whole contact in the middle, sliding 5 cm
    lifted[20:40, 0] = np.linspace(0, 0.05, 20)
    lifted[40:, 0] = 0.05
    points = {"ankle_l": lifted, "toe_l": lifted, "ankle_r": lifted + [0, 0, 0],
              "toe_r": lifted}  # fmt: skip
    assert skate_cm(points, rate) == pytest.approx(5.0, rel=1e-6)
    # contacts that run off the record's ends are not whole contacts: nothing to report
    assert np.isnan(skate_cm({"ankle_l": still, "toe_l": still, "ankle_r": slide,
                              "toe_r": slide}, rate))  # fmt: skip


def test_runs_and_gaps() -> None:
    mask = np.array([0, 1, 1, 0, 1, 0, 0, 0, 1], dtype=bool)
    assert runs(mask) == [(1, 3), (4, 5), (8, 9)]
    assert runs(merge_gaps(mask, 1)) == [(1, 5), (8, 9)]
    assert touchdowns(np.array([1, 1, 0, 1], dtype=bool)).tolist() == [3]


@pytest.mark.parametrize(("duration_s", "fps"), [(0.0, 30.0), (10.0, -1.0), (float("nan"), 30),
                                                 (0.01, 30.0)])  # fmt: skip
def test_bad_loop_settings(duration_s: float, fps: float) -> None:
    with pytest.raises(LoopError, match="duration_s|fps"):
        loop_clip(clip("09_01"), duration_s, fps)


@pytest.mark.parametrize("path", CLIP_PATHS, ids=lambda p: p.stem)
def test_loops_pass_the_render_checks(path: Path) -> None:
    """The precompute's per-frame checks (simulation.pipeline.render.FrameChecks) on the clip body:
    no body
    part inside another or under the floor beyond their tolerance."""
    import mujoco

    from simulation.bodies.clip import clip_body_spec
    from simulation.pipeline import render

    c = clip(path.stem)
    motion = loop_clip(c, 2.0, 30.0).motion
    model = render.build_scene(clip_body_spec(c), render.load_render_settings(), width=64,
                               height=48)  # fmt: skip
    data = mujoco.MjData(model)
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, render.FLOOR_NAME)
    checks = render.FrameChecks(model=model, floor_id=floor, foot_bodies=render._foot_bodies(model),
                                rest_pairs=render._rest_pairs(model, floor))  # fmt: skip
    for qpos in render.QposMap.build(model, motion.dof_names).qpos(model, motion):
        data.qpos[:] = qpos
        mujoco.mj_forward(model, data)
        checks.observe(data)
    assert not checks.penetration, checks.depth_by_pair_m


def test_the_loop_does_not_depend_on_the_clip_frame_rate(tmp_path: Path) -> None:
    """09_08 at 120 Hz and copies at 60 and 30 Hz (every second and fourth frame): loop periods
    within 1 ms, and a 10-s set's level-0 trajectories on the male body within 0.05 rad on every
    DOF and 0.02 m on the root for the 60 Hz copy, 0.1 rad and 0.04 m for the 30 Hz one (which
    undersamples the knee)."""
    from simulation.core.request import SetRequest
    from simulation.mocap.bvh import format_bvh, read_bvh, subsampled
    from simulation.pipeline.sources import resolve_source

    source = CLIPS / "09_08.bvh"
    copies = {1: source}
    for k in (2, 4):
        copies[k] = tmp_path / f"09_08_every_{k}.bvh"
        copies[k].write_text(format_bvh(subsampled(read_bvh(source), k)))
    assert clip("09_08").frame_rate_hz == pytest.approx(120.0, rel=1e-5)
    loops = {k: loop_clip(load_clip(p), 10.0, 30.0) for k, p in copies.items()}
    levels = {k: resolve_source(SetRequest(mocap=p, body="male", duration_s=10.0).validated())
              for k, p in copies.items()}  # fmt: skip
    for k, (angle_rad, root_m) in {2: (0.05, 0.02), 4: (0.1, 0.04)}.items():
        assert abs(loops[k].cycle_s - loops[1].cycle_s) < 1e-3
        a, b = levels[1].nominal, levels[k].nominal
        assert a.n_frames == b.n_frames == 300
        assert np.max(np.abs(a.angles_rad - b.angles_rad)) < angle_rad
        assert np.max(np.abs(a.root_pos_m - b.root_pos_m)) < root_m
    # the manifest states the period to the microsecond and how it was found
    seam = levels[1].manifest["loop"]["seam"]
    assert seam["period_s"] == round(loops[1].cycle_s, 6)
    assert "period" in seam["method"] and "splines" in seam["method"]


def test_a_short_loop_measures_its_noise_on_whole_cycles() -> None:
    """A 1-s set of 09_01 starts at phase 0.52 of a 0.74-s cycle and holds no whole cycle; its
    scale table and in-phase knots are measured on the same loop made long enough for two."""
    from simulation.core.request import SetRequest
    from simulation.noise.scaling import ScalingError, full_cycles
    from simulation.pipeline.sources import resolve_source

    src = resolve_source(SetRequest(mocap=CLIPS / "09_01.bvh", duration_s=1.0).validated())
    with pytest.raises(ScalingError, match="no full gait cycle"):
        full_cycles(src.nominal.cycle_u)
    assert src.reference is not None and len(full_cycles(src.reference.cycle_u)) >= 2
    n = src.nominal.n_frames
    np.testing.assert_allclose(src.reference.angles_rad[:n], src.skeleton_motion.angles_rad)


def test_a_clip_too_short_to_cut_says_how_long_it_must_be(tmp_path: Path) -> None:
    from dataclasses import replace

    from simulation.mocap.bvh import format_bvh, read_bvh

    bvh = read_bvh(CLIPS / "09_01.bvh")
    short = tmp_path / "short.bvh"
    short.write_text(format_bvh(replace(bvh, frames=bvh.frames[:100].copy())))
    with pytest.raises(LoopError, match=r"too few to cut a cycle of 0\.\d+ s: it needs at least"):
        loop_clip(load_clip(short), 2.0, 30.0)
