"""The bodies: the male and female runners (MjSpec, de Leva segments) and a clip's own skeleton."""

from __future__ import annotations

from simulation.bodies.clip import ClipSkeleton, clip_body_spec
from simulation.bodies.humanoid import TIMESTEP_S, build_spec, check_runner, geometry

__all__ = [
    "ClipSkeleton",
    "TIMESTEP_S",
    "build_spec",
    "check_runner",
    "clip_body_spec",
    "geometry",
]
