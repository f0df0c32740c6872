"""Measuring one cell of the limits store and recording it: the seeds' unperturbed runs, the limit
search over them, the kinematic bound on the same runs, and the entry written to limits.toml."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from simulation.core.paths import LIMITS_TOML
from simulation.limits.kinematic_bound import BoundResult, measure_bound
from simulation.limits.store import entry_of, write_entry
from simulation.limits.trials import (
    Progress,
    StabilityConfig,
    StabilityResult,
    measure_limit,
    prepare_seeds,
    search_executor,
)


@dataclass(frozen=True)
class Measured:
    result: StabilityResult
    bound: BoundResult
    entry: dict[str, Any]


def measure_and_record(
    config: StabilityConfig,
    *,
    workers: int | None = None,
    dask: str | None = None,
    path: Path | None = LIMITS_TOML,
    progress: Progress | None = None,
) -> Measured:
    """The limit and the kinematic bound of `config`, written to limits.toml (unless path is
    None). The bound reuses the seeds' unperturbed runs."""
    started = time.perf_counter()
    with search_executor(workers=workers, dask=dask) as executor:
        setups = prepare_seeds(config, executor=executor)
        result = measure_limit(
            config, progress=progress, setups=setups, started=started, executor=executor
        )
    bound = measure_bound(config, setups)
    entry = entry_of(
        result,
        kinematic_bound=bound.search.limit,
        kinematic_bound_above_grid=bound.search.above_grid,
        kinematic_bound_reason=bound.first_reason_above(bound.search.limit),
    )
    if path is not None:
        write_entry(
            entry,
            runner=config.runner,
            noise=config.noise,
            injection=config.injection,
            resample_hz=config.resample_hz,
            path=path,
        )
    return Measured(result, bound, entry)
