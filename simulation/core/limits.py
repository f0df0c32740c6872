"""The limits store's schema and its reader: `simulation/results/limits.toml`, MuJoCo-free so the
web tier and the demo can read it. The search that measures the entries and the writer live in
`simulation.limits`.

## `simulation/results/limits.toml` (schema `stridelab.limits/1`)

Written by `stridelab stability` and `make validate` (`simulation.limits.store.write_entry`), read
by the precompute's `--limit auto` and the set maximum. One table per runner, noise type and
injection, for the default resample rate (30 Hz):

    schema = "stridelab.limits/1"
    [male.in_phase_sine.sensor]
    units = "rad"                     # "N m" for torque injection
    limit_rad_p2p = 0.65              # sensor only: the limit on the reference DOF, rad p2p
    limit_nm_p2p = 78.0               # torque only: the limit on the reference DOF, N m p2p
    limit_rad_equivalent_p2p = 0.65   # torque only: limit_nm_p2p / reference_gain_nm_per_rad
    limit_pct_p2p = 43.3              # limit (rad or rad-equivalent) as % of reference_p2p_rad
    status = "bracketed"              # or "above_grid" (never dropped) or "below_grid"
    limit_above_grid = false
    bracket = [0.60, 0.66]            # the grid cell the bisection refined (units as above)
    reference_dof = "shoulder_l_y"
    reference_p2p_rad = 1.5           # mean over the seeds' unperturbed runs
    reference_gain_nm_per_rad = 120.0 # the reference servo's kp
    resample_hz = 30.0                # the white noise's draw rate (unused by the other types)
    horizon_s = 10.0
    warmup_s = 5.0
    seeds = [0, 1, ..., 9]
    criterion = "at least 9 of 10 seeds survive 10 s"
    criterion_fraction = 0.9
    tolerance = 0.01                  # bisection tolerance (units as above)
    method = "..."                    # a sentence
    grid_amplitude = [...]            # the 12 grid amplitudes
    curve_amplitude = [...]           # every amplitude simulated (grid and bisection), ascending
    curve_survivors = [...]           # seeds that survived there
    curve_fell_seeds = [[...], ...]   # which seeds fell there
    nominal_fell_seeds = []           # seeds that fell without noise
    kinematic_bound_rad_p2p = 1.2     # simulation.limits.kinematic_bound (torque: ..._nm_p2p)
    kinematic_bound_above_grid = false
    kinematic_bound_reason = "..."    # one seed's violation just above the bound
    params_sha256 = "..."             # of simulation/params/<runner>.toml
    mujoco_version = "4.0.0"
    computed_utc = "2026-12-13T18:00:00Z"
    wall_s = 180.0
    sim_s = 2700.0                    # simulated seconds, warm-ups included

Another resample rate goes in a sub-table of that entry with the same keys:
`[male.white.sensor.by_resample_hz."60"]`. `[checks.<runner>]` holds the validation's 100-s check,
the injection comparison and the measured scale table (`research.validate_stability`).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from simulation.core.paths import LIMITS_TOML

SCHEMA = "stridelab.limits/2"
SCHEMAS_READ = ("stridelab.limits/1", SCHEMA)
DEFAULT_RESAMPLE_HZ = 30.0
# "estimated": a survival-curve entry (schema 2); "bracketed": a bisection entry (schema 1).
STATUSES = ("estimated", "bracketed", "above_grid", "below_grid")
RATES_KEY = "by_resample_hz"  # sub-tables of the entries measured at other resample rates
CHECKS_KEY = "checks"  # [checks.<runner>]: the validation's figures, not limits


class LimitsError(ValueError):
    """A limits file that cannot be read; the message names the file and the key."""


class LimitEntry(BaseModel):
    """One measured cell (runner, noise type, injection, resample rate) of the limits store."""
    model_config = ConfigDict(extra="forbid", frozen=True)

    units: Literal["rad", "N m"]
    limit_rad_p2p: float | None = None
    limit_nm_p2p: float | None = None
    limit_rad_equivalent_p2p: float | None = None
    limit_pct_p2p: float
    status: Literal["estimated", "bracketed", "above_grid", "below_grid"]
    limit_above_grid: bool = False
    bracket: list[float] = Field(default_factory=list)
    limit_ci95: list[float] = Field(default_factory=list)  # schema 2 (units as the limit)
    limit_ci95_pct_p2p: list[float] = Field(default_factory=list)  # schema 2
    bootstrap_resamples: int = 0  # schema 2
    reference_dof: str
    reference_p2p_rad: float
    reference_gain_nm_per_rad: float
    resample_hz: float = DEFAULT_RESAMPLE_HZ
    horizon_s: float
    warmup_s: float
    seeds: list[int]
    criterion: str
    criterion_fraction: float
    tolerance: float | None = None  # schema 1: the bisection's tolerance
    method: str
    grid_amplitude: list[float]
    curve_amplitude: list[float]
    curve_survivors: list[int]
    curve_fit: list[float] = Field(default_factory=list)  # schema 2: the monotone fit
    curve_fell_seeds: list[list[int]]
    nominal_fell_seeds: list[int] = Field(default_factory=list)
    kinematic_bound_rad_p2p: float | None = None
    kinematic_bound_nm_p2p: float | None = None
    kinematic_bound_above_grid: bool | None = None
    kinematic_bound_reason: str | None = None
    params_sha256: str = ""
    mujoco_version: str = ""
    computed_utc: str = ""
    wall_s: float = 0.0
    sim_s: float = 0.0

    @property
    def gain(self) -> float:
        """Amplitude units per rad on the reference DOF: 1 (sensor) or the servo's k (torque)."""
        return 1.0 if self.units == "rad" else float(self.reference_gain_nm_per_rad)

    @property
    def limit(self) -> float:
        """The limit in the entry's own units (rad, or N m for torque)."""
        value = self.limit_rad_p2p if self.units == "rad" else self.limit_nm_p2p
        if value is None:
            raise LimitsError(f"limits: a {self.units} entry without its limit")
        return float(value)

    @property
    def limit_rad(self) -> float:
        """The limit in rad on the reference DOF (torque: its rad-equivalent, tau / k)."""
        if self.units == "N m" and self.limit_rad_equivalent_p2p is not None:
            return float(self.limit_rad_equivalent_p2p)
        return self.limit / self.gain

    @property
    def kinematic_bound(self) -> float | None:
        """The kinematic bound in the entry's own units, if measured."""
        return self.kinematic_bound_rad_p2p if self.units == "rad" else self.kinematic_bound_nm_p2p

    @property
    def kinematic_bound_rad(self) -> float | None:
        bound = self.kinematic_bound
        return None if bound is None else float(bound) / self.gain

    @property
    def curve_amplitudes_rad(self) -> list[float]:
        """Every simulated amplitude in rad(-equivalent), the unit of a set's levels."""
        return [float(a) / self.gain for a in self.curve_amplitude]

    def to_toml(self) -> dict[str, Any]:
        """The entry as limits.toml stores it (unset optional keys left out)."""
        return self.model_dump(exclude_none=True)


def rate_key(resample_hz: float) -> str:
    return f"{resample_hz:g}"


class LimitsTable:
    """A parsed limits file: typed entries by (runner, noise, injection, resample rate)."""

    def __init__(self, raw: dict[str, Any], path: Path) -> None:
        self.raw = raw
        self.path = path

    def entry(self, runner: str, noise: str, injection: str,
              resample_hz: float = DEFAULT_RESAMPLE_HZ) -> LimitEntry | None:
        """The entry for a runner, noise, injection and resample rate, or None."""
        found = lookup(self.raw, runner, noise, injection, resample_hz)
        if found is None:
            return None
        try:
            return LimitEntry.model_validate(found)
        except ValidationError as exc:
            first = exc.errors()[0]
            key = ".".join(str(p) for p in first["loc"])
            raise LimitsError(
                f"limits: {self.path} [{runner}.{noise}.{injection}] {key}: {first['msg']}"
            ) from None

    def checks(self, runner: str) -> dict[str, Any]:
        """The validation's `[checks.<runner>]` table (empty when absent)."""
        found = self.raw.get(CHECKS_KEY, {}).get(runner, {})
        return found if isinstance(found, dict) else {}


def read_raw(path: Path = LIMITS_TOML) -> dict[str, Any]:
    """The file's TOML as a dict ({} when there is no file)."""
    if not path.is_file():
        return {}
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise LimitsError(f"limits: {path} is not valid TOML ({exc})") from None


def read_limits(path: Path = LIMITS_TOML) -> LimitsTable:
    return LimitsTable(read_raw(path), path)


def lookup(
    table: dict[str, Any],
    runner: str,
    noise: str,
    injection: str,
    resample_hz: float = DEFAULT_RESAMPLE_HZ,
) -> dict[str, Any] | None:
    """The raw entry for a runner, noise, injection and resample rate, or None."""
    entry = table.get(runner, {}).get(noise, {}).get(injection)
    if not isinstance(entry, dict):
        return None
    if resample_hz == DEFAULT_RESAMPLE_HZ:
        return {k: v for k, v in entry.items() if k != RATES_KEY} if "status" in entry else None
    found = entry.get(RATES_KEY, {}).get(rate_key(resample_hz))
    return found if isinstance(found, dict) else None
