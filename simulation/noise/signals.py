"""Noise generators for the arm DOFs (paper section 3.1). Pure numpy.

Every generator here returns *unit* signals: peak-to-peak bound 1, values in [-0.5, 0.5]. A DOF's
perturbation is `amplitude_rad_p2p * scale[dof] * signal(x)`, so the levels of a stimulus set share
the same random draws and differ only in that factor (common random numbers).

Each DOF draws from its own Generator, made from a `SeedSequence` of the set's seed keyed by the
DOF's name: DOFs are independent (as the paper treats them), and adding a DOF leaves the others'
noise as it was. Draws are made lazily but always in order, so a signal's values depend neither on
the duration it was made for nor on the order it is queried in.

Types (A = the DOF's peak-to-peak amplitude; the unit signals below have A = 1):
- `white`: iid uniform on [-A/2, A/2], drawn at `resample_hz` and held (or linearly interpolated).
- `sinusoidal`: a(t) sin(phi(t)), a(t) in [0, A/2], instantaneous frequency f(t) = phi'(t) / 2 pi in
  [f_min, f_max] (default 0.5 to 3 Hz), each cosine-interpolated between random keys drawn at
  `sine_key_hz` (after Perlin's noise and Schlick's wave generators), phi(0) uniform on [0, 2 pi).
- `in_phase_sine`, `in_phase_triangle`: knots at the DOF's nominal maximum and minimum in every gait
  cycle (phases from `knot_phases_from_nominal`), knot values iid uniform on [-A/2, A/2] ("the value
  of the maximum amplitude is a white noise process"), raised-cosine or linear between knots, in the
  cycle coordinate u, so the perturbation stays in phase with the movement.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from simulation.core.amplitude import check_amplitude_rad
from simulation.core.dofs import ARM_NOISE_DOFS
from simulation.core.vocabulary import IN_PHASE_TYPES, NOISE_TYPES
from simulation.noise.data_driven import DataDrivenSignals, DeviationModel
from simulation.noise.scaling import ScalingError, check_dofs, full_cycles

__all__ = [
    "ARM_NOISE_DOFS",
    "IN_PHASE_TYPES",
    "NOISE_TYPES",
    "NoiseError",
    "NoiseSpec",
    "UnitSignal",
    "dof_seed_sequence",
    "knot_phases_from_nominal",
    "noise_rad",
    "unit_signals",
]

Domain = Literal["time_s", "cycle_u"]

_BOUNDARY_SLACK = 1e-9


class NoiseError(ValueError):
    """A noise setting or input the generators cannot use; the message names the parameter."""


def _finite_positive(value: float, name: str) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise NoiseError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(number) or number <= 0:
        raise NoiseError(f"{name}: must be a finite number > 0, got {value!r}")
    return number


@dataclass(frozen=True)
class NoiseSpec:
    """What determines a set's noise (besides the amplitude and the per-DOF scale).

    `resample_hz` and `interpolate` apply to `white`; the `sine_*` band parameters to `sinusoidal`.
    """
    type: str
    dofs: tuple[str, ...] = ARM_NOISE_DOFS
    seed: int = 0
    resample_hz: float = 30.0
    interpolate: bool = False
    sine_freq_min_hz: float = 0.5
    sine_freq_max_hz: float = 3.0
    sine_key_hz: float = 1.0

    def __post_init__(self) -> None:
        if self.type not in NOISE_TYPES:
            raise NoiseError(
                f"type: unknown noise type {self.type!r}; known: {', '.join(NOISE_TYPES)}"
            )
        try:
            object.__setattr__(self, "dofs", check_dofs(self.dofs))
        except ScalingError as exc:
            raise NoiseError(str(exc)) from None
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)):
            raise NoiseError(f"seed: expected an integer, got {self.seed!r}")
        if self.seed < 0:
            raise NoiseError(f"seed: must be >= 0, got {self.seed}")
        object.__setattr__(self, "seed", int(self.seed))
        for name in ("resample_hz", "sine_freq_min_hz", "sine_freq_max_hz", "sine_key_hz"):
            object.__setattr__(self, name, _finite_positive(getattr(self, name), name))
        if self.sine_freq_min_hz > self.sine_freq_max_hz:
            raise NoiseError(
                f"sine_freq_min_hz ({self.sine_freq_min_hz}) must not exceed sine_freq_max_hz "
                f"({self.sine_freq_max_hz})"
            )
        if not isinstance(self.interpolate, (bool, np.bool_)):
            raise NoiseError(f"interpolate: expected true or false, got {self.interpolate!r}")
        object.__setattr__(self, "interpolate", bool(self.interpolate))

    def parameters(self) -> dict[str, object]:
        """The type's own settings, as the manifest's `noise.parameters`."""
        common: dict[str, object] = {
            "unit": "fraction of the DOF's peak-to-peak amplitude",
            "seeding": "numpy SeedSequence(seed, spawn_key=sha256(dof name)), PCG64, one per DOF",
        }
        if self.type == "white":
            return {
                **common,
                "distribution": "uniform[-A/2, A/2]",
                "interpolate": self.interpolate,
                "between_draws": "linear" if self.interpolate else "hold",
            }
        if self.type == "sinusoidal":
            return {
                **common,
                "amplitude_range": "a(t) in [0, A/2]",
                "frequency_hz_range": [self.sine_freq_min_hz, self.sine_freq_max_hz],
                "key_hz": self.sine_key_hz,
                "key_interpolation": "cosine",
                "initial_phase": "uniform[0, 2 pi)",
            }
        if self.type == "data_driven":
            return {
                "unit": "the reference DOF's mean per-cycle peak-to-peak deviation; every other "
                "DOF at the data's own size relative to it (each scale 1)",
                "seeding": "numpy SeedSequence(seed, spawn_key=(0xDD,)), PCG64, one stream of "
                "per-cycle score vectors shared by every DOF",
                "model": "functional PCA of the clips' per-cycle deviations from their mean cycle, "
                "jointly over the DOFs, on a periodic Fourier basis",
                "scores": "standard normal truncated to +-3, one vector per gait cycle",
                "between_cycles": "cos / sin cross-fade of consecutive cycles' curves over a "
                "raised-cosine ramp (continuous, constant variance)",
            }
        return {
            **common,
            "knots": "nominal maximum and minimum of each DOF in every gait cycle (cycle_u)",
            "knot_distribution": "uniform[-A/2, A/2]",
            "between_knots": "raised cosine" if self.type == "in_phase_sine" else "linear",
        }

    def to_manifest(
        self, knot_phases: Mapping[str, tuple[float, float]] | None = None
    ) -> dict[str, object]:
        """The manifest's `noise` section without `injection` (the precompute adds it). For the
        in-phase types, pass the knot phases used so the manifest records where the knots sat."""
        parameters = self.parameters()
        if knot_phases is not None and self.type in IN_PHASE_TYPES:
            parameters["knot_phases"] = {
                d: {"max": float(knot_phases[d][0]), "min": float(knot_phases[d][1])}
                for d in self.dofs
                if d in knot_phases
            }
        return {
            "type": self.type,
            "dofs": list(self.dofs),
            "resample_hz": self.resample_hz if self.type == "white" else None,
            "seed": self.seed,
            "parameters": parameters,
        }


def dof_seed_sequence(seed: int, dof: str) -> np.random.SeedSequence:
    """The seed sequence of one DOF: the set's seed, keyed by the DOF's name (not its position, so
    adding or reordering DOFs leaves each DOF's noise as it was)."""
    digest = hashlib.sha256(dof.encode()).digest()
    key = tuple(int.from_bytes(digest[i : i + 4], "little") for i in range(0, 16, 4))
    return np.random.SeedSequence(entropy=seed, spawn_key=key)


class _Draws:
    """An in-order stream of iid draws, extended on demand: the first n values never depend on how
    many were asked for before."""

    def __init__(self, rng: np.random.Generator, low: float, high: float, initial: int) -> None:
        self._rng = rng
        self._low = low
        self._high = high
        self.values = rng.uniform(low, high, size=max(initial, 2))

    def ensure(self, n: int) -> np.ndarray:
        if n > self.values.size:
            extra = max(n - self.values.size, self.values.size)
            more = self._rng.uniform(self._low, self._high, size=extra)
            self.values = np.concatenate([self.values, more])
        return self.values


def _raised_cosine(s: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 - np.cos(np.pi * s))


class UnitSignal:
    """One DOF's unit noise, values in [-0.5, 0.5]. Call it with time (s) when `domain` is
    "time_s" (white, sinusoidal), with the cycle coordinate u when it is "cycle_u" (in-phase);
    x must be >= 0."""

    def __init__(
        self,
        dof: str,
        domain: Domain,
        evaluate: Callable[[np.ndarray], np.ndarray],
        scalar: Callable[[float], float],
        knots: Callable[[float], tuple[np.ndarray, np.ndarray]],
        continuous: bool,
    ) -> None:
        self.dof = dof
        self.domain: Domain = domain
        self.continuous = continuous
        self._evaluate = evaluate
        self._scalar = scalar
        self._knots = knots

    def __call__(self, x: np.ndarray | float) -> np.ndarray | float:
        if isinstance(x, float | int) and not isinstance(x, bool):
            # The simulation asks for one value per DOF per control step: skip numpy's overhead.
            value = float(x)
            if not math.isfinite(value) or value < 0:
                self._evaluate_checked(np.asarray(value))
            return self._scalar(value)
        return self._evaluate_checked(np.asarray(x, dtype=float))

    def _evaluate_checked(self, arr: np.ndarray) -> np.ndarray | float:
        if not np.all(np.isfinite(arr)):
            raise NoiseError(f"{self.domain}: contains NaN or infinite values")
        if arr.size and arr.min() < 0:
            raise NoiseError(
                f"{self.domain}: noise is defined for {self.domain} >= 0, got {arr.min()!r} "
                "(during a warm-up the caller adds no noise)"
            )
        out = self._evaluate(arr.reshape(-1)).reshape(arr.shape)
        return float(out) if out.ndim == 0 else out

    def knots(self, x_max: float) -> tuple[np.ndarray, np.ndarray]:
        """The random draws that define the signal up to `x_max`: positions (in `domain`) and unit
        values. White: the draws at k / resample_hz; sinusoidal: the amplitude keys a_k at
        k / sine_key_hz; in-phase: the knots at the nominal extrema."""
        return self._knots(_finite_positive(x_max, "x_max"))


def _white(spec: NoiseSpec, dof: str, duration_s: float) -> UnitSignal:
    rate = spec.resample_hz
    draws = _Draws(
        np.random.Generator(np.random.PCG64(dof_seed_sequence(spec.seed, dof))),
        -0.5,
        0.5,
        initial=int(math.ceil(duration_s * rate)) + 2,
    )

    def evaluate(t: np.ndarray) -> np.ndarray:
        pos = t * rate
        # A frame at exactly k / rate must see draw k even when t * rate rounds to just below k
        # (30 fps video and 30 Hz noise would otherwise skip some draws).
        k = np.floor(pos + _BOUNDARY_SLACK).astype(np.int64)
        values = draws.ensure(int(k.max(initial=0)) + 2)
        if not spec.interpolate:
            return values[k]
        frac = np.clip(pos - k, 0.0, 1.0)
        return values[k] + (values[k + 1] - values[k]) * frac

    def scalar(t: float) -> float:
        pos = t * rate
        k = math.floor(pos + _BOUNDARY_SLACK)
        values = draws.ensure(k + 2)
        if not spec.interpolate:
            return float(values[k])
        frac = min(max(pos - k, 0.0), 1.0)
        return float(values[k] + (values[k + 1] - values[k]) * frac)

    def knots(x_max: float) -> tuple[np.ndarray, np.ndarray]:
        n = int(math.floor(x_max * rate)) + 1
        return np.arange(n) / rate, draws.ensure(n)[:n].copy()

    return UnitSignal(dof, "time_s", evaluate, scalar, knots, continuous=spec.interpolate)


def _sinusoidal(spec: NoiseSpec, dof: str, duration_s: float) -> UnitSignal:
    amp_ss, freq_ss, phase_ss = dof_seed_sequence(spec.seed, dof).spawn(3)
    key_hz = spec.sine_key_hz
    n0 = int(math.ceil(duration_s * key_hz)) + 2
    amp = _Draws(np.random.Generator(np.random.PCG64(amp_ss)), 0.0, 0.5, n0)
    freq = _Draws(
        np.random.Generator(np.random.PCG64(freq_ss)),
        spec.sine_freq_min_hz,
        spec.sine_freq_max_hz,
        n0,
    )
    phase0 = float(np.random.Generator(np.random.PCG64(phase_ss)).uniform(0.0, 2.0 * np.pi))

    cache: dict[str, np.ndarray] = {"cycles_at_key": np.zeros(0)}

    def keys(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """At least n amplitude and frequency keys, and the cycles completed at each key: the
        trapezoid of a cosine-interpolated segment is its exact integral."""
        a_keys, f_keys = amp.ensure(n), freq.ensure(n)
        if cache["cycles_at_key"].size < n:
            m = f_keys.size
            segment_cycles = 0.5 * (f_keys[: m - 1] + f_keys[1:m]) / key_hz
            cache["cycles_at_key"] = np.concatenate([[0.0], np.cumsum(segment_cycles)])
        return a_keys, f_keys, cache["cycles_at_key"]

    # Within a segment, int_0^s f = (f_k s + (f_k+1 - f_k) (s - sin(pi s) / pi) / 2) / key_hz.
    def evaluate(t: np.ndarray) -> np.ndarray:
        pos = t * key_hz
        k = np.floor(pos).astype(np.int64)
        a_keys, f_keys, cycles_at_key = keys(int(k.max(initial=0)) + 2)
        s = pos - k
        a = a_keys[k] + (a_keys[k + 1] - a_keys[k]) * _raised_cosine(s)
        f_k, f_next = f_keys[k], f_keys[k + 1]
        within = (f_k * s + (f_next - f_k) * 0.5 * (s - np.sin(np.pi * s) / np.pi)) / key_hz
        return a * np.sin(phase0 + 2.0 * np.pi * (cycles_at_key[k] + within))

    def scalar(t: float) -> float:
        pos = t * key_hz
        k = math.floor(pos)
        a_keys, f_keys, cycles_at_key = keys(k + 2)
        s = pos - k
        a = a_keys[k] + (a_keys[k + 1] - a_keys[k]) * 0.5 * (1.0 - math.cos(math.pi * s))
        f_k, f_next = f_keys[k], f_keys[k + 1]
        within = (f_k * s + (f_next - f_k) * 0.5 * (s - math.sin(math.pi * s) / math.pi)) / key_hz
        return float(a * math.sin(phase0 + 2.0 * math.pi * (cycles_at_key[k] + within)))

    def knots(x_max: float) -> tuple[np.ndarray, np.ndarray]:
        n = int(math.floor(x_max * key_hz)) + 1
        return np.arange(n) / key_hz, amp.ensure(n)[:n].copy()

    return UnitSignal(dof, "time_s", evaluate, scalar, knots, continuous=True)


def _in_phase(
    spec: NoiseSpec, dof: str, phases: tuple[float, float], duration_s: float
) -> UnitSignal:
    p_lo, p_hi = sorted(float(p) for p in phases)
    draws = _Draws(
        np.random.Generator(np.random.PCG64(dof_seed_sequence(spec.seed, dof))),
        -0.5,
        0.5,
        # A gait cycle lasts well over 0.2 s; beyond that the stream extends itself.
        initial=2 * int(math.ceil(duration_s * 5.0)) + 4,
    )
    sine = spec.type == "in_phase_sine"
    shape = _raised_cosine if sine else (lambda s: s)

    def position(i: np.ndarray) -> np.ndarray:
        # Knot i sits in cycle i // 2 - 1 (knots 0 and 1 precede u = 0, so every u >= 0 lies between
        # two knots) at the lower or the higher phase.
        return (i // 2 - 1) + np.where(i % 2 == 0, p_lo, p_hi)

    def evaluate(u: np.ndarray) -> np.ndarray:
        c = np.floor(u).astype(np.int64)
        frac = u - c
        i = np.where(frac < p_lo, 2 * c + 1, np.where(frac < p_hi, 2 * c + 2, 2 * c + 3))
        values = draws.ensure(int(i.max(initial=0)) + 2)
        start, end = position(i), position(i + 1)
        s = (u - start) / (end - start)
        return values[i] + (values[i + 1] - values[i]) * shape(s)

    def scalar(u: float) -> float:
        c = math.floor(u)
        frac = u - c
        i = 2 * c + 1 if frac < p_lo else (2 * c + 2 if frac < p_hi else 2 * c + 3)
        values = draws.ensure(i + 2)
        start = (i // 2 - 1) + (p_lo if i % 2 == 0 else p_hi)
        end = ((i + 1) // 2 - 1) + (p_lo if (i + 1) % 2 == 0 else p_hi)
        s = (u - start) / (end - start)
        w = 0.5 * (1.0 - math.cos(math.pi * s)) if sine else s
        return float(values[i] + (values[i + 1] - values[i]) * w)

    def knots(x_max: float) -> tuple[np.ndarray, np.ndarray]:
        n = int(2 * (math.floor(x_max) + 2) + 2)
        i = np.arange(n)
        pos = position(i)
        keep = (pos >= 0) & (pos <= x_max)
        return pos[keep], draws.ensure(n)[:n][keep].copy()

    return UnitSignal(dof, "cycle_u", evaluate, scalar, knots, continuous=True)


def _check_phases(dof: str, phases: object) -> tuple[float, float]:
    try:
        lo, hi = (float(p) for p in phases)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise NoiseError(
            f"knot_phases[{dof!r}]: expected (phase of maximum, phase of minimum), got {phases!r}"
        ) from None
    for p in (lo, hi):
        if not (math.isfinite(p) and 0.0 <= p < 1.0):
            raise NoiseError(f"knot_phases[{dof!r}]: phases must lie in [0, 1), got {phases!r}")
    if lo == hi:
        raise NoiseError(f"knot_phases[{dof!r}]: maximum and minimum at the same phase {lo}")
    return lo, hi


def _data_driven(spec: NoiseSpec, model: DeviationModel) -> dict[str, UnitSignal]:
    missing = [d for d in spec.dofs if d not in model.dofs]
    if missing:
        raise NoiseError(f"dofs: the data-driven model has no {', '.join(missing)}")
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(spec.seed,
                                                                      spawn_key=(0xDD,))))
    joint = DataDrivenSignals(model, rng)
    last: list[object] = [None, None]  # the last scalar u and its row: one row serves every DOF

    def row(u: float) -> np.ndarray:
        if last[0] != u:
            last[0], last[1] = u, joint.values(np.array([u]))[0]
        return last[1]  # type: ignore[return-value]

    signals = {}
    for dof in spec.dofs:
        j = model.dofs.index(dof)

        def evaluate(u: np.ndarray, j: int = j) -> np.ndarray:
            return joint.values(u)[:, j]

        def scalar(u: float, j: int = j) -> float:
            return float(row(u)[j])

        def knots(x_max: float, j: int = j) -> tuple[np.ndarray, np.ndarray]:
            at = np.arange(int(math.floor(x_max)) + 1, dtype=float)
            return at, joint.values(at)[:, j]

        signals[dof] = UnitSignal(dof, "cycle_u", evaluate, scalar, knots, continuous=True)
    return signals


def unit_signals(
    spec: NoiseSpec,
    *,
    duration_s: float,
    knot_phases: Mapping[str, tuple[float, float]] | None = None,
    data_model: DeviationModel | None = None,
) -> dict[str, UnitSignal]:
    """One unit signal per DOF of `spec`, in its order. `duration_s` sizes the first batch of draws
    only (signals extend themselves). In-phase types need `knot_phases[dof]` =
    `knot_phases_from_nominal(...)` of the DOF's unperturbed trajectory; `data_driven` needs its
    fitted model (`simulation.mocap.variability.deviation_model`). A data-driven unit signal is
    in units of the reference DOF's mean per-cycle peak-to-peak (not within [-0.5, 0.5]; its
    bound is DeviationModel.bound())."""
    if not isinstance(spec, NoiseSpec):
        raise NoiseError(f"spec: expected a NoiseSpec, got {type(spec).__name__}")
    duration = _finite_positive(duration_s, "duration_s")
    if spec.type == "data_driven":
        if data_model is None:
            raise NoiseError("data_model: data_driven noise needs the model of the clips' "
                             "variability (simulation.mocap.variability.deviation_model)")
        return _data_driven(spec, data_model)
    signals: dict[str, UnitSignal] = {}
    for dof in spec.dofs:
        if spec.type == "white":
            signals[dof] = _white(spec, dof, duration)
        elif spec.type == "sinusoidal":
            signals[dof] = _sinusoidal(spec, dof, duration)
        else:
            if knot_phases is None or dof not in knot_phases:
                raise NoiseError(
                    f"knot_phases: {spec.type} needs the nominal extrema phases of {dof!r} "
                    "(knot_phases_from_nominal)"
                )
            signals[dof] = _in_phase(spec, dof, _check_phases(dof, knot_phases[dof]), duration)
    return signals


def _circular_mean_phase(phases: np.ndarray) -> float:
    angle = np.angle(np.mean(np.exp(2j * np.pi * phases)))
    return float((angle / (2.0 * np.pi)) % 1.0)


def knot_phases_from_nominal(cycle_u: np.ndarray, nominal_rad: np.ndarray) -> tuple[float, float]:
    """Gait phases (in [0, 1)) of one DOF's maximum and minimum in its unperturbed trajectory: the
    sample of the extremum in every full cycle, averaged over cycles as angles on the phase circle
    (so a maximum near phase 0 in some cycles and near 1 in others averages correctly)."""
    values = np.asarray(nominal_rad, dtype=float)
    u = np.asarray(cycle_u, dtype=float)
    if values.shape != u.shape:
        raise NoiseError(f"nominal_rad: shape {values.shape} does not match cycle_u's {u.shape}")
    if not np.all(np.isfinite(values)):
        raise NoiseError("nominal_rad: contains NaN or infinite values")
    try:
        cycles = full_cycles(u)
    except ScalingError as exc:
        raise NoiseError(str(exc)) from None
    at_max, at_min = [], []
    for idx in cycles:
        segment = values[idx]
        if np.ptp(segment) == 0:
            raise NoiseError("nominal_rad: constant over a cycle, so it has no extrema to follow")
        at_max.append(u[idx[np.argmax(segment)]] % 1.0)
        at_min.append(u[idx[np.argmin(segment)]] % 1.0)
    phase_max = _circular_mean_phase(np.array(at_max))
    phase_min = _circular_mean_phase(np.array(at_min))
    if phase_max == phase_min:
        raise NoiseError("nominal_rad: its maximum and minimum fall at the same mean phase")
    return phase_max, phase_min


def noise_rad(
    signals: Mapping[str, UnitSignal],
    *,
    times_s: np.ndarray,
    cycle_u: np.ndarray | None,
    amplitude_rad_p2p: float,
    scale: Mapping[str, float],
    dofs: Sequence[str] | None = None,
) -> np.ndarray:
    """The perturbation (rad), shape (T, len(dofs)): amplitude_rad_p2p * scale[dof] * signal(x), x
    being `times_s` or `cycle_u` by each signal's domain."""
    amplitude = check_amplitude_rad(amplitude_rad_p2p, "amplitude_rad_p2p")
    names = tuple(signals) if dofs is None else tuple(dofs)
    out = np.zeros((np.shape(times_s)[0], len(names)))
    for j, dof in enumerate(names):
        if dof not in signals:
            raise NoiseError(f"dofs: no signal for {dof!r}")
        if dof not in scale:
            raise NoiseError(f"scale: no scale for {dof!r}")
        factor = float(scale[dof])
        if not (math.isfinite(factor) and factor >= 0):
            raise NoiseError(f"scale[{dof!r}]: must be finite and >= 0, got {scale[dof]!r}")
        signal = signals[dof]
        if signal.domain == "cycle_u":
            if cycle_u is None:
                raise NoiseError(f"cycle_u: needed by the in-phase signal of {dof!r}")
            x = np.asarray(cycle_u, dtype=float)
        else:
            x = np.asarray(times_s, dtype=float)
        out[:, j] = amplitude * factor * np.asarray(signal(x))
    return out
