"""The stability limit: the pure search over a survival oracle, the simulated trials, the kinematic
bound, the limits store's writer and a set's maximum."""

from __future__ import annotations

from simulation.limits.record import measure_and_record
from simulation.limits.search import LimitSearch, StabilityError, search_limit
from simulation.limits.set_maximum import SetMaximum, set_maximum_for
from simulation.limits.store import write_entry
from simulation.limits.trials import StabilityConfig, measure_limit

__all__ = [
    "LimitSearch",
    "SetMaximum",
    "StabilityConfig",
    "StabilityError",
    "measure_and_record",
    "measure_limit",
    "search_limit",
    "set_maximum_for",
    "write_entry",
]
