"""The simulated runner: its running controller with PD servos, the simulation loop (a Trajectory)
and the gait metrics."""

from __future__ import annotations

from simulation.runner.controller import Controller, ControllerParams
from simulation.runner.gait import gait_summary
from simulation.runner.simulate import SimulationError, Trajectory, load_params, simulate

__all__ = [
    "Controller",
    "ControllerParams",
    "SimulationError",
    "Trajectory",
    "gait_summary",
    "load_params",
    "simulate",
]
