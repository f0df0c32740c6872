"""The precompute: a request resolved to its source, the set's maximum, one task per level on the
executor, rendered and encoded, with figures, manifest and code hash; and sweeps of requests."""

from __future__ import annotations

from simulation.core.request import PrecomputeError, SetRequest
from simulation.pipeline.build import build_set
from simulation.pipeline.levels import LevelTask, run_level
from simulation.pipeline.sources import Source, prepared_source, resolve_source
from simulation.pipeline.sweep import load_sweep

__all__ = [
    "LevelTask",
    "PrecomputeError",
    "SetRequest",
    "Source",
    "build_set",
    "load_sweep",
    "prepared_source",
    "resolve_source",
    "run_level",
]
