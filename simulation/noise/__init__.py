"""Noise on the arm DOFs: the signals (white, sinusoidal, in-phase), the per-DOF scaling law
(Table 1) and the injection (how a seeded noise reaches a runner's servos or a clip's angles)."""

from __future__ import annotations

from simulation.noise.injection import (
    NoisePerturbation,
    NoiseSetup,
    kinematic_motion,
    noise_setup,
    simulation_rng,
)
from simulation.noise.scaling import ScaleTable, ScalingError, scale_table
from simulation.noise.signals import NoiseError, NoiseSpec, noise_rad, unit_signals

__all__ = [
    "NoiseError",
    "NoisePerturbation",
    "NoiseSetup",
    "NoiseSpec",
    "ScaleTable",
    "ScalingError",
    "kinematic_motion",
    "noise_rad",
    "noise_setup",
    "scale_table",
    "simulation_rng",
    "unit_signals",
]
