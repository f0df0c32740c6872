"""A stimulus set's maximum: the amplitude of its top level (issue 7, item 3).

It starts at the smaller of the stability limit and the kinematic bound (`limits.toml`): a robust
runner may survive noise far beyond a natural swing. The set's own seed must be one of the
stability seeds; the limit holds for the criterion over all of them, so this one seed may still
fall at some level. Then the maximum steps down by 0.01 rad (0.01 rad x k for torque injection)
until every level k / (N - 1) x maximum of this seed survives the horizon. The result says which
constraint won: the stability limit, the kinematic bound, or the set's seed.

`step_down` is the pure rule (tested with a synthetic survival function); `set_maximum_for` backs
it with the simulation. The precompute passes the set's own runs (`level_survives`: its duration,
its noise setup, its seed), so the check simulates exactly what the set's levels will be; without
it, the seed's runs over the limits entry's horizon are used.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from simulation.core.amplitude import level_amplitude_rad, pct_of_nominal
from simulation.core.limits import DEFAULT_RESAMPLE_HZ, LimitsError, read_limits
from simulation.core.paths import LIMITS_TOML
from simulation.limits.search import TOLERANCE_RAD, StabilityError
from simulation.limits.trials import StabilityConfig, Trial, run_trial, runner_params, seed_setup

WON = ("stability_limit", "kinematic_bound", "set_seed")


@dataclass(frozen=True)
class SetMaximum:
    value: float  # the set's maximum (rad, or N m for torque) on the reference DOF
    units: str
    limit: float
    bound: float | None
    won: str
    steps_down: int
    seed: int
    fell_levels: tuple[int, ...]  # the levels of this seed that fell at the starting maximum
    reference_p2p_rad: float | None = None
    gain_nm_per_rad: float = 1.0

    @property
    def how(self) -> str:
        start = (
            "the stability limit"
            if self.bound is None or self.limit <= self.bound
            else "the kinematic bound"
        )
        text = f"{start} ({min(self.limit, self.bound or self.limit):.4f} {self.units})"
        if self.steps_down:
            step = (min(self.limit, self.bound or self.limit) - self.value) / self.steps_down
            text += (
                f", stepped down {self.steps_down} x {step:.4g} {self.units} until every "
                f"level of seed {self.seed} survived (levels {list(self.fell_levels)} fell "
                "at the start)"
            )
        return text

    def to_manifest(self) -> dict[str, Any]:
        """The manifest's `stability.maximum` section (plus the limit and the bound)."""
        rad = self.value / self.gain_nm_per_rad
        out: dict[str, Any] = {
            "rad_p2p": rad,
            "units": self.units,
            "value": self.value,
            "how": self.how,
            "won": self.won,
            "limit": self.limit,
            "kinematic_bound": self.bound,
            "steps_down": self.steps_down,
        }
        if self.reference_p2p_rad:
            out["pct_p2p"] = pct_of_nominal(rad, self.reference_p2p_rad)
        return out


def step_down(
    limit: float,
    bound: float | None,
    *,
    seed: int,
    stability_seeds: Sequence[int],
    n_levels: int,
    level_survives: Callable[[float], bool],
    step: float = TOLERANCE_RAD,
    units: str = "rad",
) -> SetMaximum:
    """The set's maximum by the rule above. `level_survives(amplitude)` runs this seed."""
    if seed not in stability_seeds:
        raise StabilityError(
            f"seed: the set's seed {seed} is not among the stability seeds "
            f"{list(stability_seeds)}; rerun the stability search with it (--seeds)"
        )
    if not limit >= 0:
        raise StabilityError(f"limit: must be >= 0, got {limit!r}")
    if bound is not None and not bound >= 0:
        raise StabilityError(f"bound: must be >= 0, got {bound!r}")
    start = limit if bound is None else min(limit, bound)
    won = "stability_limit" if bound is None or limit <= bound else "kinematic_bound"
    if start <= 0:
        raise StabilityError(
            f"limit: the starting maximum is {start} {units}: the runner tolerates no noise"
        )
    seen: dict[float, bool] = {}

    def survives(a: float) -> bool:
        key = round(a, 12)
        if key not in seen:
            seen[key] = bool(level_survives(a))
        return seen[key]

    maximum, steps, first_fell = start, 0, None
    while True:
        # The top level is the likeliest to fall: checking it first usually ends a round early.
        fell = tuple(
            k
            for k in range(n_levels - 1, 0, -1)
            if not survives(level_amplitude_rad(k, n_levels, maximum))
        )
        if first_fell is None:
            first_fell = tuple(sorted(fell))
        if not fell:
            break
        steps += 1
        maximum = start - steps * step
        if maximum <= 1e-12:
            raise StabilityError(
                f"seed {seed}: some level falls at every maximum down to {step:g} {units}"
            )
    return SetMaximum(
        maximum, units, limit, bound, "set_seed" if steps else won, steps, seed, first_fell
    )


def set_maximum_for(
    runner: str,
    noise: str,
    injection: str,
    seed: int,
    *,
    n_levels: int = 10,
    resample_hz: float = DEFAULT_RESAMPLE_HZ,
    path: Path = LIMITS_TOML,
    level_survives: Callable[[float], bool] | None = None,
) -> SetMaximum:
    """The maximum of the set (runner, noise, injection, seed) from limits.toml, simulating this
    seed's levels as the set will."""
    try:
        entry = read_limits(path).entry(runner, noise, injection, resample_hz)
    except LimitsError as exc:
        raise StabilityError(str(exc)) from None
    if entry is None:
        raise StabilityError(
            f"limits: no entry for {runner} {noise} {injection} at {resample_hz:g} Hz in {path}; "
            f"run `stridelab stability --runner {runner} --noise {noise} --injection {injection}`"
        )
    current = runner_params(runner).sha256
    if entry.params_sha256 and entry.params_sha256 != current:
        # A limit belongs to the controller it was measured on; a re-tuned runner needs its own.
        raise StabilityError(
            f"limits: the {runner} {noise} {injection} entry in {path} was measured with other "
            f"params (sha256 {entry.params_sha256[:12]}, now {str(current)[:12]}); "
            f"rerun `stridelab stability --runner {runner} --noise {noise} "
            f"--injection {injection}`"
        )
    units = entry.units
    limit = entry.limit
    bound = entry.kinematic_bound
    config = StabilityConfig(
        runner=runner,
        noise=noise,
        injection=injection,
        resample_hz=resample_hz,
        seeds=(int(seed),),
        horizon_s=entry.horizon_s,
        warmup_s=entry.warmup_s,
    )
    gain = entry.gain
    reference_p2p_rad = None
    if level_survives is None:
        setup = seed_setup((config, int(seed)))
        reference_p2p_rad = setup.reference_p2p_rad

        def level_survives(amplitude: float) -> bool:
            return run_trial(Trial(config, setup, amplitude))[0]

    result = step_down(
        limit,
        None if bound is None else float(bound),
        seed=int(seed),
        stability_seeds=list(entry.seeds),
        n_levels=n_levels,
        level_survives=level_survives,
        step=TOLERANCE_RAD * gain,
        units=units,
    )
    return SetMaximum(
        **{**result.__dict__, "reference_p2p_rad": reference_p2p_rad, "gain_nm_per_rad": gain}
    )
