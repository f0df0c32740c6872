"""The stability limit as a point on a fitted survival curve, with a bootstrap confidence interval.
Pure numpy and scipy over a survival oracle, like `simulation.limits.search`.

1. Coarse grid: N_COARSE amplitudes evenly from 0 to `top` (twice the reference DOF's range).
2. Fine grid: N_FINE more amplitudes evenly inside the coarse cells on either side of the first
   coarse amplitude whose survival is below the criterion (where the curve drops).
3. Every amplitude is run on the same seeds (common random numbers: a seed is one initial state
   and one noise draw, only scaled by the amplitude), so the seeds are the units of resampling.
4. Fit: survival fraction against amplitude, made monotone non-increasing by isotonic regression
   (`scipy.optimize.isotonic_regression`, the pool-adjacent-violators fit, weighted by seeds); a
   non-monotone raw curve (a seed that falls at 0.975 rad and survives at 0.985) is averaged, not
   read as a limit. The limit is where the fit, linear between amplitudes, last stays at or above
   the criterion (0.9) before first dropping below it.
5. CI: the limit recomputed on B bootstrap resamples of the seeds (drawn with replacement, all
   amplitudes of a seed together), the 2.5th and 97.5th percentiles.

Status: `estimated` (the fit drops below the criterion on the grid), `above_grid` (it never does:
the grid top is a lower bound), `below_grid` (already below without noise: limit 0).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import isotonic_regression

from simulation.limits.search import StabilityError, Survivals, check_survivals, grid_amplitudes

N_COARSE = 13
N_FINE = 8
DEFAULT_CRITERION = 0.9
BOOTSTRAP_RESAMPLES = 2000
STATUSES = ("estimated", "above_grid", "below_grid")

Oracle = Callable[[Sequence[float]], list[Survivals]]


def monotone_fit(amplitudes: Sequence[float], fractions: Sequence[float],
                 weights: Sequence[float] | None = None) -> np.ndarray:  # fmt: skip
    """The non-increasing least-squares fit of survival fractions over ascending amplitudes."""
    y = np.asarray(fractions, dtype=float)
    w = None if weights is None else np.asarray(weights, dtype=float)
    if np.any(np.diff(np.asarray(amplitudes, dtype=float)) <= 0):
        raise StabilityError("survival curve: amplitudes must be strictly ascending")
    return np.asarray(isotonic_regression(y, weights=w, increasing=False).x, dtype=float)


def crossing(amplitudes: Sequence[float], fit: Sequence[float],
             criterion: float) -> tuple[float, str]:  # fmt: skip
    """(limit, status) of a fitted curve: the amplitude where the fit, linear between points,
    first falls below `criterion` (the last amplitude at or above it)."""
    a = np.asarray(amplitudes, dtype=float)
    f = np.asarray(fit, dtype=float)
    below = np.flatnonzero(f < criterion - 1e-12)
    if below.size == 0:
        return float(a[-1]), "above_grid"
    i = int(below[0])
    if i == 0:
        return 0.0, "below_grid"
    # f[i-1] >= criterion > f[i]: linear interpolation inside the cell
    t = (f[i - 1] - criterion) / (f[i - 1] - f[i])
    return float(a[i - 1] + t * (a[i] - a[i - 1])), "estimated"


def limit_of(amplitudes: Sequence[float], survived: np.ndarray,
             criterion: float) -> tuple[float, str, np.ndarray]:  # fmt: skip
    """(limit, status, fit) of a (amplitudes, seeds) bool matrix."""
    m = np.asarray(survived, dtype=bool)
    fit = monotone_fit(amplitudes, m.mean(axis=1))
    limit, status = crossing(amplitudes, fit, criterion)
    return limit, status, fit


def bootstrap_ci(amplitudes: Sequence[float], survived: np.ndarray, criterion: float,
                 rng: np.random.Generator, resamples: int = BOOTSTRAP_RESAMPLES,
                 level: float = 0.95) -> tuple[float, float]:  # fmt: skip
    """The percentile bootstrap interval of the limit, resampling seeds (columns) with
    replacement."""
    m = np.asarray(survived, dtype=bool)
    n = m.shape[1]
    limits = np.empty(resamples)
    for b in range(resamples):
        cols = rng.integers(0, n, size=n)
        limits[b] = limit_of(amplitudes, m[:, cols], criterion)[0]
    lo, hi = np.percentile(limits, [50 * (1 - level), 50 * (1 + level)])
    return float(lo), float(hi)


@dataclass(frozen=True)
class SurvivalCurve:
    """What the measurement found; amplitudes ascending, survival per amplitude and seed."""
    amplitudes: tuple[float, ...]
    survived: tuple[Survivals, ...]
    fit: tuple[float, ...]
    limit: float
    status: str
    ci95: tuple[float, float]
    criterion: float
    n_seeds: int
    resamples: int
    coarse: tuple[float, ...]

    @property
    def survivors(self) -> list[int]:
        return [int(sum(row)) for row in self.survived]

    @property
    def above_grid(self) -> bool:
        return self.status == "above_grid"

    def cell(self) -> tuple[float, float] | None:
        """The amplitudes on either side of the crossing (None when not estimated)."""
        if self.status != "estimated":
            return None
        a = np.asarray(self.amplitudes)
        i = int(np.searchsorted(a, self.limit, side="right"))
        return float(a[max(i - 1, 0)]), float(a[min(i, len(a) - 1)])


def fine_amplitudes(coarse: Sequence[float], fractions: Sequence[float], criterion: float,
                    n_fine: int = N_FINE) -> list[float]:  # fmt: skip
    """N_FINE amplitudes inside the coarse cells on either side of the first coarse amplitude
    below the criterion (none when the coarse curve never drops, or drops at 0)."""
    below = [i for i, f in enumerate(fractions) if f < criterion - 1e-12]
    if not below or below[0] == 0:
        return []
    i = below[0]
    lo = coarse[i - 1]
    hi = coarse[min(i + 1, len(coarse) - 1)]
    inside = np.linspace(lo, hi, n_fine + 2)[1:-1]
    return [float(a) for a in inside if not np.any(np.isclose(a, coarse))]


def measure_curve(
    oracle: Oracle, *, top: float, n_seeds: int, rng: np.random.Generator,
    criterion: float = DEFAULT_CRITERION, n_coarse: int = N_COARSE, n_fine: int = N_FINE,
    resamples: int = BOOTSTRAP_RESAMPLES,
) -> SurvivalCurve:  # fmt: skip
    """Coarse grid, fine grid near the drop, monotone fit, limit and bootstrap CI."""
    if not (isinstance(criterion, int | float) and 0.0 < criterion < 1.0):
        raise StabilityError(f"criterion: a survival fraction in (0, 1), got {criterion!r}")
    if n_coarse < 12:
        raise StabilityError(f"n_coarse: at least 12 amplitudes, got {n_coarse}")
    if isinstance(n_seeds, bool) or not isinstance(n_seeds, int) or n_seeds < 2:
        raise StabilityError(f"seeds: at least 2 seeds for a bootstrap, got {n_seeds!r}")
    coarse = [float(a) for a in grid_amplitudes(top, n_coarse)]
    answered = check_survivals(oracle(coarse), len(coarse), n_seeds)
    rows: dict[float, Survivals] = dict(zip(coarse, answered, strict=True))
    fractions = [sum(rows[a]) / n_seeds for a in coarse]
    fine = fine_amplitudes(coarse, fractions, criterion, n_fine)
    if fine:
        rows.update(zip(fine, check_survivals(oracle(fine), len(fine), n_seeds), strict=True))
    amps = sorted(rows)
    matrix = np.array([rows[a] for a in amps], dtype=bool)
    limit, status, fit = limit_of(amps, matrix, criterion)
    ci = bootstrap_ci(amps, matrix, criterion, rng, resamples) if resamples > 0 else (limit, limit)
    return SurvivalCurve(
        amplitudes=tuple(amps),
        survived=tuple(tuple(bool(x) for x in rows[a]) for a in amps),
        fit=tuple(float(x) for x in fit),
        limit=limit,
        status=status,
        ci95=ci,
        criterion=float(criterion),
        n_seeds=n_seeds,
        resamples=resamples,
        coarse=tuple(coarse),
    )
