"""BVH parsing, writing and forward kinematics, against bvhio as an independent reference."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from simulation.core.paths import mocap_dir
from simulation.mocap.bvh import (
    BvhError,
    euler_from_matrix,
    format_bvh,
    forward_kinematics,
    matrix_from_euler,
    parse_bvh,
    read_bvh,
    scaled,
    subsampled,
    with_rotation_order,
)

CLIPS = mocap_dir()
CLIP_PATHS = sorted(CLIPS.glob("*.bvh"))
ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")

SMALL = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Leg
  {
    OFFSET 0 -1 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 0 -1 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.1
0 1 0 0 0 0 90 0 0
1 1 0 90 0 0 0 0 0
"""


def test_the_shared_clips_are_there() -> None:
    assert len(CLIP_PATHS) == 11, f"expected the eleven CMU 09 clips in {CLIPS}"


@pytest.mark.parametrize("path", CLIP_PATHS, ids=lambda p: p.stem)
def test_forward_kinematics_matches_bvhio(path: Path) -> None:
    import bvhio

    bvh = read_bvh(path)
    assert bvh.frame_time_s == pytest.approx(1 / 120, rel=1e-3)
    assert len(bvh.joints) == 31
    positions, _ = forward_kinematics(bvh)
    root = bvhio.readAsHierarchy(str(path))
    for frame in (0, 1, bvh.n_frames // 2, bvh.n_frames - 1):
        root.loadPose(frame)
        for joint, _, _ in root.layout():
            ours = positions[frame, bvh.index(joint.Name)]
            np.testing.assert_allclose(ours, np.array(joint.PositionWorld), atol=1e-4)


def test_small_file_by_hand() -> None:
    bvh = parse_bvh(SMALL)
    positions, _ = forward_kinematics(bvh)
    # frame 0: Leg rotated 90 deg about x: the end site at -y goes to -z... the Leg joint itself
    np.testing.assert_allclose(positions[0, 1], [0, 0, 0], atol=1e-12)
    # frame 1: root at x=1, rotated 90 deg about z: the leg offset (0,-1,0) goes to (1,0,0)
    np.testing.assert_allclose(positions[1, 0], [1, 1, 0], atol=1e-12)
    np.testing.assert_allclose(positions[1, 1], [2, 1, 0], atol=1e-12)


def test_format_round_trips() -> None:
    bvh = read_bvh(CLIP_PATHS[0])
    again = parse_bvh(format_bvh(bvh))
    assert again.joint_names == bvh.joint_names
    np.testing.assert_allclose(again.frames, bvh.frames, atol=1e-6)
    np.testing.assert_allclose(forward_kinematics(again)[0], forward_kinematics(bvh)[0], atol=1e-5)


@pytest.mark.parametrize("order", ORDERS)
def test_euler_round_trip(order: str) -> None:
    rng = np.random.default_rng(7)
    angles = rng.uniform(-1.4, 1.4, size=(200, 3))
    matrices = matrix_from_euler(angles, order)
    np.testing.assert_allclose(euler_from_matrix(matrices, order), angles, atol=1e-9)
    # at gimbal lock the angles differ but the rotation is the same
    locked = matrix_from_euler(np.array([0.3, np.pi / 2, -0.2]), order)
    np.testing.assert_allclose(matrix_from_euler(euler_from_matrix(locked, order), order), locked,
                               atol=1e-9)  # fmt: skip


@pytest.mark.parametrize("order", ORDERS)
def test_other_channel_orders_give_the_same_positions(order: str) -> None:
    bvh = read_bvh(CLIP_PATHS[1])
    variant = parse_bvh(format_bvh(with_rotation_order(bvh, order)))
    assert variant.joints[3].rotation_order == order
    np.testing.assert_allclose(forward_kinematics(variant)[0], forward_kinematics(bvh)[0],
                               atol=1e-4)  # fmt: skip


def test_scaled_and_subsampled() -> None:
    bvh = read_bvh(CLIP_PATHS[2])
    metres = scaled(bvh, 0.0254 / 0.45)
    np.testing.assert_allclose(forward_kinematics(metres)[0],
                               forward_kinematics(bvh)[0] * 0.0254 / 0.45, atol=1e-9)  # fmt: skip
    half = subsampled(bvh, 2)
    assert half.frame_time_s == pytest.approx(2 * bvh.frame_time_s)
    np.testing.assert_allclose(forward_kinematics(half)[0], forward_kinematics(bvh)[0][::2])
    with pytest.raises(ValueError, match="factor"):
        scaled(bvh, -1.0)


def _line_of(text: str, needle: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), 1) if needle in line)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t.replace("Frames: 2", "Frames: 3"), "truncated"),
        (lambda t: t.replace("1 1 0 90 0 0 0 0 0", "1 1 0 90 0 0 0 0"), "8 values"),
        (lambda t: t.replace("1 1 0 90 0 0 0 0 0", "1 1 0 90 abc 0 0 0 0"), "'abc' is not a num"),
        (lambda t: t.replace("1 1 0 90 0 0 0 0 0", "1 1 0 nan 0 0 0 0 0"), "NaN"),
        (lambda t: t.replace("CHANNELS 3 Xrotation", "CHANNELS 4 Xrotation"), "declares 4"),
        (lambda t: t.replace("OFFSET 0 -1 0\n    CHANNELS", "OFFSET 0 x 0\n    CHANNELS"), "'x'"),
        (
            lambda t: t.replace("Zrotation Xrotation Yrotation", "Zrotation Xrotation Wrotation"),
            "unknown channel",
        ),
        (lambda t: t.replace("Frame Time: 0.1", "Frame Time: 0"), "positive"),
        (lambda t: t + "0 1 0 0 0 0 0 0 0\n", "more frame lines"),
        (lambda t: t.replace("MOTION", "MOTON"), "MOTION"),
    ],
)
def test_malformed_files_name_the_line(edit, message: str) -> None:  # noqa: ANN001
    text = edit(SMALL)
    with pytest.raises(BvhError, match=message) as info:
        parse_bvh(text, source="bad.bvh")
    assert "bad.bvh, line" in str(info.value)


def test_error_line_numbers_are_right() -> None:
    text = SMALL.replace("1 1 0 90 0 0 0 0 0", "1 1 0 90 0 0 0 0 oops")
    with pytest.raises(BvhError, match=rf"line {_line_of(text, 'oops')}:"):
        parse_bvh(text)
    truncated = SMALL.replace("Frames: 2", "Frames: 5")
    with pytest.raises(BvhError, match=r"file has 2"):
        parse_bvh(truncated)
    with pytest.raises(BvhError, match="HIERARCHY"):
        parse_bvh("")
