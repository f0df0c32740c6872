"""The kinematic bound: the noise amplitude at which the arms' DESIRED posture stops being a human
one (a hand inside the torso, or a joint outside its range), found like the stability limit.

A robust runner may survive noise far beyond a natural swing, so a set's maximum is the smaller of
the stability limit and this bound (`simulation.limits.set_maximum`). The physics never lets a hand
pass
through the torso (they collide), so the check is on what the controller asks for: the unperturbed
run's body pose at every 30 fps frame of the horizon, with the arm DOFs set to their servos'
desired angles plus the noise's effective shift of that target (sensor, Eq. 5: the servo holds
theta_d - theta_p; torque, Eq. 4: tau_p shifts the equilibrium by tau_p / k). A seed "survives" an
amplitude when no frame has a hand geom penetrating the torso geom and no noise DOF's target leaves
its range (`simulation.core.dofs.JOINT_RANGES_RAD`). The search is `stability.search_limit` over
the same
seeds, grid, criterion and tolerance, in the same units (rad, or N m for torque).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from simulation.bodies.humanoid import build_spec
from simulation.core.dofs import JOINT_RANGES_RAD
from simulation.limits.search import LimitSearch, StabilityError, Survivals, search_limit
from simulation.limits.trials import (
    SeedSetup,
    StabilityConfig,
    grid_top,
    reference_gain_nm_per_rad,
)
from simulation.noise.injection import NoisePerturbation
from simulation.runner.simulate import ARM_DESIRED_DOFS

HAND_GEOMS = ("hand_l_geom", "hand_r_geom")
TORSO_GEOM = "torso_geom"


@dataclass(frozen=True)
class BoundResult:
    search: LimitSearch
    units: str
    reasons: dict[float, dict[int, str]]  # amplitude -> seed -> first violation found

    def first_reason_above(self, amplitude: float) -> str | None:
        """One seed's violation at the lowest failing amplitude above `amplitude`."""
        above = sorted(a for a in self.reasons if a > amplitude)
        if not above:
            return None
        seed, why = next(iter(sorted(self.reasons[above[0]].items())))
        return f"seed {seed} at {above[0]:.4f} {self.units}: {why}"


class PoseChecker:
    """Checks desired arm postures on the runner's model (kinematics only, no dynamics)."""

    def __init__(self, runner: str) -> None:
        self._mj = mujoco
        self.model = build_spec(runner).compile()
        self.data = mujoco.MjData(self.model)
        self.arm_dofs = tuple(ARM_DESIRED_DOFS)
        self.arm_qadr = np.array(
            [self.model.jnt_qposadr[self.model.joint(d).id] for d in self.arm_dofs]
        )
        self.ranges = np.array([JOINT_RANGES_RAD[d] for d in self.arm_dofs])
        self.hands = [self.model.geom(g).id for g in HAND_GEOMS]
        self.torso = self.model.geom(TORSO_GEOM).id
        self._fromto = np.zeros(6)

    def targets(self, arm_desired_rad: np.ndarray, offsets: dict[str, np.ndarray]) -> np.ndarray:
        """(F, 8) desired arm angles plus each DOF's offset (rad; DOFs without one unchanged)."""
        out = np.array(arm_desired_rad, dtype=float, copy=True)
        for j, dof in enumerate(self.arm_dofs):
            if dof in offsets:
                out[:, j] += offsets[dof]
        return out

    def range_violation(self, targets: np.ndarray, dofs: Sequence[str]) -> str | None:
        """The first noise DOF whose target leaves its range, or None."""
        for j, dof in enumerate(self.arm_dofs):
            if dof not in dofs:
                continue
            lo, hi = self.ranges[j]
            col = targets[:, j]
            bad = np.flatnonzero((col < lo) | (col > hi))
            if bad.size:
                i = int(bad[0])
                return f"{dof} target {col[i]:.3f} rad outside [{lo}, {hi}] at frame {i}"
        return None

    def hand_in_torso(self, qpos: np.ndarray, targets: np.ndarray) -> str | None:
        """The first frame where a hand geom penetrates the torso geom, or None."""
        mj, m, d = self._mj, self.model, self.data
        for i in range(qpos.shape[0]):
            d.qpos[:] = qpos[i]
            d.qpos[self.arm_qadr] = targets[i]
            mj.mj_kinematics(m, d)
            for hand, name in zip(self.hands, HAND_GEOMS, strict=True):
                dist = mj.mj_geomDistance(m, d, hand, self.torso, 0.05, self._fromto)
                if dist < 0.0:
                    return f"{name} {-dist * 100:.1f} cm inside the torso at frame {i}"
        return None


def desired_offsets(setup: SeedSetup, injection: str, amplitude: float) -> dict[str, np.ndarray]:
    """Per noise DOF, the shift of its servo's equilibrium (rad) at each frame of the setup."""
    if setup.noise is None or setup.frames_t_s is None or setup.frames_cycle_u is None:
        raise StabilityError(f"seed {setup.seed}: no unperturbed frames to check")
    pert = NoisePerturbation(setup.noise, injection, amplitude)
    values = np.array(
        [
            pert(float(t), float(u))
            for t, u in zip(setup.frames_t_s, setup.frames_cycle_u, strict=True)
        ]
    )
    out: dict[str, np.ndarray] = {}
    for j, dof in enumerate(pert.dofs):
        if injection == "sensor":
            out[dof] = -values[:, j]  # Eq. 5: the servo senses theta + theta_p
        else:
            out[dof] = values[:, j] / reference_gain_nm_per_rad(dof)
    return out


def seed_violation(
    checker: PoseChecker, setup: SeedSetup, injection: str, amplitude: float
) -> str | None:
    """Why this seed's desired posture is not human at `amplitude`, or None when it is."""
    if setup.nominal_fell or setup.frames_qpos is None or setup.frames_arm_desired_rad is None:
        return "the unperturbed run fell"
    offsets = desired_offsets(setup, injection, amplitude) if amplitude > 0 else {}
    targets = checker.targets(setup.frames_arm_desired_rad, offsets)
    dofs = tuple(setup.noise.spec.dofs) if setup.noise is not None else ()
    return checker.range_violation(targets, dofs) or checker.hand_in_torso(
        setup.frames_qpos, targets
    )


def measure_bound(
    config: StabilityConfig, setups: Sequence[SeedSetup], *, checker: PoseChecker | None = None
) -> BoundResult:
    """The kinematic bound for the seeds' unperturbed runs (from `stability.prepare_seeds`)."""
    checker = checker or PoseChecker(config.runner)
    top, _ref, _p2p, gain = grid_top(setups, config.injection)
    factor = 1.0 if config.injection == "sensor" else gain
    reasons: dict[float, dict[int, str]] = {}

    def oracle(amplitudes: Sequence[float]) -> list[Survivals]:
        rows = []
        for a in amplitudes:
            row = []
            for s in setups:
                why = seed_violation(checker, s, config.injection, float(a))
                if why is not None:
                    reasons.setdefault(float(a), {})[s.seed] = why
                row.append(why is None)
            rows.append(tuple(row))
        return rows

    search = search_limit(
        oracle,
        top=top,
        n_seeds=len(setups),
        criterion=config.criterion,
        n_grid=config.n_grid,
        tolerance=config.tolerance_rad * factor,
    )
    return BoundResult(search, "rad" if config.injection == "sensor" else "N m", reasons)


def bound_summary(result: BoundResult) -> dict[str, Any]:
    """The bound's first failing reasons (for the docs): amplitude -> one example reason."""
    return {f"{a:.4f}": next(iter(r.values())) for a, r in sorted(result.reasons.items())}
