"""Complete limits-store entries for tests that write a limits.toml of their own: every key the
store's schema requires (`simulation.core.limits.LimitEntry`), with the given values on top."""

from __future__ import annotations

from typing import Any

import tomli_w

from simulation.core.limits import LimitEntry

BASE: dict[str, Any] = {
    "units": "rad", "limit_rad_p2p": 0.5, "limit_pct_p2p": 40.0, "status": "bracketed",
    "limit_above_grid": False, "bracket": [], "reference_dof": "shoulder_l_y",
    "reference_p2p_rad": 1.25, "reference_gain_nm_per_rad": 120.0, "resample_hz": 30.0,
    "horizon_s": 10.0, "warmup_s": 5.0, "seeds": [0, 1], "criterion": "test",
    "criterion_fraction": 0.5, "tolerance": 0.01, "method": "test entry",
    "grid_amplitude": [0.0, 0.5], "curve_amplitude": [0.0, 0.5], "curve_survivors": [2, 1],
    "curve_fell_seeds": [[], [1]],
}  # fmt: skip


def full_entry(**values: Any) -> dict[str, Any]:
    """A valid entry: BASE with `values` on top (checked against the schema)."""
    return LimitEntry.model_validate({**BASE, **values}).to_toml()


def limits_toml(runner: str, noise: str, injection: str, **values: Any) -> str:
    """The text of a limits file holding one full entry."""
    return tomli_w.dumps({runner: {noise: {injection: full_entry(**values)}}})
