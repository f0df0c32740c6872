"""BVH files: parsing, writing and forward kinematics, in the file's own units and axes.

Pure numpy. A BVH file declares a joint tree (offsets in its length unit, channels per joint in any
order) and a MOTION block (one line per frame, one number per channel, rotations in degrees). We
keep the numbers as the file states them; conversion to metres, to our axes and to our DOF layout
happens in `simulation.mocap`.

Conventions (the common reading of the format, and bvhio's): a joint's local rotation is the product
of its rotation channels in the order listed (`Zrotation Yrotation Xrotation` -> Rz @ Ry @ Rx, each
an intrinsic rotation about the joint's own axes); a joint with position channels places itself at
offset + (x, y, z) in its parent's frame; global position = parent position + parent rotation @
local position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from simulation.core.rotations import axis_rotation

ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
_AXIS_INDEX = {"X": 0, "Y": 1, "Z": 2}


class BvhError(ValueError):
    """A BVH file that cannot be read; the message names the source and the line."""


@dataclass(frozen=True)
class BvhJoint:
    name: str
    parent: int  # index into Bvh.joints; -1 for the root
    offset: np.ndarray  # (3,), file units, in the parent's frame
    channels: tuple[str, ...]
    channel_start: int  # column of the first channel in Bvh.frames
    end_site: np.ndarray | None = None  # (3,), file units, in this joint's frame

    @property
    def rotation_order(self) -> str:
        """The rotation channels' axes in file order, e.g. "ZYX"."""
        return "".join(c[0] for c in self.channels if c in ROTATION_CHANNELS)


@dataclass(frozen=True)
class Bvh:
    joints: tuple[BvhJoint, ...]
    frame_time_s: float
    frames: np.ndarray  # (F, n_channels): rotations in degrees, positions in file units
    source: str = "<string>"

    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])

    @property
    def frame_rate_hz(self) -> float:
        return 1.0 / self.frame_time_s

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def index(self, name: str) -> int:
        for i, joint in enumerate(self.joints):
            if joint.name == name:
                return i
        raise BvhError(f"{self.source}: no joint named {name!r}")

    def children(self, index: int) -> list[int]:
        return [i for i, j in enumerate(self.joints) if j.parent == index]

    def channel_values(self, index: int) -> np.ndarray:
        joint = self.joints[index]
        return self.frames[:, joint.channel_start : joint.channel_start + len(joint.channels)]


# --------------------------------------------------------------------------------------- parsing


class _Lines:
    """Tokenised non-empty lines with their 1-based line numbers, for error messages."""

    def __init__(self, text: str, source: str) -> None:
        self.source = source
        self.items: list[tuple[int, list[str]]] = []
        for number, line in enumerate(text.splitlines(), start=1):
            tokens = line.split()
            if tokens:
                self.items.append((number, tokens))
        self.pos = 0
        self.last_line = len(text.splitlines())

    def error(self, message: str, line: int | None = None) -> BvhError:
        where = line if line is not None else self.current_line()
        return BvhError(f"{self.source}, line {where}: {message}")

    def current_line(self) -> int:
        if self.pos < len(self.items):
            return self.items[self.pos][0]
        return self.last_line

    def next(self, expecting: str) -> tuple[int, list[str]]:
        if self.pos >= len(self.items):
            raise self.error(f"file ends where {expecting} was expected")
        item = self.items[self.pos]
        self.pos += 1
        return item


def _floats(tokens: list[str], lines: _Lines, line: int, what: str) -> np.ndarray:
    try:
        values = np.array([float(t) for t in tokens], dtype=float)
    except ValueError:
        bad = next(t for t in tokens if not _is_number(t))
        raise lines.error(f"{what}: {bad!r} is not a number", line) from None
    if not np.all(np.isfinite(values)):
        raise lines.error(f"{what}: contains NaN or infinity", line)
    return values


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _parse_joint(
    lines: _Lines, name: str, parent: int, joints: list[BvhJoint], n_channels: int
) -> int:
    """Parse one joint's block (after its ROOT/JOINT line); return the channel count so far."""
    line, tokens = lines.next("'{'")
    if tokens != ["{"]:
        raise lines.error(f"joint {name!r}: expected '{{', got {' '.join(tokens)!r}", line)
    line, tokens = lines.next("OFFSET")
    if tokens[0] != "OFFSET" or len(tokens) != 4:
        raise lines.error(f"joint {name!r}: expected 'OFFSET x y z'", line)
    offset = _floats(tokens[1:], lines, line, f"joint {name!r} OFFSET")
    line, tokens = lines.next("CHANNELS")
    if tokens[0] != "CHANNELS" or len(tokens) < 2:
        raise lines.error(f"joint {name!r}: expected 'CHANNELS n ...'", line)
    try:
        count = int(tokens[1])
    except ValueError:
        raise lines.error(
            f"joint {name!r}: channel count {tokens[1]!r} is not an integer", line
        ) from None
    channels = tuple(tokens[2:])
    if count != len(channels):
        raise lines.error(
            f"joint {name!r}: CHANNELS declares {count} channels but lists {len(channels)}", line
        )
    for channel in channels:
        if channel not in ROTATION_CHANNELS + POSITION_CHANNELS:
            raise lines.error(f"joint {name!r}: unknown channel {channel!r}", line)
    if len(set(channels)) != len(channels):
        raise lines.error(f"joint {name!r}: a channel is listed twice", line)
    index = len(joints)
    joints.append(BvhJoint(name, parent, offset, channels, n_channels))
    n_channels += count
    while True:
        line, tokens = lines.next("JOINT, End Site or '}'")
        if tokens[0] == "JOINT":
            if len(tokens) < 2:
                raise lines.error("JOINT without a name", line)
            n_channels = _parse_joint(lines, " ".join(tokens[1:]), index, joints, n_channels)
        elif tokens[0] == "End":
            joints[index] = replace(joints[index], end_site=_parse_end_site(lines, name))
        elif tokens == ["}"]:
            return n_channels
        else:
            raise lines.error(
                f"joint {name!r}: expected JOINT, End Site or '}}', got {tokens[0]!r}", line
            )


def _parse_end_site(lines: _Lines, name: str) -> np.ndarray:
    line, tokens = lines.next("'{'")
    if tokens != ["{"]:
        raise lines.error(f"End Site of {name!r}: expected '{{'", line)
    line, tokens = lines.next("OFFSET")
    if tokens[0] != "OFFSET" or len(tokens) != 4:
        raise lines.error(f"End Site of {name!r}: expected 'OFFSET x y z'", line)
    offset = _floats(tokens[1:], lines, line, f"End Site of {name!r} OFFSET")
    line, tokens = lines.next("'}'")
    if tokens != ["}"]:
        raise lines.error(f"End Site of {name!r}: expected '}}'", line)
    return offset


def parse_bvh(text: str, source: str = "<string>") -> Bvh:
    """Parse BVH text; raise BvhError naming `source` and the line of the first problem."""
    lines = _Lines(text, source)
    line, tokens = lines.next("HIERARCHY")
    if tokens != ["HIERARCHY"]:
        raise lines.error("the file must start with HIERARCHY", line)
    line, tokens = lines.next("ROOT")
    if tokens[0] != "ROOT" or len(tokens) < 2:
        raise lines.error("expected 'ROOT name'", line)
    joints: list[BvhJoint] = []
    n_channels = _parse_joint(lines, " ".join(tokens[1:]), -1, joints, 0)
    line, tokens = lines.next("MOTION")
    if tokens != ["MOTION"]:
        raise lines.error(f"expected MOTION after the hierarchy, got {' '.join(tokens)!r}", line)
    line, tokens = lines.next("'Frames: n'")
    if tokens[0] != "Frames:" or len(tokens) != 2:
        raise lines.error("expected 'Frames: n'", line)
    try:
        n_frames = int(tokens[1])
    except ValueError:
        raise lines.error(f"frame count {tokens[1]!r} is not an integer", line) from None
    if n_frames < 1:
        raise lines.error(f"frame count must be at least 1, got {n_frames}", line)
    line, tokens = lines.next("'Frame Time: s'")
    if tokens[:2] != ["Frame", "Time:"] or len(tokens) != 3:
        raise lines.error("expected 'Frame Time: seconds'", line)
    frame_time = _floats(tokens[2:], lines, line, "Frame Time")[0]
    if frame_time <= 0:
        raise lines.error(f"Frame Time must be positive, got {frame_time}", line)
    frames = np.empty((n_frames, n_channels))
    for k in range(n_frames):
        if lines.pos >= len(lines.items):
            raise lines.error(
                f"MOTION block is truncated: Frames declares {n_frames} frames, file has {k}"
            )
        line, tokens = lines.next("a frame")
        if len(tokens) != n_channels:
            raise lines.error(
                f"frame {k} has {len(tokens)} values, the hierarchy declares {n_channels} channels",
                line,
            )
        frames[k] = _floats(tokens, lines, line, f"frame {k}")
    if lines.pos < len(lines.items):
        line, _ = lines.items[lines.pos]
        raise lines.error(f"more frame lines than the {n_frames} that Frames declares", line)
    return Bvh(tuple(joints), float(frame_time), frames, source)


def read_bvh(path: Path | str) -> Bvh:
    path = Path(path)
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise BvhError(f"{path}: not a text file") from None
    return parse_bvh(text, source=str(path))


# --------------------------------------------------------------------------------------- writing


def _fmt(value: float) -> str:
    return f"{value:.6f}"


def format_bvh(bvh: Bvh) -> str:
    """BVH text for `bvh` (used to write variants of a clip; round-trips through parse_bvh)."""
    out: list[str] = ["HIERARCHY"]

    def emit(index: int, depth: int) -> None:
        joint = bvh.joints[index]
        pad = "\t" * depth
        out.append(f"{pad}{'ROOT' if joint.parent < 0 else 'JOINT'} {joint.name}")
        out.append(f"{pad}{{")
        out.append(f"{pad}\tOFFSET {' '.join(_fmt(v) for v in joint.offset)}")
        out.append(f"{pad}\tCHANNELS {len(joint.channels)} {' '.join(joint.channels)}")
        for child in bvh.children(index):
            emit(child, depth + 1)
        if joint.end_site is not None:
            out.append(f"{pad}\tEnd Site")
            out.append(f"{pad}\t{{")
            out.append(f"{pad}\t\tOFFSET {' '.join(_fmt(v) for v in joint.end_site)}")
            out.append(f"{pad}\t}}")
        out.append(f"{pad}}}")

    emit(0, 0)
    out.append("MOTION")
    out.append(f"Frames: {bvh.n_frames}")
    out.append(f"Frame Time: {bvh.frame_time_s:.9f}")
    out.extend(" ".join(_fmt(v) for v in row) for row in bvh.frames)
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------------------- rotations


def matrix_from_euler(angles_rad: np.ndarray, order: str) -> np.ndarray:
    """R = R_order[0](a0) @ R_order[1](a1) @ R_order[2](a2) (intrinsic, as BVH lists them)."""
    angles_rad = np.asarray(angles_rad, dtype=float)
    result = np.broadcast_to(np.eye(3), angles_rad.shape[:-1] + (3, 3)).copy()
    for k, letter in enumerate(order):
        result = result @ axis_rotation(_AXIS_INDEX[letter], angles_rad[..., k])
    return result


def euler_from_matrix(matrix: np.ndarray, order: str) -> np.ndarray:
    """Angles (..., 3) in rad with matrix_from_euler(angles, order) == matrix, for the six
    Tait-Bryan orders. The middle angle lies in [-pi/2, pi/2]; at +-pi/2 (gimbal lock) the first
    angle takes the whole remaining rotation."""
    if len(order) != 3 or len(set(order)) != 3 or set(order) - set("XYZ"):
        raise ValueError(f"order must be a permutation of XYZ, got {order!r}")
    i, j, k = (_AXIS_INDEX[c] for c in order)
    # sign of the permutation (i, j, k): +1 for cyclic orders (XYZ, YZX, ZXY)
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    m = np.asarray(matrix, dtype=float)
    middle = np.arcsin(np.clip(sign * m[..., i, k], -1.0, 1.0))
    first = np.arctan2(-sign * m[..., j, k], m[..., k, k])
    last = np.arctan2(-sign * m[..., i, j], m[..., i, i])
    locked = np.abs(m[..., i, k]) > 1.0 - 1e-12
    if np.any(locked):
        # all rotation into the first angle; the last is zero
        first = np.where(locked, np.arctan2(sign * m[..., k, j], m[..., j, j]), first)
        last = np.where(locked, 0.0, last)
    return np.stack([first, middle, last], axis=-1)


def local_transforms(bvh: Bvh) -> tuple[np.ndarray, np.ndarray]:
    """Per frame and joint: local rotation (F, J, 3, 3) and local translation (F, J, 3), file
    units, in the parent's frame."""
    n_f, n_j = bvh.n_frames, len(bvh.joints)
    rotations = np.broadcast_to(np.eye(3), (n_f, n_j, 3, 3)).copy()
    translations = np.empty((n_f, n_j, 3))
    for index, joint in enumerate(bvh.joints):
        values = bvh.channel_values(index)
        translations[:, index] = joint.offset
        rot = np.broadcast_to(np.eye(3), (n_f, 3, 3)).copy()
        for c, channel in enumerate(joint.channels):
            axis = _AXIS_INDEX[channel[0]]
            if channel in POSITION_CHANNELS:
                translations[:, index, axis] += values[:, c]
            else:
                rot = rot @ axis_rotation(axis, np.deg2rad(values[:, c]))
        rotations[:, index] = rot
    return rotations, translations


def forward_kinematics(bvh: Bvh) -> tuple[np.ndarray, np.ndarray]:
    """Global joint positions (F, J, 3) in file units and global rotations (F, J, 3, 3)."""
    local_rot, local_pos = local_transforms(bvh)
    n_f, n_j = bvh.n_frames, len(bvh.joints)
    positions = np.empty((n_f, n_j, 3))
    rotations = np.empty((n_f, n_j, 3, 3))
    for index, joint in enumerate(bvh.joints):  # parents precede children in file order
        if joint.parent < 0:
            positions[:, index] = local_pos[:, index]
            rotations[:, index] = local_rot[:, index]
        else:
            parent_rot = rotations[:, joint.parent]
            positions[:, index] = positions[:, joint.parent] + np.einsum(
                "fij,fj->fi", parent_rot, local_pos[:, index]
            )
            rotations[:, index] = parent_rot @ local_rot[:, index]
    return positions, rotations


def with_rotation_order(bvh: Bvh, order: str) -> Bvh:
    """The same motion with every joint's rotation channels rewritten in `order` (e.g. "XYZ")."""
    local_rot, _ = local_transforms(bvh)
    joints: list[BvhJoint] = []
    columns: list[np.ndarray] = []
    start = 0
    for index, joint in enumerate(bvh.joints):
        values = bvh.channel_values(index)
        positions = [c for c in joint.channels if c in POSITION_CHANNELS]
        has_rotation = any(c in ROTATION_CHANNELS for c in joint.channels)
        channels = tuple(positions) + (tuple(f"{c}rotation" for c in order) if has_rotation else ())
        for channel in positions:
            columns.append(values[:, joint.channels.index(channel)])
        if has_rotation:
            angles = np.rad2deg(euler_from_matrix(local_rot[:, index], order))
            columns.extend(angles[:, k] for k in range(3))
        joints.append(replace(joint, channels=channels, channel_start=start))
        start += len(channels)
    frames = np.stack(columns, axis=1) if columns else np.empty((bvh.n_frames, 0))
    return replace(bvh, joints=tuple(joints), frames=frames)


def scaled(bvh: Bvh, factor: float) -> Bvh:
    """The same motion with every length multiplied by `factor` (a change of unit)."""
    if not (math.isfinite(factor) and factor > 0):
        raise ValueError(f"factor must be positive and finite, got {factor}")
    frames = bvh.frames.copy()
    joints = []
    for joint in bvh.joints:
        for c, channel in enumerate(joint.channels):
            if channel in POSITION_CHANNELS:
                frames[:, joint.channel_start + c] *= factor
        end = None if joint.end_site is None else joint.end_site * factor
        joints.append(replace(joint, offset=joint.offset * factor, end_site=end))
    return replace(bvh, joints=tuple(joints), frames=frames)


def subsampled(bvh: Bvh, step: int, start: int = 0) -> Bvh:
    """Every `step`-th frame from `start`: the same motion at 1/step of the frame rate."""
    if step < 1:
        raise ValueError(f"step must be >= 1, got {step}")
    return replace(bvh, frames=bvh.frames[start::step].copy(), frame_time_s=bvh.frame_time_s * step)
