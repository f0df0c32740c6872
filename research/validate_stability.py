"""`make validate` (stability): every stability limit and kinematic bound (both runners, every
noise type, both injections) into simulation/results/limits.toml; the 100-s run at the paper's
preferred level; the sensor/torque comparison; the simulated runners' scale tables; and
docs/stability.md with the survival curves under docs/figures/.

    python -m research.validate_stability [--only male:in_phase_sine:sensor ...] [--reuse]
        [--workers N] [--seeds 20] [--skip-checks] [--docs-only]

`--reuse` keeps entries already in limits.toml that were measured with the current params file;
`--docs-only` rewrites the docs from limits.toml without simulating. A runner that cannot run (it
falls without noise in every seed) is reported as such in the docs, not silently left out.

Over 500 lines: one validation run and the document it writes, whose tables, method text and
figures belong together.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from research.injection_compare import compare_injections, physics_rate_hz
from simulation.core.limits import DEFAULT_RESAMPLE_HZ, SCHEMA, lookup, read_raw
from simulation.core.paths import LIMITS_TOML
from simulation.core.vocabulary import (
    NOISE_TYPES,
    PAPER_LIMIT_RAD,
    PAPER_NOMINAL_RAD,
    PAPER_PREFERRED_PCT,
    PAPER_TABLE_1,
    RUNNERS,
)
from simulation.core.vocabulary import RUNNER_INJECTIONS as INJECTIONS
from simulation.limits.record import measure_and_record
from simulation.limits.search import StabilityError
from simulation.limits.trials import (
    StabilityConfig,
    Trial,
    prepare_seeds,
    run_trial,
    search_executor,
)
from simulation.noise.injection import simulation_rng
from simulation.noise.scaling import scale_table
from simulation.runner.simulate import SimulationError, load_params, simulate

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs" / "stability.md"
FIGURES = REPO / "docs" / "figures"
# The paper's type first, the synthetic types, then the one learned from the clips.
NOISES = ("in_phase_sine", "in_phase_triangle", "white", "sinusoidal", "data_driven")
assert set(NOISES) == set(NOISE_TYPES), "a noise type without its limits row"
CHECKS_KEY = "checks"  # limits.toml: [checks.<runner>] holds the 100-s check and the comparison
LONG_RUN_S = 100.0
LONG_RUN_SEEDS = 10
GOAL_PCT = 30.0

METHOD = """\
## Method

- **Survival**: a seed survives an amplitude when the runner does not fall (pelvis below half
  its standing height, torso tilt over 60 degrees, or a body other than a foot on the
  ground) within 10 s after the 5-s warm-up. A seed is what it is for a stimulus set with
  that seed: the same initial state, unperturbed run, scale table, in-phase knots and noise
  draws.
- **Survival curve**: 13 amplitudes from 0 to twice the reference DOF's nominal peak-to-peak
  range (the reference is the DOF type with scale 1.0, the mean of its sides over each seed's
  unperturbed run), and 8 more inside the two grid cells around the first amplitude where
  fewer than 90% of the seeds survive; 20 seeds (0 to 19) at every amplitude, the same seeds
  throughout (common random numbers: a seed's noise is one draw, only scaled). The tuner's
  episodes use other seeds (even numbers drawn from its own seed sequence).
- **Fit and limit**: the survival fraction made monotone non-increasing in amplitude by
  isotonic regression (pool adjacent violators, weighted by seeds), so a seed that falls at
  one amplitude and survives a larger one is averaged, not read as a limit; the limit is the
  amplitude where the fit, linear between amplitudes, crosses 90%. **95% CI**: the 2.5th and
  97.5th percentiles of the limit over 2000 bootstrap resamples of the 20 seeds (each seed
  with all its amplitudes). "above grid": the fit never drops below 90% (the limit is a lower
  bound); "below grid": it falls without noise. Entries with status "bracketed" were measured
  by grid and bisection over 10 seeds (limits schema 1) and carry no CI.
- **Sensor** injection (Eq. 5): rad peak-to-peak on the reference DOF, the other arm DOFs
  (shoulder x, y, z and elbow, both sides) scaled by the runner's scale table. **Torque**
  (Eq. 4): N m peak-to-peak on the reference DOF, scaled the same way, with the grid
  multiplied by the reference servo's gain k; the % column divides by k. `data_driven`
  noise's amplitude is the same measure (the mean per-cycle peak-to-peak of the deviation on
  the reference DOF), but its other DOFs follow the clips' own relative sizes, not the scale
  table (docs/noise.md).
- **Kinematic bound**: the amplitude at which the desired arm posture (the servo targets
  plus the noise's shift of them, at 30 fps over the same seeds' unperturbed runs) puts a
  hand inside the torso or a noise DOF outside its joint range: a deterministic answer, found
  on the grid and by bisection to 0.01 rad.
  A set's maximum is the smaller of the two, stepped down by 0.01 rad until every level of
  its own seed survives, checked on the set's own runs: its duration, its noise setup, its seed
  (`simulation/limits/set_maximum.py`, `simulation/pipeline/maximum.py`).

"""

COMPARE_TEXT = """\
Matched by the RMS of the arm DOF angles about the same seed's unperturbed arm swing at the same
gait phase (the nominal's own stride-to-stride RMS in brackets): sensor noise
at 17% of the nominal range (in_phase_sine); torque noise white, redrawn every physics step, in
N m scaled by the scale table, its amplitude bisected until its RMS deviation is within 3% of
the sensor one. Jerk: mean squared third difference of the arm DOF angles (rad^2/s^6).
"""


def _say(msg: str) -> None:
    print(msg, flush=True)


def _current_sha(runner: str) -> str | None:
    try:
        return load_params(runner).sha256
    except SimulationError:
        return None


Combo = tuple[str, str, str]


def measure_all(
    combos: Sequence[Combo],
    *,
    seeds: int,
    workers: int | None,
    reuse: bool,
    path: Path,
    rates: dict[Combo, float] | None = None,
) -> dict[Combo, str]:
    """Measure each (runner, noise, injection), at `rates[combo]` Hz where given (white noise's
    redraw rate), else 30 Hz; returns the failures' reasons."""
    failures: dict[Combo, str] = {}
    for combo in combos:
        runner, noise, injection = combo
        rate = (rates or {}).get(combo, DEFAULT_RESAMPLE_HZ)
        if reuse:
            old = lookup(read_raw(path), runner, noise, injection, rate)
            if old and old.get("params_sha256") == _current_sha(runner):
                _say(f"-- {runner} {noise} {injection} {rate:g} Hz: reused from {path.name}")
                continue
        _say(f"-- {runner} {noise} {injection} {rate:g} Hz")
        config = StabilityConfig(
            runner=runner,
            noise=noise,
            injection=injection,
            seeds=tuple(range(seeds)),
            resample_hz=rate,
        )
        try:
            m = measure_and_record(config, workers=workers, path=path, progress=_say)
        except (StabilityError, ValueError) as exc:
            failures[(runner, noise, injection)] = str(exc)
            _say(f"   not measured: {exc}")
            continue
        _say(
            f"   limit {m.result.search.limit:.4f} {m.result.units} ({m.result.limit_pct:.1f}%), "
            f"{m.result.search.status}; bound {m.bound.search.limit:.4f}; "
            f"{m.result.wall_s:.0f} s wall"
        )
    return failures


# ---- checks beside the limits ---------------------------------------------------------------


def long_run_check(runner: str, *, seeds: int, workers: int | None) -> dict[str, Any]:
    """The paper's preferred level (17% of the nominal range, in_phase_sine, sensor) for 100 s."""
    config = StabilityConfig(
        runner=runner, noise="in_phase_sine", seeds=tuple(range(seeds)), horizon_s=LONG_RUN_S
    )
    start = time.perf_counter()
    setups = prepare_seeds(config, workers=workers)
    standing = [s for s in setups if not s.nominal_fell]
    if not standing:
        raise StabilityError("every seed falls within 100 s without noise")
    ref = float(np.mean([s.reference_p2p_rad for s in standing]))
    amp = PAPER_PREFERRED_PCT / 100.0 * ref
    with search_executor(workers=workers) as executor:
        out = executor.map(run_trial, [Trial(config, s, amp) for s in setups])
    return {
        "long_run_s": LONG_RUN_S,
        "long_run_amplitude_rad_p2p": amp,
        "long_run_pct_p2p": PAPER_PREFERRED_PCT,
        "long_run_seeds": list(config.seeds),
        "long_run_survived": int(sum(ok for ok, _ in out)),
        "long_run_nominal_fell_seeds": [s.seed for s in setups if s.nominal_fell],
        "long_run_wall_s": time.perf_counter() - start,
    }


def scaling_check(runner: str) -> dict[str, Any]:
    """The runner's scale table from seed 0's unperturbed 10-s run (Table 1's method)."""
    trajectory = simulate(runner, duration_s=10.0, rng=simulation_rng(0))
    if trajectory.fell:
        raise StabilityError(f"seed 0 falls without noise at {trajectory.fell_at_s:.2f} s")
    table = scale_table(trajectory.video_motion(30.0))
    return {
        "scale_type": dict(table.type_scale),
        "scale_p2p_rad": dict(table.type_p2p_rad),
        "scale_reference_dof": table.reference_dof,
        "scale_reference_p2p_rad": float(table.reference_p2p_rad),
        "scale_cycles": table.n_cycles,
    }


def comparison_check(runner: str, *, workers: int | None) -> dict[str, Any]:
    c = compare_injections(runner, workers=workers, video_dir=FIGURES)
    return {
        "compare_seeds": list(c.seeds),
        "compare_sensor_noise": c.sensor_noise,
        "compare_sensor_amplitude_rad": c.sensor_amplitude_rad,
        "compare_torque_noise": c.torque_noise,
        "compare_torque_resample_hz": c.torque_resample_hz,
        "compare_torque_amplitude_nm": c.torque_amplitude_nm,
        "compare_rms_sensor_rad": c.rms_deviation_sensor_rad,
        "compare_rms_torque_rad": c.rms_deviation_torque_rad,
        "compare_rms_nominal_rad": c.rms_deviation_nominal_rad,
        "compare_jerk_video": c.jerk_video,
        "compare_jerk_physics": c.jerk_physics,
        "compare_fell": c.fell,
        "compare_videos": {k: str(Path(v).relative_to(REPO / "docs")) for k, v in c.videos.items()},
        "compare_note": c.note,
        "compare_matched": c.matched,
    }


def write_checks(runner: str, name: str, values: dict[str, Any], path: Path) -> None:
    """Store one check's values under [checks.<runner>], replacing that check's old keys."""


    table = read_raw(path)
    slot = table.setdefault(CHECKS_KEY, {}).setdefault(runner, {})
    for key in [k for k in slot if k.startswith(f"{name}_")]:
        del slot[key]
    slot.update(values)
    ordered = {"schema": SCHEMA, **{k: v for k, v in table.items() if k != "schema"}}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".toml.tmp")
    tmp.write_text(
        "# Stability limits measured by simulation/limits/trials.py (schema in its docstring).\n"
        "# Written by `stridelab stability` and `make validate`; do not edit by hand.\n"
        + tomli_w.dumps(ordered)
    )
    tmp.replace(path)


# ---- docs -----------------------------------------------------------------------------------


def _fmt(x: Any, nd: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.{nd}f}" if math.isfinite(x) else str(x)
    return str(x)


def survival_figure(table: dict[str, Any], runner: str, injection: str, out: Path) -> bool:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    drawn = False
    for noise in NOISES:
        e = lookup(table, runner, noise, injection)
        if not e or not e.get("curve_amplitude"):
            continue
        factor = 1.0 if e["units"] == "rad" else float(e["reference_gain_nm_per_rad"])
        x = 100.0 * np.array(e["curve_amplitude"]) / factor / float(e["reference_p2p_rad"])
        y = np.array(e["curve_survivors"]) / len(e["seeds"])
        (line,) = ax.plot(x, y, marker="o", ms=3, ls="none", label=noise)
        if e.get("curve_fit"):
            ax.plot(x, e["curve_fit"], color=line.get_color(), lw=1.2)
        else:
            line.set_linestyle("-")
        ax.axvline(float(e["limit_pct_p2p"]), color=line.get_color(), ls=":", lw=1)
        ci = e.get("limit_ci95_pct_p2p") or []
        if len(ci) == 2:
            ax.axvspan(ci[0], ci[1], color=line.get_color(), alpha=0.12, lw=0)
        drawn = True
    if not drawn:
        plt.close(fig)
        return False
    ax.axhline(0.9, color="grey", lw=0.8, ls="--")
    ax.axvline(
        100 * PAPER_LIMIT_RAD / PAPER_NOMINAL_RAD,
        color="black",
        lw=0.8,
        ls="-.",
        label="paper (male, 0.65 rad)",
    )
    ax.set_xlabel(
        "amplitude, % of the reference DOF's nominal range"
        + (" (torque: tau / k)" if injection == "torque" else "")
    )
    ax.set_ylabel("fraction of seeds surviving 10 s (dots; line: monotone fit)")
    ax.set_title(f"{runner} runner, {injection} injection")
    ax.set_ylim(-0.03, 1.03)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return True


def _runner_state() -> list[str]:
    """When and on which params files these docs were written."""


    out = [f"Written {datetime.now(UTC):%Y-%m-%d %H:%M} UTC. Params:", ""]
    for runner in RUNNERS:
        try:
            p = load_params(runner)
        except SimulationError as exc:
            out.append(f"- {runner}: {exc}")
            continue
        note = p.meta.get("note") or ("tuned" if p.meta.get("tuned") else "not tuned")
        out.append(
            f"- {runner}: `simulation/params/{runner}.toml` sha256 {str(p.sha256)[:12]}, {note}"
        )
    return out


def _row(runner: str, noise: str, injection: str, e: dict[str, Any]) -> str:
    limit = e.get("limit_rad_p2p", e.get("limit_nm_p2p"))
    bound = e.get("kinematic_bound_rad_p2p", e.get("kinematic_bound_nm_p2p"))
    goal = "yes" if e["limit_pct_p2p"] >= GOAL_PCT else "**no**"
    ci = e.get("limit_ci95") or []
    ci_text = f"{ci[0]:.3f} to {ci[1]:.3f}" if len(ci) == 2 else "-"
    status = e["status"]
    if e.get("params_sha256") != _current_sha(runner):
        status += " (**stale**: measured with other params)"
    return (
        f"| {runner} | {noise} | {injection} | {_fmt(limit)} | {ci_text} | {e['units']} | "
        f"{e['limit_pct_p2p']:.1f} | {status} | {_fmt(bound)} | "
        f"{e['reference_p2p_rad']:.3f} ({e['reference_dof']}) | "
        f"{e.get('nominal_fell_seeds') or '-'} | {e.get('wall_s', 0):.0f} | {goal} |"
    )


def write_docs(
    path: Path = LIMITS_TOML,
    docs: Path = DOCS,
    failures: dict[tuple[str, str, str], str] | None = None,
    figures: Path = FIGURES,
) -> None:
    table = read_raw(path)
    failures = failures or {}
    lines = [
        "# Stability limits",
        "",
        "Measured by `simulation/limits/trials.py` and written by `make validate`",
        "(`python -m research.validate_stability`); the numbers below are read from",
        "`simulation/results/limits.toml`, which `stridelab precompute --limit auto` reads too.",
        "",
        *_runner_state(),
        "",
        *METHOD.splitlines(),
        "## Limits",
        "",
        "The paper: male runner, in_phase_sine sensor noise, 0.65 rad peak-to-peak on shoulder y,",
        "about 45% of its 1.5 rad swing. Goal: at least 30% of the nominal range for both runners.",
        "",
        "| runner | noise | injection | limit | 95% CI | units | % nominal | status | "
        "kinematic bound | reference (rad p2p) | seeds falling unperturbed | wall s | "
        "goal >= 30% |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    missing = []
    for runner in RUNNERS:
        for noise in NOISES:
            for inj in INJECTIONS:
                e = lookup(table, runner, noise, inj, DEFAULT_RESAMPLE_HZ)
                if e is None:
                    why = failures.get((runner, noise, inj), "not measured yet")
                    missing.append(f"{runner} {noise} {inj}: {why}")
                    lines.append(
                        f"| {runner} | {noise} | {inj} | - | - | - | - | not measured | - | "
                        "- | - | - | - |"
                    )
                    continue
                lines.append(_row(runner, noise, inj, e))
    rate = physics_rate_hz()
    for runner in RUNNERS:
        e = lookup(table, runner, "white", "torque", rate)
        if e is not None:
            lines.append(_row(runner, f"white at {rate:g} Hz (every physics step)", "torque", e))
    lines += [
        "",
        "Paper, for comparison: male, in_phase_sine, sensor: 0.65 rad, 45% (the paper",
        "does not report the other cells).",
        "",
    ]
    reasons = []
    for runner in RUNNERS:
        for noise in NOISES:
            for inj in INJECTIONS:
                e = lookup(table, runner, noise, inj, DEFAULT_RESAMPLE_HZ)
                if e and e.get("kinematic_bound_reason"):
                    limit = e.get("limit_rad_p2p", e.get("limit_nm_p2p"))
                    bound = e.get("kinematic_bound_rad_p2p", e.get("kinematic_bound_nm_p2p"))
                    won = "stability limit" if limit <= bound else "kinematic bound"
                    reasons.append(
                        f"- {runner} {noise} {inj}: a set's maximum starts at the {won}; "
                        f"just above the bound, {e['kinematic_bound_reason']}"
                    )
    if reasons:
        lines += ["### Which bounds a set's maximum, and what breaks first", "", *reasons, ""]
    if missing:
        lines += ["### Not measured", ""] + [f"- {m}" for m in missing] + [""]
    lines += ["## Survival curves", ""]
    for runner in RUNNERS:
        for inj in INJECTIONS:
            name = f"stability-{runner}-{inj}.png"
            if survival_figure(table, runner, inj, figures / name):
                rel = os.path.relpath(figures / name, docs.parent)
                lines += [f"![{runner} {inj}]({rel})", ""]
    checks = table.get(CHECKS_KEY, {})
    lines += [
        "## 100 s at the paper's preferred level",
        "",
        "in_phase_sine sensor noise at 17% of the reference DOF's nominal range (the paper's",
        "preferred level), 10 seeds, 100 s after the warm-up. Target: 10 of 10.",
        "",
        "| runner | amplitude (rad p2p) | survived | seeds falling unperturbed |",
        "|---|---|---|---|",
    ]
    for runner in RUNNERS:
        c = checks.get(runner, {})
        if "long_run_survived" in c:
            lines.append(
                f"| {runner} | {c['long_run_amplitude_rad_p2p']:.3f} | "
                f"{c['long_run_survived']} of {len(c['long_run_seeds'])} | "
                f"{c['long_run_nominal_fell_seeds'] or '-'} |"
            )
        else:
            lines.append(f"| {runner} | - | {c.get('long_run_error', 'not run yet')} | - |")
    lines += [
        "",
        "## Sensor against torque injection",
        "",
        *COMPARE_TEXT.splitlines(),
        "",
        "| runner | sensor amplitude (rad) | torque amplitude (N m) | RMS dev sensor / "
        "torque (rad) | jerk at 30 fps: nominal / sensor / torque | torque / sensor | jerk "
        "at the physics rate: sensor / torque | videos |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for runner in RUNNERS:
        c = checks.get(runner, {})
        if "compare_jerk_video" not in c:
            lines.append(
                f"| {runner} | - | - | - | {c.get('compare_error', 'not run yet')} | - | - | - |"
            )
            continue
        jv, jp = c["compare_jerk_video"], c["compare_jerk_physics"]
        vids = " ".join(f"[{k}]({v})" for k, v in c.get("compare_videos", {}).items())
        vids = "; ".join(x for x in (vids, c.get("compare_note", "")) if x) or "-"
        lines.append(
            f"| {runner} | {c['compare_sensor_amplitude_rad']:.3f} | "
            f"{c['compare_torque_amplitude_nm']:.2f} | {c['compare_rms_sensor_rad']:.4f} / "
            f"{c['compare_rms_torque_rad']:.4f} ({c.get('compare_rms_nominal_rad', math.nan):.4f})"
            f" | {jv['nominal']:.3g} / {jv['sensor']:.3g} / "
            f"{jv['torque']:.3g} | {jv['torque'] / jv['sensor']:.2f} | {jp['sensor']:.3g} / "
            f"{jp['torque']:.3g} | {vids} |"
        )
    lines += [
        "",
        "## Scale tables of the simulated runners beside the paper's Table 1",
        "",
        "| DOF type | " + " | ".join(f"{r} (measured) | {r} (paper)" for r in RUNNERS) + " |",
        "|---|" + "---|---|" * len(RUNNERS),
    ]
    for dof_type in ("shoulder_x", "shoulder_y", "shoulder_z", "elbow_y"):
        cells = []
        for runner in RUNNERS:
            s = checks.get(runner, {}).get("scale_type", {})
            cells += [_fmt(s.get(dof_type), 2), f"{PAPER_TABLE_1[runner][dof_type]:.2f}"]
        lines.append(f"| {dof_type} | " + " | ".join(cells) + " |")
    refs = []
    for runner in RUNNERS:
        c = checks.get(runner, {})
        if "scale_p2p_rad" in c:
            refs.append(
                f"{runner}: reference {c['scale_reference_dof']}, "
                f"{c['scale_reference_p2p_rad']:.3f} "
                f"rad p2p over {c['scale_cycles']} cycles (paper male: 1.5 rad)"
            )
        else:
            refs.append(f"{runner}: {c.get('scale_error', 'not measured yet')}")
    lines += [""] + [f"- {r}" for r in refs] + [""]
    docs.parent.mkdir(parents=True, exist_ok=True)
    docs.write_text("\n".join(lines) + "\n")


# ---- main -----------------------------------------------------------------------------------


def _combos(only: Sequence[str] | None) -> list[tuple[str, str, str]]:
    every = [(r, n, i) for r in RUNNERS for n in NOISES for i in INJECTIONS]
    if not only:
        # The paper's check first: if time runs out, the most important cell exists.
        every.sort(
            key=lambda c: (
                c != ("male", "in_phase_sine", "sensor"),
                c[2] != "sensor",
                c[0] != "male",
            )
        )
        return every
    out = []
    for item in only:
        parts = tuple(item.split(":"))
        if len(parts) != 3 or parts not in every:
            raise SystemExit(f"--only: expected runner:noise:injection, got {item!r}")
        out.append(parts)
    return out


def selected_combos(
    only: Sequence[str] | None, runners: Sequence[str] | None
) -> list[tuple[str, str, str]]:
    """The cells to measure: `--only`'s list plus every cell of each `--runner`; all if neither."""
    items = list(only or [])
    for runner in runners or []:
        items += [f"{runner}:{n}:{i}" for n in NOISES for i in INJECTIONS]
    # A cell named by both --only and --runner is measured once.
    return _combos(list(dict.fromkeys(items)) or None)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="validate_stability")
    parser.add_argument("--only", nargs="*", default=None, help="runner:noise:injection cells")
    parser.add_argument("--runner", action="append", choices=RUNNERS, default=None,
                        help="every cell of this runner (repeatable)")  # fmt: skip
    parser.add_argument("--reuse", action="store_true")
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--skip-checks", action="store_true")
    parser.add_argument("--docs-only", action="store_true")
    args = parser.parse_args(list(argv) if argv is not None else [])
    os.environ.setdefault("MUJOCO_GL", "egl")
    failures: dict[tuple[str, str, str], str] = {}
    if not args.docs_only:
        combos = selected_combos(args.only, args.runner)
        failures = measure_all(
            combos, seeds=args.seeds, workers=args.workers, reuse=args.reuse, path=LIMITS_TOML
        )
        # Torque noise as the paper drew it: white, redrawn at every physics step (for every
        # runner whose white torque cell is measured).
        rates = {c: physics_rate_hz() for c in combos if c[1:] == ("white", "torque")}
        if rates:
            more = measure_all(
                list(rates),
                seeds=args.seeds,
                workers=args.workers,
                reuse=args.reuse,
                path=LIMITS_TOML,
                rates=rates,
            )
            for combo, why in more.items():
                failures.setdefault(combo, f"(at the physics rate) {why}")
        if not args.skip_checks:
            for runner in [r for r in RUNNERS if any(c[0] == r for c in combos)]:
                for name, fn in (
                    ("scale", lambda r: scaling_check(r)),
                    (
                        "long_run",
                        lambda r: long_run_check(r, seeds=LONG_RUN_SEEDS, workers=args.workers),
                    ),
                    ("compare", lambda r: comparison_check(r, workers=args.workers)),
                ):
                    _say(f"-- {runner}: {name} check")
                    try:
                        values = fn(runner)
                    except (StabilityError, ValueError) as exc:
                        values = {f"{name}_error": f"not measured: {exc}"}
                        _say(f"   {exc}")
                    write_checks(runner, name, values, LIMITS_TOML)
    write_docs(LIMITS_TOML, DOCS, failures)
    _say(f"wrote {DOCS}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
