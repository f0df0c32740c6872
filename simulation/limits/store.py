"""Writing the limits store (`simulation/results/limits.toml`): a measured result as its typed
entry, merged into the file atomically. The schema and the reader are `simulation.core.limits`."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import mujoco
import tomli_w

from simulation.core.amplitude import pct_of_nominal
from simulation.core.limits import (
    DEFAULT_RESAMPLE_HZ,
    RATES_KEY,
    SCHEMA,
    LimitEntry,
    LimitsError,
    rate_key,
    read_raw,
)
from simulation.core.paths import LIMITS_TOML
from simulation.limits.search import StabilityError
from simulation.limits.trials import GRID_TOP_FACTOR, StabilityConfig, StabilityResult
from simulation.runner.simulate import DEFAULT_WARMUP_S


def entry_of(
    result: StabilityResult,
    *,
    kinematic_bound: float | None = None,
    kinematic_bound_above_grid: bool | None = None,
    kinematic_bound_reason: str | None = None,
) -> dict[str, Any]:
    """The limits.toml entry of a result, checked against the store's schema
    (`simulation.core.limits.LimitEntry`), as the file stores it."""
    c, s = result.config, result.search
    method = (
        f"survival over {len(c.seeds)} seeds (common random numbers) on {len(s.coarse)} "
        f"amplitudes from 0 to {GRID_TOP_FACTOR:g} x the reference DOF's nominal range and "
        f"{len(s.amplitudes) - len(s.coarse)} more where it drops; isotonic (monotone) fit; the "
        f"limit where the fit crosses {c.criterion:.0%}; 95% CI from {s.resamples} bootstrap "
        f"resamples of the seeds; {c.injection} injection"
    )
    entry: dict[str, Any] = {"units": result.units}
    if result.units == "rad":
        entry["limit_rad_p2p"] = s.limit
    else:
        entry["limit_nm_p2p"] = s.limit
        entry["limit_rad_equivalent_p2p"] = result.limit_rad_equivalent
    cell = s.cell()
    entry.update(
        {
            "limit_pct_p2p": result.limit_pct,
            "status": s.status,
            "limit_above_grid": s.above_grid,
            "bracket": list(cell) if cell else [],
            "limit_ci95": list(s.ci95),
            "limit_ci95_pct_p2p": [pct_of_nominal(v, result.reference_p2p_rad)
                                   for v in result.ci95_rad_equivalent],  # fmt: skip
            "bootstrap_resamples": s.resamples,
            "reference_dof": result.reference_dof,
            "reference_p2p_rad": result.reference_p2p_rad,
            "reference_gain_nm_per_rad": result.reference_gain_nm_per_rad,
            "resample_hz": c.resample_hz,
            "horizon_s": c.horizon_s,
            "warmup_s": _warmup_s(c),
            "seeds": list(c.seeds),
            "criterion": c.criterion_text(),
            "criterion_fraction": c.criterion,
            "method": method,
            "grid_amplitude": list(s.coarse),
            "curve_amplitude": list(s.amplitudes),
            "curve_survivors": s.survivors,
            "curve_fit": list(s.fit),
            "curve_fell_seeds": [
                [sd for sd, ok in zip(c.seeds, row, strict=True) if not ok] for row in s.survived
            ],
            "nominal_fell_seeds": list(result.nominal_fell_seeds),
        }
    )
    if kinematic_bound is not None:
        # Same units as the limit, so that the set's maximum is their minimum.
        key = "kinematic_bound_rad_p2p" if result.units == "rad" else "kinematic_bound_nm_p2p"
        entry[key] = kinematic_bound
        entry["kinematic_bound_above_grid"] = bool(kinematic_bound_above_grid)
        if kinematic_bound_reason:
            entry["kinematic_bound_reason"] = kinematic_bound_reason
    entry.update(
        {
            "params_sha256": result.params_sha256 or "",
            "mujoco_version": mujoco.__version__,
            "computed_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "wall_s": result.wall_s,
            "sim_s": result.sim_s,
        }
    )
    return LimitEntry.model_validate(entry).to_toml()


def _warmup_s(config: StabilityConfig) -> float:
    if config.warmup_s is not None:
        return float(config.warmup_s)
    return float(DEFAULT_WARMUP_S)


def write_entry(
    entry: dict[str, Any],
    *,
    runner: str,
    noise: str,
    injection: str,
    resample_hz: float = DEFAULT_RESAMPLE_HZ,
    path: Path = LIMITS_TOML,
) -> None:
    """Merge one entry into limits.toml (atomically replaced), keeping every other entry."""
    try:
        table = read_raw(path)
    except LimitsError as exc:
        raise StabilityError(str(exc)) from None
    slot = table.setdefault(runner, {}).setdefault(noise, {})
    old = slot.get(injection) if isinstance(slot.get(injection), dict) else {}
    rates = dict(old.get(RATES_KEY, {}))
    if resample_hz == DEFAULT_RESAMPLE_HZ:
        new = dict(entry)
    else:
        rates[rate_key(resample_hz)] = dict(entry)
        new = {k: v for k, v in old.items() if k != RATES_KEY}
    if rates:
        new[RATES_KEY] = rates
    slot[injection] = new
    path.parent.mkdir(parents=True, exist_ok=True)
    ordered = {"schema": SCHEMA, **{k: v for k, v in sorted(table.items()) if k != "schema"}}
    tmp = path.with_suffix(".toml.tmp")
    tmp.write_text(
        "# Stability limits measured by simulation.limits (schema: simulation/core/limits.py).\n"
        "# Written by `stridelab stability` and `make validate`; do not edit by hand.\n"
        + tomli_w.dumps(ordered)
    )
    tmp.replace(path)
