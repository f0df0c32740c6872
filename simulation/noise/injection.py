"""How a seeded noise reaches a runner or a clip: the noise setup of a set (its unit signals, scale
table and in-phase knots, from the unperturbed motion), the perturbation a simulated runner's
servos receive (sensor: rad, torque: N m), and the kinematic injection into a clip's joint angles.

The precompute and the limit search both build their noise through `noise_setup`, so a set whose
seed is one of the search's seeds gets, at each amplitude, exactly the run the search simulated."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from simulation.core.motion import Motion
from simulation.core.vocabulary import IN_PHASE_TYPES
from simulation.noise.data_driven import DeviationModel
from simulation.noise.scaling import ScaleTable, scale_table
from simulation.noise.signals import (
    NoiseError,
    NoiseSpec,
    UnitSignal,
    knot_phases_from_nominal,
    noise_rad,
    unit_signals,
)


def simulation_rng(seed: int) -> np.random.Generator:
    """The Generator of a runner's own draws (its initial-state jitter) for a set or search seed."""
    # The same for every level of a set: common random numbers, so the only difference between
    # levels is the noise amplitude.
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(0x51,))))


@dataclass(frozen=True)
class NoiseSetup:
    """What a task needs to rebuild the set's unit signals (the signals themselves are closures)."""
    spec: NoiseSpec
    knot_phases: dict[str, tuple[float, float]] | None
    scale: dict[str, float]
    duration_s: float
    data_model: DeviationModel | None = None  # data_driven's model of the clips' variability

    def signals(self) -> dict[str, UnitSignal]:
        return unit_signals(self.spec, duration_s=self.duration_s, knot_phases=self.knot_phases,
                            data_model=self.data_model)


class NoisePerturbation:
    """The Perturbation simulate() calls: zero during the warm-up, then the set's noise from the
    first recorded frame, in rad (sensor) or N m (torque) per unit of `amplitude`."""

    def __init__(self, setup: NoiseSetup, injection: str, amplitude: float) -> None:
        self._bind(setup.signals(), setup.spec.dofs, amplitude, setup.scale, injection)

    @classmethod
    def from_signals(cls, signals: Mapping[str, UnitSignal], dofs: Sequence[str],
                     amplitude: float, scale: Mapping[str, float],
                     injection: str = "sensor") -> NoisePerturbation:
        """The perturbation of given unit signals: amplitude * scale[dof] * signal(x)."""
        perturbation = cls.__new__(cls)
        perturbation._bind(signals, dofs, amplitude, scale, injection)
        return perturbation

    def _bind(self, signals: Mapping[str, UnitSignal], dofs: Sequence[str], amplitude: float,
              scale: Mapping[str, float], injection: str) -> None:
        self.injection = injection
        self.dofs = tuple(dofs)
        self._signals = signals
        self._factor = np.array([amplitude * scale[d] for d in self.dofs])

    def __call__(self, t_s: float, cycle_u: float) -> np.ndarray:
        if t_s < 0:
            return np.zeros(len(self.dofs))
        values = [signal(t_s if signal.domain == "time_s" else max(cycle_u, 0.0))
                  for signal in (self._signals[d] for d in self.dofs)]
        return self._factor * np.asarray(values, dtype=float)


def kinematic_motion(nominal: Motion, setup: NoiseSetup, amplitude_rad_p2p: float) -> Motion:
    """The nominal motion with the set's noise added to its joint angles (injection kinematic)."""
    if amplitude_rad_p2p == 0.0:
        return nominal
    return apply_kinematic_noise(nominal, setup.signals(), amplitude_rad_p2p, setup.scale)


def apply_kinematic_noise(
    motion: Motion,
    signals: Mapping[str, UnitSignal],
    amplitude_rad_p2p: float,
    scale: Mapping[str, float],
) -> Motion:
    """The motion with `amplitude_rad_p2p * scale[dof] * signal(x)` added to each signal's DOF
    (injection `kinematic`): x is the motion's time (s) or cycle coordinate by the signal's domain.
    Nothing smooths it afterwards, which is why the paper prefers a sinusoid for motion capture."""
    dofs = tuple(signals)
    unknown = [d for d in dofs if d not in motion.dof_names]
    if unknown:
        raise NoiseError(f"signals: the motion has no DOF {unknown[0]!r}")
    added = noise_rad(
        signals,
        times_s=motion.times_s,
        cycle_u=motion.cycle_u,
        amplitude_rad_p2p=amplitude_rad_p2p,
        scale=scale,
        dofs=dofs,
    )
    angles = motion.angles_rad.copy()
    for j, dof in enumerate(dofs):
        angles[:, motion.dof_names.index(dof)] += added[:, j]
    meta = dict(motion.meta)
    meta.update(injection="kinematic", amplitude_rad_p2p=float(amplitude_rad_p2p))
    return replace(motion, angles_rad=angles, meta=meta)


def noise_setup(spec: NoiseSpec, nominal: Motion, duration_s: float,
                data_model: DeviationModel | None = None) -> tuple[NoiseSetup, ScaleTable]:
    """The noise of a set or a search seed from its unperturbed motion at video rate: the scale
    table of `spec.dofs` and, for the in-phase types, each DOF's knot phases; `data_driven` takes
    its model and scales every DOF by 1 (the data's own sizes; the table is still reported).
    ValueError (a ScalingError or NoiseError naming the problem) when the motion does not
    support them."""
    table = scale_table(nominal, spec.dofs)
    phases = None
    if spec.type in IN_PHASE_TYPES:
        phases = {d: knot_phases_from_nominal(nominal.cycle_u, nominal.dof(d)) for d in spec.dofs}
    scale = dict(table.scale)
    if spec.type == "data_driven":
        if data_model is None:
            raise NoiseError("data_model: data_driven noise needs the model of the clips' "
                             "variability")
        scale = {d: 1.0 for d in spec.dofs}
    setup = NoiseSetup(spec=spec, knot_phases=phases, scale=scale, duration_s=duration_s,
                       data_model=data_model)
    return setup, table
