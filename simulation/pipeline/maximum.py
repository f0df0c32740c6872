"""A set's maximum (the amplitude of its top level) and its manifest's stability section: the
measured limit stepped down for the set's own seed (`--limit auto`), a clip's kinematic maximum,
the paper's ratio, or a given value."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from simulation.core.amplitude import pct_of_nominal
from simulation.core.limits import LimitEntry, LimitsError, read_limits
from simulation.core.paths import LIMITS_TOML
from simulation.core.request import PrecomputeError, Progress, SetRequest
from simulation.core.vocabulary import PAPER_LIMIT_RAD, PAPER_NOMINAL_RAD
from simulation.limits.set_maximum import set_maximum_for
from simulation.limits.trials import reference_gain_nm_per_rad
from simulation.mocap.kinematic_limit import HAND_RADIUS_M, TORSO_RADIUS_M, kinematic_limit
from simulation.noise.injection import NoisePerturbation, NoiseSetup
from simulation.pipeline.sources import Source, simulate_runner

DEFAULT_CLIP_MAXIMUM_PCT = 100.0 * PAPER_LIMIT_RAD / PAPER_NOMINAL_RAD


def read_limit(runner: str, noise: str, injection: str, path: Path | None = None
               ) -> LimitEntry:
    """The measured stability limit of a runner, noise type and injection from limits.toml
    (schema in `simulation.core.limits`); PrecomputeError saying what to run when it is absent."""
    path = LIMITS_TOML if path is None else path
    if not path.is_file():
        raise PrecomputeError(
            f"limit: 'auto' needs {path}, written by the stability search (`stridelab stability`, "
            "`make validate`); it does not exist yet: run it or give --limit RAD")
    try:
        entry = read_limits(path).entry(runner, noise, injection)
    except LimitsError as exc:
        raise PrecomputeError(f"limit: {exc}") from None
    if entry is None:
        raise PrecomputeError(
            f"limit: {path} has no [{runner}.{noise}.{injection}] entry; run `stridelab "
            f"stability --runner {runner} --noise {noise} --injection {injection}` or give "
            "--limit RAD")
    return entry


def maximum_inputs(request: SetRequest) -> dict[str, Any]:
    """What determines the maximum: the given value, or for `auto` the measured limits entry
    (the maximum follows from it and the set's seed and levels, which are inputs too)."""
    if request.limit == "auto":
        entry = read_limit(str(request.runner), request.noise, str(request.injection))
        return {"auto": entry.to_toml()}
    if request.limit == "kinematic":
        # The maximum follows from the clip, the noise draws and the criterion's code (all
        # inputs of the id already); the rule is named so it is never mistaken for another.

        return {"rule": "kinematic", "criteria": ["joint range", "hand in torso"],
                "torso_radius_m": TORSO_RADIUS_M, "hand_radius_m": HAND_RADIUS_M}
    if request.limit in (None, "paper-ratio"):
        return {"pct_of_reference_p2p": DEFAULT_CLIP_MAXIMUM_PCT}
    return {"rad_p2p": float(request.limit)}


def kinematic_maximum(source: Source, noise: NoiseSetup) -> dict[str, Any]:
    """The clip's maximum by the kinematic criterion (`simulation.mocap.kinematic_limit`) on the
    set's own noise draws: rad_p2p, criterion, where and how."""
    if source.skeleton is None or source.skeleton_motion is None:
        raise PrecomputeError(
            "limit: 'kinematic' needs a clip's skeleton; this source has none, give "
            "--limit RAD or paper-ratio")
    found = kinematic_limit(source.skeleton, source.skeleton_motion, noise.signals(), noise.scale)
    if not found["rad_p2p"] > 0:
        raise PrecomputeError(
            f"limit: the kinematic criterion allows no noise on this clip ({found['criterion']}, "
            f"{found['where']}); give --limit RAD")
    return found


def find_maximum(request: SetRequest, table: Any, progress: Progress | None,
                 kinematic: Callable[[], dict[str, Any]] | None = None,
                 survives: Callable[[float], bool] | None = None,
                 ) -> tuple[dict[str, Any], dict[str, Any] | None, float, float]:
    """The set's maximum (rad p2p on the reference DOF; rad-equivalent for torque), its stability
    section, the seconds the limit search took, and the perturbation's units per rad (the
    reference servo's gain k in N m / rad for torque injection, else 1). `kinematic` finds a
    clip's maximum by the kinematic criterion (`kinematic_maximum`), for `--limit kinematic`;
    `survives(amplitude)` runs one of the set's own levels (`set_run_survives`), for `auto`."""
    ref_p2p = float(table.reference_p2p_rad)
    units_per_rad = 1.0
    if request.injection == "torque":

        units_per_rad = reference_gain_nm_per_rad(table.reference_dof)
    if request.limit == "kinematic":
        if kinematic is None:
            raise PrecomputeError("limit: 'kinematic' needs the clip (its skeleton and motion)")
        start = time.perf_counter()
        if progress:
            progress("limit search", 0, 1)
        found = kinematic()
        if progress:
            progress("limit search", 1, 1)
        rad = float(found["rad_p2p"])
        detail = str(found["how"]).removeprefix("kinematic: ")
        how = (f"rule kinematic (--limit kinematic): {detail}; on the clip's own skeleton, the "
               f"set's noise draws and duration")
        maximum = {"rad_p2p": rad, "pct_p2p": float(pct_of_nominal(rad, ref_p2p)), "how": how}
        return maximum, None, time.perf_counter() - start, units_per_rad
    if request.limit != "auto":
        if request.limit in (None, "paper-ratio"):
            rad = DEFAULT_CLIP_MAXIMUM_PCT / 100.0 * ref_p2p
            how = (f"rule paper-ratio (--limit paper-ratio): {DEFAULT_CLIP_MAXIMUM_PCT:.1f} % of "
                   f"the reference DOF's nominal range, the paper's male stability limit as a "
                   f"share of its range ({PAPER_LIMIT_RAD} of {PAPER_NOMINAL_RAD} rad p2p), so "
                   f"the levels are spaced as the paper's were")
            if request.runner is not None:
                how += _against_measured_limit(request, rad)
        else:
            rad, how = float(request.limit), "given (--limit RAD)"
        stability = None
        if request.runner is not None:
            stability = {"method": "not searched: the maximum was given (--limit)",
                         "seeds": [request.seed]}
        maximum = {"rad_p2p": rad, "pct_p2p": float(pct_of_nominal(rad, ref_p2p)), "how": how}
        return maximum, stability, 0.0, units_per_rad

    runner, noise, injection = str(request.runner), request.noise, str(request.injection)
    entry = read_limit(runner, noise, injection)
    start = time.perf_counter()
    if progress:
        progress("limit search", 0, 1)
    # The limit holds for the search's seeds together; this set's own seed may still fall at
    # some level, and set_maximum steps the maximum down until every level survives.
    found = set_maximum_for(runner, noise, injection, request.seed, n_levels=request.levels,
                            path=LIMITS_TOML, level_survives=survives)
    if progress:
        progress("limit search", 1, 1)
    rad = float(found.value) / float(found.gain_nm_per_rad)
    stability: dict[str, Any] = {
        "limit_rad_p2p": entry.limit_rad,
        "limit_pct_p2p": entry.limit_pct_p2p,
        "limit_above_grid": entry.limit_above_grid,
        "horizon_s": entry.horizon_s,
        "seeds": list(entry.seeds),
        "criterion": entry.criterion,
        "method": entry.method,
        # Torque entries count in N m; the manifest keeps the rad-equivalent (tau / k), the
        # unit of the set's maximum and levels.
        "curve_amplitudes_rad": entry.curve_amplitudes_rad,
        "curve_survivors": list(entry.curve_survivors),
        "criterion_fraction": entry.criterion_fraction,
        "curve_fit": list(entry.curve_fit),
        "limit_ci95_rad_p2p": [v / entry.gain for v in entry.limit_ci95],
        "limit_status": entry.status,
    }
    if entry.kinematic_bound_rad is not None:
        stability["kinematic_bound_rad_p2p"] = entry.kinematic_bound_rad
    how = f"rule auto (--limit auto): {found.how}"
    if len(entry.limit_ci95) == 2:
        lo, hi = (v / entry.gain for v in entry.limit_ci95)
        how += f"; the measured limit's 95% CI is {lo:.3f} to {hi:.3f} rad"
    maximum = {"rad_p2p": rad, "pct_p2p": float(pct_of_nominal(rad, ref_p2p)), "how": how}
    return maximum, stability, time.perf_counter() - start, float(found.gain_nm_per_rad)


def _against_measured_limit(request: SetRequest, rad: float) -> str:
    """How a runner's paper-ratio maximum stands against its measured stability limit (the set
    keeps the paper's spacing either way; its levels' `fell` flags say what happened)."""
    from simulation.core.limits import LimitsError, read_limits

    try:
        entry = read_limits(LIMITS_TOML).entry(str(request.runner), request.noise,
                                               str(request.injection))  # fmt: skip
    except LimitsError:
        entry = None
    if entry is None:
        return "; no measured stability limit to compare it with"
    ci = entry.limit_ci95
    ci_text = (f", 95% CI {ci[0] / entry.gain:.3f} to {ci[1] / entry.gain:.3f}"
               if len(ci) == 2 else "")  # fmt: skip
    side = "below" if rad <= entry.limit_rad else "ABOVE"
    return (f"; {side} the measured stability limit ({entry.limit_rad:.3f} rad{ci_text}, "
            f"{entry.status})")


def set_run_survives(request: SetRequest, source: Source, noise: NoiseSetup
                     ) -> Callable[[float], bool]:
    """Whether one of the set's own levels stands: the set's runner, seed, duration and noise
    setup at `amplitude` (the limits entry's units: rad, or N m for torque), exactly the run its
    level task will simulate."""
    def survives(amplitude: float) -> bool:
        perturbation = NoisePerturbation(noise, str(request.injection), amplitude)
        trajectory = simulate_runner(str(source.runner), request, source.sim_seed, perturbation)
        return not trajectory.fell

    return survives
