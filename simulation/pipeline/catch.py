"""A set's catch clip (`--catch`): one video beside the levels whose motion is known to look
unnatural, for studies' generated catch trials. A simulated runner is driven past its limit until
it stumbles or falls within the clip; a clip's arm noise is raised until a hand passes through the
torso. The manifest's `catch` entry says which amplitude was used and why."""

from __future__ import annotations

import math
from dataclasses import dataclass

from simulation.core.request import SetRequest
from simulation.mocap.kinematic_limit import kinematic_limit
from simulation.noise.injection import NoisePerturbation, NoiseSetup
from simulation.pipeline.sources import Source, simulate_runner

# Multiples of the set's maximum tried, lowest first, until the runner falls within the clip.
RUNNER_FACTORS = (1.25, 1.5, 2.0, 3.0)
# How far past the first hand-in-torso amplitude a clip's catch goes, so the hand is well inside.
CLIP_MARGIN = 1.25
CLIP_SCAN_MAX_RAD = 3.0
FALLBACK_FACTOR = 2.0


@dataclass(frozen=True)
class CatchPlan:
    amplitude_rad: float  # rad(-equivalent) p2p on the reference DOF
    why: str


def catch_plan(request: SetRequest, source: Source, noise: NoiseSetup, maximum_rad: float,
               units_per_rad: float) -> CatchPlan:
    """The catch clip's amplitude: see the module docstring."""
    if source.runner is not None:
        for factor in RUNNER_FACTORS:
            amplitude = factor * maximum_rad
            perturbation = NoisePerturbation(noise, str(request.injection),
                                             amplitude * units_per_rad)
            trajectory = simulate_runner(source.runner, request, source.sim_seed, perturbation)
            if trajectory.fell:
                return CatchPlan(amplitude, (
                    f"the runner falls at t = {trajectory.fell_at_s:.2f} s "
                    f"({trajectory.fall_reason}) at {factor:g} x the set's maximum"))
        factor = RUNNER_FACTORS[-1]
        return CatchPlan(factor * maximum_rad, (
            f"the runner does not fall up to {factor:g} x the set's maximum; shown at {factor:g} "
            "x, where its arms move far beyond every level"))
    if source.skeleton is None or source.skeleton_motion is None:
        return CatchPlan(FALLBACK_FACTOR * maximum_rad, (
            f"no clip skeleton to find a hand in the torso; shown at {FALLBACK_FACTOR:g} x the "
            "set's maximum"))
    open_ranges = {dof: (-math.inf, math.inf) for dof in noise.spec.dofs}
    found = kinematic_limit(source.skeleton, source.skeleton_motion, noise.signals(), noise.scale,
                            ranges_rad=open_ranges, max_rad=CLIP_SCAN_MAX_RAD)
    if found["criterion"] == "hand in torso":
        amplitude = max(CLIP_MARGIN * float(found["rad_p2p"]), 1.1 * maximum_rad)
        return CatchPlan(amplitude, (
            f"a hand passes through the torso above {float(found['rad_p2p']):.3f} rad p2p "
            f"({found['where']}); shown at {amplitude:.3f} rad p2p"))
    return CatchPlan(FALLBACK_FACTOR * maximum_rad, (
        f"no hand reaches the torso up to {CLIP_SCAN_MAX_RAD:g} rad p2p; shown at "
        f"{FALLBACK_FACTOR:g} x the set's maximum"))
