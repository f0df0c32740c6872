"""The limit search as a pure function over a survival oracle: survival over seeds on a fixed grid
of amplitudes, then bisection in the first grid cell where survival drops below the criterion.

A runner that never drops below the criterion on the grid has its limit reported as "above the
grid" (the grid's top, a lower bound); one that already fails without noise as "below the grid"
(limit 0). Tested with synthetic oracles; `simulation.limits.trials` is the oracle that simulates.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

N_GRID = 12


DEFAULT_CRITERION = 0.9


TOLERANCE_RAD = 0.01


Survivals = tuple[bool, ...]


Oracle = Callable[[Sequence[float]], list[Survivals]]
"""oracle(amplitudes) -> for each amplitude, whether each seed survived (same seed order)."""


class StabilityError(ValueError):
    """A setting the stability search cannot use; the message names the parameter."""


def required_survivors(n_seeds: int, criterion: float) -> int:
    """The fewest surviving seeds that meet the criterion (fraction of seeds, 0.9 = 9 of 10)."""
    if isinstance(n_seeds, bool) or not isinstance(n_seeds, int) or n_seeds < 1:
        raise StabilityError(f"seeds: need at least one seed, got {n_seeds!r}")
    if not (isinstance(criterion, int | float) and 0.0 < criterion <= 1.0):
        raise StabilityError(f"criterion: a fraction of seeds in (0, 1], got {criterion!r}")
    # The tolerance keeps 0.9 * 10 at 9 despite binary floating point.
    return max(1, math.ceil(criterion * n_seeds - 1e-9))


def grid_amplitudes(top: float, n_grid: int = N_GRID) -> np.ndarray:
    """The fixed grid: n_grid amplitudes evenly spaced from 0 to `top` inclusive."""
    if not (math.isfinite(top) and top > 0):
        raise StabilityError(f"grid top: must be a positive amplitude, got {top!r}")
    if isinstance(n_grid, bool) or not isinstance(n_grid, int) or n_grid < 2:
        raise StabilityError(f"n_grid: at least 2 grid points, got {n_grid!r}")
    return np.linspace(0.0, top, n_grid)


@dataclass(frozen=True)
class SurvivalPoint:
    amplitude: float
    survived: Survivals  # per seed, in the search's seed order

    @property
    def n_survived(self) -> int:
        return int(sum(self.survived))

    @property
    def fraction(self) -> float:
        return self.n_survived / len(self.survived)


@dataclass(frozen=True)
class LimitSearch:
    """What the search found. `limit` is the largest amplitude known to meet the criterion below
    the first failure (0 when the runner fails without noise; the grid top when it never fails)."""
    grid: tuple[SurvivalPoint, ...]
    bisection: tuple[SurvivalPoint, ...]
    limit: float
    status: str
    bracket: tuple[float, float] | None
    required: int
    n_seeds: int
    tolerance: float

    @property
    def above_grid(self) -> bool:
        return self.status == "above_grid"

    def curve(self) -> list[SurvivalPoint]:
        """Every amplitude evaluated, ascending (grid and bisection)."""
        return sorted((*self.grid, *self.bisection), key=lambda p: p.amplitude)


def check_survivals(result: list[Survivals], n_amplitudes: int, n_seeds: int) -> list[Survivals]:
    """An oracle's answer as bool rows, StabilityError when its shape is not (amplitudes, seeds)."""
    if len(result) != n_amplitudes:
        raise StabilityError(
            f"oracle: returned {len(result)} results for {n_amplitudes} amplitudes"
        )
    out = []
    for row in result:
        row = tuple(bool(x) for x in row)
        if len(row) != n_seeds:
            raise StabilityError(f"oracle: returned {len(row)} seeds, expected {n_seeds}")
        out.append(row)
    return out


def search_limit(
    oracle: Oracle,
    *,
    top: float,
    n_seeds: int,
    criterion: float = DEFAULT_CRITERION,
    n_grid: int = N_GRID,
    tolerance: float = TOLERANCE_RAD,
) -> LimitSearch:
    """Grid, then bisection in the first grid cell where survival drops below the criterion.

    The bracket is the FIRST drop, so a non-monotone curve (survival recovering at a larger
    amplitude) does not lift the limit above an amplitude that already failed.
    """
    if not (math.isfinite(tolerance) and tolerance > 0):
        raise StabilityError(f"tolerance: must be > 0, got {tolerance!r}")
    need = required_survivors(n_seeds, criterion)
    amps = grid_amplitudes(top, n_grid)
    rows = check_survivals(oracle([float(a) for a in amps]), len(amps), n_seeds)
    grid = tuple(SurvivalPoint(float(a), r) for a, r in zip(amps, rows, strict=True))
    failed = [i for i, p in enumerate(grid) if p.n_survived < need]
    if not failed:
        return LimitSearch(grid, (), float(amps[-1]), "above_grid", None, need, n_seeds, tolerance)
    first = failed[0]
    if first == 0:
        return LimitSearch(grid, (), 0.0, "below_grid", None, need, n_seeds, tolerance)
    lo, hi = float(amps[first - 1]), float(amps[first])
    bisection: list[SurvivalPoint] = []
    while hi - lo > tolerance * (1 + 1e-9):
        mid = 0.5 * (lo + hi)
        (row,) = check_survivals(oracle([mid]), 1, n_seeds)
        point = SurvivalPoint(mid, row)
        bisection.append(point)
        if point.n_survived >= need:
            lo = mid
        else:
            hi = mid
    bracket = (float(amps[first - 1]), float(amps[first]))
    return LimitSearch(grid, tuple(bisection), lo, "bracketed", bracket, need, n_seeds, tolerance)
