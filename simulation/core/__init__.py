"""The shared foundation, MuJoCo-free: the DOF layout, Motion, amplitude arithmetic, rotations, the
vocabulary and the paper's constants, paths, the manifest schema (the contract with app/), the
limits store's reader and the executor."""

from __future__ import annotations

from simulation.core.amplitude import (
    AmplitudeError,
    choice_to_amplitude,
    level_amplitude_rad,
    pct_of_nominal,
)
from simulation.core.dofs import ARM_NOISE_DOFS, DOF_NAMES, SIDES
from simulation.core.executor import Executor
from simulation.core.limits import LimitEntry, LimitsError, read_limits
from simulation.core.manifest import Manifest, ManifestError, read_manifest, verify_set
from simulation.core.motion import Motion
from simulation.core.paths import mocap_dir
from simulation.core.vocabulary import INJECTIONS, NOISE_TYPES, RUNNERS, VIDEO_FPS

__all__ = [
    "ARM_NOISE_DOFS",
    "AmplitudeError",
    "DOF_NAMES",
    "Executor",
    "INJECTIONS",
    "LimitEntry",
    "LimitsError",
    "Manifest",
    "ManifestError",
    "Motion",
    "NOISE_TYPES",
    "RUNNERS",
    "SIDES",
    "VIDEO_FPS",
    "choice_to_amplitude",
    "level_amplitude_rad",
    "mocap_dir",
    "pct_of_nominal",
    "read_limits",
    "read_manifest",
    "verify_set",
]
