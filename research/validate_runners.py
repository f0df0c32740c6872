"""`make validate` for the simulated runners: the long checks of issue 6, measured and written to
docs/runners.md (between its `measured` markers) with the figures in docs/figures/.

    python -m research.validate_runners [--runner male] [--seeds 40] [--processes 2]

Every figure is measured here; nothing is copied from elsewhere. Held-out seeds are odd (tuning
uses even seeds only). Exit status 1 when a target is missed (the report says which).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from research.likeness import (
    ABDUCTION_ROTATION,
    CORRELATION_MIN,
    CURVES,
    KNEE_TOE_OFF_MAX_DEG,
    MEAN_OFFSET_MAX_DEG,
    RANGE_RATIO,
    RETRACTION_MIN_DEG,
    SHOULDER_XZ_RANGE_MIN,
    clip_band,
    trajectory_likeness,
)
from research.runner_figures import (
    clip_cycle_ranges,
    draw_cycles,
    draw_fig4,
    draw_ranges,
    runner_cycle_ranges,
)
from simulation.bodies.humanoid import geometry
from simulation.core.dofs import ARM_NOISE_DOFS
from simulation.core.vocabulary import RUNNERS
from simulation.noise.injection import NoisePerturbation
from simulation.noise.scaling import scale_table
from simulation.noise.signals import NoiseSpec, knot_phases_from_nominal, unit_signals
from simulation.runner.gait import arm_leg_correlation, gait_summary, windowed_drift
from simulation.runner.simulate import SimulationError, load_params, simulate

if TYPE_CHECKING:
    from simulation.runner.simulate import RunnerParams

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "runners.md"
FIG_DIR = REPO / "docs" / "figures"
BEGIN, END = "<!-- measured:begin -->", "<!-- measured:end -->"

HEADROOM_SHOULDER_Y_P2P_RAD = 0.65
WHITE_P2P_RAD = 0.2
WHITE_DOFS = ARM_NOISE_DOFS
# Issue 20: the speed over 10-100 s within 5% of the command, at 3.5 and at 3.0 m/s.
SPEED_TOLERANCE = 0.05


def held_out_seed(k: int) -> int:
    return 2 * k + 1


@dataclass(frozen=True)
class Job:
    runner: str
    kind: str  # "clean" | "in_phase_sine" | "white"
    seed: int
    duration_s: float
    speed_m_s: float
    scale: dict[str, float] | None = None
    knots: dict[str, tuple[float, float]] | None = None
    params: RunnerParams | None = None  # a candidate's params; None: the runner's own file


def _params(runner: str, path: Path | None) -> RunnerParams | None:
    return None if path is None else load_params(runner, path)


def _run(job: Job) -> dict:
    pert = None
    if job.kind == "in_phase_sine":
        spec = NoiseSpec(type="in_phase_sine", seed=job.seed)
        sig = unit_signals(spec, duration_s=job.duration_s, knot_phases=job.knots)
        pert = NoisePerturbation.from_signals(
            sig, spec.dofs, HEADROOM_SHOULDER_Y_P2P_RAD, job.scale)
    elif job.kind == "white":
        spec = NoiseSpec(type="white", dofs=WHITE_DOFS, seed=job.seed, resample_hz=30.0)
        sig = unit_signals(spec, duration_s=job.duration_s)
        pert = NoisePerturbation.from_signals(
            sig, spec.dofs, WHITE_P2P_RAD, dict.fromkeys(WHITE_DOFS, 1.0))
    t0 = time.perf_counter()
    tr = simulate(job.runner, duration_s=job.duration_s, rng=np.random.default_rng(job.seed),
                  perturbation=pert, command_speed_m_s=job.speed_m_s,
                  params=job.params)  # fmt: skip
    out = {"job": job, "fell": tr.fell, "fell_at_s": tr.fell_at_s, "reason": tr.fall_reason,
           "wall_s": time.perf_counter() - t0}  # fmt: skip
    if job.kind == "clean" and not tr.fell:
        mass = geometry(job.runner).mass_kg
        out["gait"] = gait_summary(tr, mass, skip_s=0.0).to_dict()
        late = tr.times_s >= 10.0
        if late.any():
            x = tr.qpos[late, 0:2]
            out["speed_10_100"] = float(np.hypot(*(x[-1] - x[0])) / (tr.times_s[late][-1] - 10.0))
        out["drift"] = windowed_drift(tr, 10.0, 0.0)
        motion = tr.video_motion(30.0)
        out["corr"] = [arm_leg_correlation(motion.angles_rad, s) for s in "lr"]
    return out


def _pool_map(jobs: list[Job], processes: int) -> list[dict]:
    if processes <= 1:
        return [_run(j) for j in jobs]
    with get_context("fork").Pool(processes) as pool:
        return pool.map(_run, jobs)


def validate(
    runner: str, n_seeds: int, processes: int, long_s: float, params_path: Path | None = None,
    figures: bool = True,
) -> tuple[list[str], bool]:
    """Run the checks for one runner; returns report lines and whether every target passed.
    `figures=False` leaves docs/figures alone (a print-only run must not replace them)."""
    lines = [f"### {runner} runner", ""]
    ok = True

    def check(name: str, passed: bool, measured: str, target: str) -> None:
        nonlocal ok
        ok = ok and passed
        lines.append(f"| {name} | {measured} | {target} | {'pass' if passed else '**FAIL**'} |")

    lines += ["| check | measured | target | |", "|---|---|---|---|"]
    pp = _params(runner, params_path)  # read once; every job carries it
    long_jobs = [Job(runner, "clean", held_out_seed(k), long_s, 3.5, params=pp)
                 for k in range(5)]  # fmt: skip
    long_jobs.append(Job(runner, "clean", held_out_seed(5), long_s, 3.0, params=pp))
    results = _pool_map(long_jobs, processes)
    r35 = [r for r in results if r["job"].speed_m_s == 3.5]
    survived = sum(not r["fell"] for r in r35)
    falls = ", ".join(f"{r['fell_at_s']:.1f} s ({r['reason']})" for r in r35 if r["fell"])
    check(f"{long_s:.0f} s without noise at 3.5 m/s (5 seeds)", survived == 5,
          f"{survived}/5" + (f"; falls at {falls}" if falls else ""), "5/5")  # fmt: skip
    for r in results:
        if r["job"].speed_m_s != 3.5:
            fell_text = f"fell at {r['fell_at_s']:.1f} s ({r['reason']})" if r["fell"] else "ran"
            check(f"{long_s:.0f} s without noise at {r['job'].speed_m_s} m/s (seed "
                  f"{r['job'].seed})", not r["fell"], fell_text, "no fall")  # fmt: skip
    clean = [r for r in results if "gait" in r]
    if clean:
        g = [r["gait"] for r in clean if r["job"].speed_m_s == 3.5] or [clean[0]["gait"]]
        worst_flight = min(x["min_flight_s"] for x in g)
        frac_flight = min(x["frac_steps_with_flight"] for x in g)
        check("every step has flight >= 30 ms (5 ms debounce)", frac_flight == 1.0,
              f"min flight {1000 * worst_flight:.0f} ms; {100 * frac_flight:.1f}% of steps",
              "100% of steps")  # fmt: skip
        alt = min(x["frac_alternating"] for x in g)
        check("stance alternates left/right", alt >= 0.95, f"{100 * alt:.1f}%", ">= 95%")
        duty = max(x["duty_factor"] for x in g)
        check("duty factor", duty < 0.45, f"{duty:.3f}", "< 0.45")
        for r in clean:
            v, cmd = r.get("speed_10_100", math.nan), r["job"].speed_m_s
            check(
                f"speed over 10-100 s at {cmd} m/s (seed {r['job'].seed})",
                abs(v - cmd) <= SPEED_TOLERANCE * cmd,
                f"{v:.2f} m/s",
                f"{(1 - SPEED_TOLERANCE) * cmd:.2f} to {(1 + SPEED_TOLERANCE) * cmd:.2f}",
            )
            h, y = r["drift"]
            check(f"drift per 10 s at {cmd} m/s (seed {r['job'].seed})",
                  math.degrees(h) < 5 and y < 1, f"heading {math.degrees(h):.1f} deg, lateral "
                  f"{y:.2f} m", "< 5 deg, < 1 m")  # fmt: skip
        corr = max(max(r["corr"]) for r in clean)
        check("shoulder y vs hip y correlation (same side)", corr < -0.5, f"{corr:.2f} (worst)",
              "< -0.5")  # fmt: skip
        ref = clean[0]
        gg = ref["gait"]
        check("step frequency", 2.4 <= gg["step_frequency_hz"] <= 3.4,
              f"{gg['step_frequency_hz']:.2f} Hz", "2.4 to 3.4 Hz")  # fmt: skip
        check("stance time (median)", 0.18 <= gg["stance_time_s"] <= 0.30,
              f"{gg['stance_time_s']:.3f} s", "0.18 to 0.30 s")  # fmt: skip
        check("median stance-peak vertical force (50 Hz low-pass)",
              gg["median_peak_force_bw"] < 3.5, f"{gg['median_peak_force_bw']:.2f} BW",
              "< 3.5 BW")  # fmt: skip
        lines.append(f"| flight fraction (all feet off) | {gg['flight_fraction']:.2f} | | |")
        lines.append(f"| mean speed (whole run, 3.5 m/s command) | {gg['mean_speed_m_s']:.2f} m/s"
                     " | | |")  # fmt: skip
    else:
        lines.append("| gait, speed, drift, human-likeness | not measured: no clean run survived |"
                     " | **FAIL** |")  # fmt: skip
        ok = False

    # Noise headroom on held-out seeds: in-phase sine scaled by the runner's own table, and white.
    nominal = simulate(runner, duration_s=10.0, rng=np.random.default_rng(held_out_seed(100)),
                       params=pp)  # fmt: skip
    likeness_ok, like = _likeness_checks(nominal, check, lines)
    ok = ok and likeness_ok
    noisy_jobs: list[Job] = []
    if not nominal.fell:
        motion = nominal.video_motion(30.0)
        table = scale_table(motion)
        knots = {d: knot_phases_from_nominal(motion.cycle_u, motion.dof(d)) for d in table.dofs}
        factor = 1.0 / table.scale["shoulder_r_y"]
        scale = {d: table.scale[d] * factor for d in table.dofs}
        lines.append("| scale table (shoulder y = 1) | "
                     + ", ".join(f"{d} {v:.2f}" for d, v in scale.items() if "_r_" in d)
                     + " | | |")  # fmt: skip
        noisy_jobs = [Job(runner, "in_phase_sine", held_out_seed(1000 + k), 10.0, 3.5, scale, knots,
                          params=pp) for k in range(n_seeds)]  # fmt: skip
    noisy_jobs += [Job(runner, "white", held_out_seed(2000 + k), 10.0, 3.5, params=pp)
                   for k in range(n_seeds)]  # fmt: skip
    noisy = _pool_map(noisy_jobs, processes)
    need = math.ceil(0.95 * n_seeds)
    for kind, label in (("in_phase_sine", f"in_phase_sine {HEADROOM_SHOULDER_Y_P2P_RAD} rad p2p "
                         "on shoulder y (scaled), 10 s"),
                        ("white", f"white {WHITE_P2P_RAD} rad on shoulder x/y/z, elbow (30 Hz), "
                         "10 s")):  # fmt: skip
        rs = [r for r in noisy if r["job"].kind == kind]
        if not rs:
            check(label, False, "not measured: the nominal run fell", f">= {need}/{n_seeds}")
            continue
        alive = sum(not r["fell"] for r in rs)
        check(label, alive >= need, f"{alive}/{len(rs)} survive", f">= {need}/{n_seeds}")

    if figures and not nominal.fell:
        FIG_DIR.mkdir(parents=True, exist_ok=True)
        motion = nominal.video_motion(30.0)
        f4 = draw_fig4(FIG_DIR / f"runner-{runner}-fig4.png", motion,
                       f"{runner} runner: right shoulder zxy angles at 3.5 m/s")  # fmt: skip
        lines += ["", f"![Fig. 4, {runner}](figures/{f4.name})"]
        if like is not None:
            band = clip_band()
            fc = draw_cycles(FIG_DIR / f"runner-{runner}-cycles.png",
                             f"{runner} runner (30 fps, held-out seed) over the CMU clips' band",
                             like.mean_cycle_rad, band.mean_rad, band.sd_rad, CURVES)  # fmt: skip
            lines += ["", f"![gait cycles, {runner}](figures/{fc.name})"]
            try:
                fr = draw_ranges(FIG_DIR / f"runner-{runner}-ranges.png", f"{runner} runner",
                                 runner_cycle_ranges(like), clip_cycle_ranges())  # fmt: skip
                lines += ["", f"![joint ranges, {runner}](figures/{fr.name})"]
            except (ImportError, ValueError, OSError) as exc:
                lines.append(f"(joint-range figure not drawn: {exc})")
    lines.append("")
    return lines, ok


def _likeness_checks(nominal, check, lines: list[str]):  # noqa: ANN001, ANN202
    """The clip-likeness targets (research.likeness) on the held-out nominal run, at 30 fps (a
    set's level 0) and at the physics rate; (all passed, the 30-fps figures or None)."""
    if nominal.fell:
        check("clip likeness", False, "not measured: the nominal run fell", "")
        return False, None
    ok = True
    first = None
    lo, hi = RANGE_RATIO
    for fps, label in ((30.0, "30 fps"), (1.0 / nominal.timestep_s, "physics rate")):
        like = trajectory_likeness(nominal, fps=fps)
        first = first or like
        rows = []
        for j in CURVES:
            rows.append((f"{j} vs clips ({label}): r at zero lag, range ratio, mean offset",
                         like.correlation[j] >= CORRELATION_MIN
                         and lo <= like.range_ratio[j] <= hi
                         and abs(like.mean_offset_deg[j]) <= MEAN_OFFSET_MAX_DEG,
                         f"{like.correlation[j]:.2f}, {like.range_ratio[j]:.2f}, "
                         f"{like.mean_offset_deg[j]:+.1f} deg",
                         f">= {CORRELATION_MIN}, {lo}-{hi}, within {MEAN_OFFSET_MAX_DEG:g} deg"))
        for j in ABDUCTION_ROTATION:
            rows.append((f"{j} range / clips' ({label})",
                         like.xz_range_ratio[j] >= SHOULDER_XZ_RANGE_MIN,
                         f"{like.xz_range_ratio[j]:.2f}", f">= {SHOULDER_XZ_RANGE_MIN}"))
        rows.append((f"knee at toe-off ({label})",
                     like.knee_toe_off_deg <= KNEE_TOE_OFF_MAX_DEG,
                     f"{like.knee_toe_off_deg:.1f} deg", f"<= {KNEE_TOE_OFF_MAX_DEG:g} deg"))
        rows.append((f"thigh retraction before touchdown ({label})",
                     like.retraction_deg >= RETRACTION_MIN_DEG,
                     f"{like.retraction_deg:.1f} deg", f">= {RETRACTION_MIN_DEG:g} deg"))
        for name, passed, measured, target in rows:
            check(name, passed, measured, target)
            ok = ok and passed
    lines.append(f"| kinematic cycles measured (30 fps) | {first.cycles} | | |")
    return ok, first


def runner_sections(body: str) -> dict[str, str]:
    """The measured block's per-runner sections (each from its `### <runner> runner` heading,
    with its own `Measured by` stamp line), keyed by runner."""
    out: dict[str, list[str]] = {}
    current: str | None = None
    shared_stamp: str | None = None  # an older layout: one stamp above every section
    for line in body.splitlines():
        head = line.removeprefix("### ").removesuffix(" runner")
        if line.startswith("### ") and head in RUNNERS:
            current = head
            out[current] = []
        elif current is None and line.startswith("Measured by"):
            shared_stamp = line
        if current:
            out[current].append(line)
    for lines in out.values():
        if shared_stamp and not any(x.startswith("Measured by") for x in lines):
            lines[1:1] = ["", shared_stamp]
    return {r: "\n".join(lines).rstrip() + "\n" for r, lines in out.items()}


def write_doc(sections: dict[str, str]) -> None:
    """Replace the measured sections of the runners in `sections`; keep the others as they are
    (validating one runner leaves the other's figures, each section carries its own stamp)."""
    text = DOC.read_text() if DOC.exists() else f"# Simulated runners\n\n{BEGIN}\n{END}\n"
    if BEGIN not in text or END not in text:
        text = text.rstrip() + f"\n\n## Measured\n\n{BEGIN}\n{END}\n"
    head, rest = text.split(BEGIN, 1)
    old, tail = rest.split(END, 1)
    merged = {**runner_sections(old), **sections}
    body = "\n".join(merged[r] for r in RUNNERS if r in merged)
    DOC.write_text(f"{head}{BEGIN}\n{body}\n{END}{tail}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="long checks of the simulated runners")
    ap.add_argument("--runner", choices=RUNNERS, action="append")
    ap.add_argument("--seeds", type=int, default=40, help="held-out seeds per noise check")
    ap.add_argument("--long-s", type=float, default=100.0, help="duration of the long runs")
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--no-doc", action="store_true", help="print only; leave docs/runners.md")
    ap.add_argument("--params", type=Path, default=None,
                    help="a candidate params file (one --runner; implies --no-doc)")  # fmt: skip
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    if args.seeds < 1:
        print("--seeds must be >= 1", file=sys.stderr)
        return 2
    if args.params is not None:

        if len(args.runner or []) != 1:
            print("--params needs exactly one --runner", file=sys.stderr)
            return 2
        try:
            _params(args.runner[0], args.params)
        except SimulationError as exc:
            print(f"--params: {exc}", file=sys.stderr)
            return 2
        # The docs describe the runners' own params; a candidate is only printed.
        args.no_doc = True
    all_ok = True
    sections: dict[str, str] = {}
    for runner in args.runner or list(RUNNERS):
        start = time.perf_counter()
        lines, ok = validate(runner, args.seeds, args.processes, args.long_s, args.params,
                             figures=not args.no_doc)  # fmt: skip
        all_ok = all_ok and ok
        print("\n".join(lines), flush=True)
        stamp = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
        # The stamp goes under the runner's heading, so that the section carries it when kept.
        lines[1:1] = ["", f"Measured by `python -m research.validate_runners` on {stamp} "
                          f"({time.perf_counter() - start:.0f} s wall, {args.seeds} held-out "
                          f"seeds per noise check, {args.long_s:.0f}-s long runs)."]  # fmt: skip
        sections[runner] = "\n".join(lines).rstrip() + "\n"
    if not args.no_doc:
        write_doc(sections)
    return 0 if all_ok else 1


if __name__ == "__main__":
    sys.exit(main())
