"""Motion capture: BVH files, their conversion to clips, foot contacts, looping, retargeting onto a
runner's body and a clip's kinematic maximum."""

from __future__ import annotations

from simulation.mocap.bvh import Bvh, BvhError, read_bvh
from simulation.mocap.clips import Clip, load_clip, load_clips
from simulation.mocap.contacts import LoopError
from simulation.mocap.convert import ClipError
from simulation.mocap.kinematic_limit import kinematic_limit
from simulation.mocap.looping import LoopedClip, loop_clip
from simulation.mocap.retarget import retarget

__all__ = [
    "Bvh",
    "BvhError",
    "Clip",
    "ClipError",
    "LoopError",
    "LoopedClip",
    "kinematic_limit",
    "load_clip",
    "load_clips",
    "loop_clip",
    "read_bvh",
    "retarget",
]
