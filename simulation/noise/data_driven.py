"""`data_driven` noise: arm variability learned from real runners' cycle-to-cycle differences.

The data: for each gait cycle of the clips (`cycles`, shape (C, P, J): C cycles, P phase points,
J arm DOFs, phase i / P from right touchdown), its deviation from the clips' mean phase-indexed
curve. The model (`fit_deviation_model`):

1. each cycle's deviation of each DOF is smoothed onto a periodic Fourier basis of H harmonics
   (a constant and H cosine/sine pairs over the phase), so a sampled curve is smooth and its
   value at phase 1 equals its value at phase 0;
2. a functional PCA jointly over the DOFs: the SVD of the (C, J (2H + 1)) coefficient matrix,
   so a component moves all DOFs together and the DOFs' cross-correlations are kept; the first
   K components (the fewest holding `variance_kept` of the variance, at most C - 1) are kept,
   each scaled by its standard deviation.

A signal (`DataDrivenSignals`): per cycle k a score vector z_k of K independent standard normals
truncated to [-3, 3], drawn from one Generator seeded by the set's seed; cycle k's deviation is
d_k(phi) = sum_i z_k,i c_i(phi). At u = k + phi the signal is

    cos(pi/2 s(phi)) d_k(phi) + sin(pi/2 s(phi)) d_(k+1)(phi),   s(phi) = (1 - cos(pi phi)) / 2,

which is d_k(0) at u = k and d_(k+1)(1) = d_(k+1)(0) at u = k + 1: continuous, with a continuous
derivative (s' = 0 at both ends), and of constant variance within the cycle (cos^2 + sin^2 = 1).

Units: the signal is divided by `unit_p2p`, the mean per-cycle peak-to-peak of the reference
DOF's signal (measured on 4000 model cycles from a fixed generator), so amplitude A (rad p2p on
the reference DOF) means what it means for the other types: the mean per-cycle peak-to-peak of
the deviation on the reference DOF is A. The other DOFs keep the data's own sizes relative to it
(every scale is 1; the scale table is reported beside them). |signal| never exceeds
`bound` = 3 sqrt(2) sum_i max|c_i| / unit_p2p per DOF.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field

import numpy as np

HARMONICS = 4
VARIANCE_KEPT = 0.95
TRUNCATE_SD = 3.0
UNIT_CYCLES = 4000
BOOTSTRAP = 2000


class DataModelError(ValueError):
    """Cycles a model cannot be fitted on; the message says what is missing."""


def fourier_basis(n_phase: int, harmonics: int = HARMONICS) -> np.ndarray:
    """(2H + 1, P): a constant and cos / sin of 2 pi h phi for h = 1..H, at phi = i / P."""
    phi = np.arange(n_phase) / n_phase
    rows = [np.ones(n_phase)]
    for h in range(1, harmonics + 1):
        rows += [np.cos(2 * np.pi * h * phi), np.sin(2 * np.pi * h * phi)]
    return np.array(rows)


def _basis_at(phi: np.ndarray, harmonics: int) -> np.ndarray:
    rows = [np.ones_like(phi)]
    for h in range(1, harmonics + 1):
        rows += [np.cos(2 * np.pi * h * phi), np.sin(2 * np.pi * h * phi)]
    return np.array(rows)


@dataclass(frozen=True)
class DeviationModel:
    """The fitted model (module docstring)."""

    dofs: tuple[str, ...]
    reference_dof: str
    harmonics: int
    # (K, J, 2H + 1): component i's Fourier coefficients per DOF, scaled by its SD (rad)
    components: np.ndarray
    explained: np.ndarray  # (K,) share of the variance each component carries
    explained_all: np.ndarray  # (C - 1,) the same for every component, kept or not
    n_cycles: int
    source_sha256: str
    unit_p2p: float = field(default=0.0)  # rad: the reference DOF's mean per-cycle p2p

    @property
    def n_components(self) -> int:
        return int(self.components.shape[0])

    def curves(self, scores: np.ndarray, phi: np.ndarray) -> np.ndarray:
        """(N, J, len(phi)) the deviation curves (rad) of N score vectors (N, K) at phases phi."""
        basis = _basis_at(np.asarray(phi, dtype=float), self.harmonics)  # (B, P)
        per_component = np.einsum("kjb,bp->kjp", self.components, basis)
        return np.einsum("nk,kjp->njp", np.atleast_2d(scores), per_component)

    def relative_p2p(self) -> dict[str, float]:
        """Each DOF's mean per-cycle peak-to-peak relative to the reference DOF's, from the
        model's own curves (what the data say the sizes are)."""
        rng = np.random.Generator(np.random.PCG64(0))
        curves = self.curves(truncated_normal(rng, (UNIT_CYCLES, self.n_components)),
                             np.arange(100) / 100)
        p2p = np.ptp(curves, axis=2).mean(axis=0)
        ref = p2p[self.dofs.index(self.reference_dof)]
        return {d: float(p2p[j] / ref) for j, d in enumerate(self.dofs)}

    def bound(self) -> dict[str, float]:
        """Per DOF, the most the unit signal can reach in absolute value (module docstring)."""
        basis = _basis_at(np.arange(400) / 400, self.harmonics)
        peaks = np.abs(np.einsum("kjb,bp->kjp", self.components, basis)).max(axis=2)  # (K, J)
        total = TRUNCATE_SD * math.sqrt(2.0) * peaks.sum(axis=0) / self.unit_p2p
        return {d: float(total[j]) for j, d in enumerate(self.dofs)}

    def to_manifest(self) -> dict[str, object]:
        return {
            "source_sha256": self.source_sha256,
            "cycles": self.n_cycles,
            "harmonics": self.harmonics,
            "components": self.n_components,
            "explained_variance": [round(float(v), 4) for v in self.explained],
            "unit_p2p_rad": round(self.unit_p2p, 6),
            "relative_p2p": {d: round(v, 4) for d, v in self.relative_p2p().items()},
        }


def truncated_normal(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Standard normals redrawn until within +-TRUNCATE_SD (a fixed number of draws per value
    per round, so the stream depends only on the generator's state)."""
    out = rng.standard_normal(shape)
    bad = np.abs(out) > TRUNCATE_SD
    while bad.any():
        out[bad] = rng.standard_normal(int(bad.sum()))
        bad = np.abs(out) > TRUNCATE_SD
    return out


def cycle_deviations(cycles: np.ndarray) -> np.ndarray:
    """(C, P, J) each cycle minus the mean over cycles."""
    cycles = np.asarray(cycles, dtype=float)
    if cycles.ndim != 3 or cycles.shape[0] < 3:
        raise DataModelError(
            f"cycles: need an array (cycles, phases, DOFs) of 3 cycles or more, got shape "
            f"{cycles.shape}")
    if not np.all(np.isfinite(cycles)):
        raise DataModelError("cycles: contain NaN or infinite values")
    return cycles - cycles.mean(axis=0, keepdims=True)


def fit_deviation_model(cycles: np.ndarray, dofs: tuple[str, ...], reference_dof: str, *,
                        harmonics: int = HARMONICS, variance_kept: float = VARIANCE_KEPT,
                        source: str = "", calibrate: bool = True) -> DeviationModel:
    """The model of the cycles' deviations (module docstring). `source` names the data (its hash
    is recorded so a set says which clips taught it); `calibrate`: measure `unit_p2p` (what a
    signal needs; a bootstrap refit that only reads the variance shares does not)."""
    deviations = cycle_deviations(cycles)
    n_cycles, n_phase, n_dofs = deviations.shape
    if n_dofs != len(dofs) or reference_dof not in dofs:
        raise DataModelError(f"dofs: {n_dofs} columns but {len(dofs)} names, or no "
                             f"{reference_dof!r} among them")
    if not 0 < variance_kept <= 1:
        raise DataModelError(f"variance_kept: must be in (0, 1], got {variance_kept}")
    basis = fourier_basis(n_phase, harmonics)  # (B, P)
    # Least-squares coefficients of every (cycle, DOF) curve on the basis.
    projector = np.linalg.pinv(basis.T)  # (B, P)
    coef = np.einsum("bp,cpj->cjb", projector, deviations)  # (C, J, B)
    flat = coef.reshape(n_cycles, -1)
    _u, sv, vt = np.linalg.svd(flat, full_matrices=False)
    variance = sv ** 2 / (n_cycles - 1)
    usable = min(n_cycles - 1, len(sv))
    share = variance[:usable] / variance[:usable].sum()
    k = int(np.searchsorted(np.cumsum(share), variance_kept - 1e-12) + 1)
    k = min(k, usable)
    components = (np.sqrt(variance[:k])[:, None] * vt[:k]).reshape(k, n_dofs, len(basis))
    digest = hashlib.sha256(source.encode() + np.ascontiguousarray(cycles).tobytes()).hexdigest()
    model = DeviationModel(dofs=tuple(dofs), reference_dof=reference_dof, harmonics=harmonics,
                           components=components, explained=share[:k], explained_all=share,
                           n_cycles=n_cycles, source_sha256=digest)
    if not calibrate:
        return model
    rng = np.random.Generator(np.random.PCG64(0))
    signals = DataDrivenSignals(model, rng=rng, unit_p2p=1.0)
    u = np.arange(0, UNIT_CYCLES, 0.01)
    ref = signals.values(u)[:, model.dofs.index(reference_dof)].reshape(UNIT_CYCLES, 100)
    return DeviationModel(**{**model.__dict__, "unit_p2p": float(np.ptp(ref, axis=1).mean())})


class DataDrivenSignals:
    """The joint unit signals of every DOF of a model, one score vector per cycle from `rng`
    (module docstring); values(u) for u >= 0, shape (len(u), J)."""

    def __init__(self, model: DeviationModel, rng: np.random.Generator,
                 unit_p2p: float | None = None) -> None:
        self.model = model
        self._rng = rng
        self._scores = np.zeros((0, model.n_components))
        self.unit_p2p = float(model.unit_p2p if unit_p2p is None else unit_p2p)
        if not self.unit_p2p > 0:
            raise DataModelError("unit_p2p: the model's reference DOF does not vary")

    def scores(self, n: int) -> np.ndarray:
        """The first n cycles' score vectors (drawn in order as needed, so a longer request
        extends a shorter one)."""
        if n > len(self._scores):
            more = truncated_normal(self._rng, (max(n - len(self._scores), 64),
                                                self.model.n_components))
            self._scores = np.vstack([self._scores, more])
        return self._scores[:n]

    def values(self, u: np.ndarray) -> np.ndarray:
        u = np.asarray(u, dtype=float).reshape(-1)
        if u.size and (not np.all(np.isfinite(u)) or u.min() < 0):
            raise DataModelError("cycle_u: data-driven noise is defined for finite u >= 0")
        cycle = np.floor(u).astype(np.int64)
        phi = u - cycle
        scores = self.scores(int(cycle.max(initial=0)) + 2)
        basis = _basis_at(phi, self.model.harmonics)  # (B, N)
        comps = self.model.components  # (K, J, B)
        here = np.einsum("nk,kjb,bn->nj", scores[cycle], comps, basis)
        after = np.einsum("nk,kjb,bn->nj", scores[cycle + 1], comps, basis)
        s = 0.5 * (1.0 - np.cos(np.pi * phi))
        w_here, w_after = np.cos(0.5 * np.pi * s), np.sin(0.5 * np.pi * s)
        return (w_here[:, None] * here + w_after[:, None] * after) / self.unit_p2p


def bootstrap_correlations(deviations: np.ndarray, rng: np.random.Generator,
                           n_boot: int = BOOTSTRAP) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The DOFs' correlation matrix of deviations pooled over cycles and phases, and its 95%
    percentile bootstrap interval over cycles (resampled with replacement): (r, low, high)."""
    deviations = np.asarray(deviations, dtype=float)
    n = deviations.shape[0]

    def corr(sample: np.ndarray) -> np.ndarray:
        flat = sample.reshape(-1, sample.shape[2])
        return np.corrcoef(flat, rowvar=False)

    draws = np.array([corr(deviations[rng.integers(0, n, n)]) for _ in range(n_boot)])
    return corr(deviations), np.nanpercentile(draws, 2.5, axis=0), np.nanpercentile(
        draws, 97.5, axis=0)


def component_share_intervals(deviations: np.ndarray, model: DeviationModel,
                              rng: np.random.Generator, n_boot: int = BOOTSTRAP
                              ) -> tuple[np.ndarray, np.ndarray]:
    """95% percentile bootstrap intervals (over cycles) of the share of variance carried by each
    of the model's components, refitting on each resample: (low, high), each (K,)."""
    n = deviations.shape[0]
    shares = []
    for _ in range(n_boot):
        sample = deviations[rng.integers(0, n, n)]
        refit = fit_deviation_model(sample, model.dofs, model.reference_dof,
                                    harmonics=model.harmonics, variance_kept=1.0,
                                    calibrate=False)
        row = np.zeros(model.n_components)
        got = refit.explained_all[:model.n_components]
        row[:len(got)] = got
        shares.append(row)
    shares_arr = np.array(shares)
    return np.percentile(shares_arr, 2.5, axis=0), np.percentile(shares_arr, 97.5, axis=0)
