"""`make validate` (pilot): the simulated pilot's power against the analytic paired-t power.

A two-set study (two clip sets of 10 levels, built at 64x48 and 2 s: the observers answer from
the levels, not the pixels), 48 observers with mean 3, between_sd 1.5, within_sd 2 and an effect
of 1 level on the second set; 100 runs, the first through the HTTP flow. Writes docs/pilot.md.

    python -m research.validate_pilot [--runs 100] [--participants 48] [--seed 1]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

import tomli_w

from app.experiments.study_file import parse_study
from app.pilot.observers import parse_observer
from app.pilot.service import PilotConfig, run_pilot, with_size
from simulation.pipeline.build import build_set

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs" / "pilot.md"
MEDIA = REPO / "var" / "validate" / "media"
OBSERVER = "mean=3,between_sd=1.5,within_sd=2,effect=set:white=1"
SIZE = (64, 48)


def study_text() -> str:
    request = {"mocap": "09_01", "injection": "kinematic", "seed": 1, "levels": 10,
               "duration_s": 2.0}
    return tomli_w.dumps({
        "slug": "pilot-power",
        "title": "Pilot power check",
        "texts": {"consent": "Simulated observers only."},
        "sets": [{"name": "sine", "request": {**request, "noise": "in_phase_sine"}},
                 {"name": "white", "request": {**request, "noise": "white"}}],
        "blocks": [{"name": "main", "trials": ["sine", "white"], "order": "latin_square"}],
        "analysis": {"outcome": "chosen_level", "fixed": ["set"]},
    })


def write_docs(rep: dict, wall_s: float, path: Path) -> None:
    pp = rep["paired_power"]
    (effect,) = rep["effects"]
    lo, hi = pp["binomial_95_interval"]
    check = rep["export_check"]
    lines = [
        "# The simulated pilot's power check",
        "",
        "Written by `make validate` (`research/validate_pilot.py`); every figure is measured by "
        "that run. The observer model and the pilot are described in docs/analysis.md "
        "(\"The simulated pilot\").",
        "",
        f"Design: two sets shown once each per participant (a Latin square), "
        f"{rep['participants']} observers `{rep['observer']}`, {rep['runs']} runs (the first "
        "through the HTTP flow on a local server, the rest by direct calls), "
        f"seed {rep['seed']}; sets built at {SIZE[0]}x{SIZE[1]}, 2 s (the observers answer from "
        "the levels).",
        "",
        "| figure | value |",
        "|---|---|",
        f"| analytic paired-t power (rounding and clipping included) | {pp['analytic']:.3f} |",
        f"| analytic paired-t power without rounding and clipping | "
        f"{pp['analytic_continuous']:.3f} |",
        f"| d_z of the rounded, clipped difference | {pp['d_z']:.3f} |",
        f"| 95% binomial interval of the hits in {rep['runs']} runs | {lo}..{hi} |",
        f"| simulated paired t-test: runs with p < 0.05 | {pp['simulated_paired_t_hits']} "
        f"({'within' if pp['within_interval'] else 'OUTSIDE'} the interval) |",
        f"| simulated planned model (MixedLM, Wald): runs with p < 0.05 | "
        f"{effect['significant']} |",
        f"| planned model: mean estimate of the effect (truth {effect['true']:g}) | "
        f"{effect['mean_estimate']:.3f} |",
        f"| planned model: 95% CIs covering the latent effect {effect['true']:g} | "
        f"{effect['ci_covers_truth']} of {effect['runs']} |",
        f"| the effect on the observed scale, E[D] (rounding and clipping at 0..9 shrink it) | "
        f"{pp['expected_difference']:.3f} |",
        f"| planned model: 95% CIs covering E[D] | {pp['ci_covers_expected_difference']} of "
        f"{effect['runs']} |",
        f"| HTTP run: export equals the simulated answers | {check['matches']} "
        f"({check['rows']} rows, {check['wall_s']} s) |",
        f"| direct runs | {rep['direct_runs_wall_s']} s for {rep['runs'] - 1} |",
        "",
        "The observers' effect is latent (before rounding and clipping); on the 0..N-1 scale the "
        "clipping at 0 (mean 3, total SD 2.5) shrinks it to E[D], so the planned model, fitted on "
        "the observed levels, estimates E[D]: its CIs are judged against E[D], and fall short "
        "of 95% against the latent effect.",
        "",
        f"Measured {datetime.now(UTC):%Y-%m-%d}, {wall_s:.0f} s in all.",
        "",
    ]
    path.write_text("\n".join(lines))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="validate_pilot")
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--participants", type=int, default=48)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--docs", type=Path, default=DOCS)
    args = parser.parse_args(list(argv) if argv is not None else [])
    os.environ.setdefault("MUJOCO_GL", "egl")
    started = time.perf_counter()
    study = parse_study(study_text())
    MEDIA.mkdir(parents=True, exist_ok=True)
    folders = {s.name: build_set(with_size(s.request, SIZE), MEDIA) for s in study.sets}
    rep = run_pilot(study, folders, MEDIA,
                    PilotConfig(args.participants, parse_observer(OBSERVER), args.runs, args.seed),
                    progress=lambda m: print(m, flush=True))
    wall_s = time.perf_counter() - started
    write_docs(rep, wall_s, args.docs)
    pp = rep["paired_power"]
    print(f"analytic paired-t power {pp['analytic']:.3f}; simulated {pp['simulated_paired_t_hits']}"
          f"/{rep['runs']} (interval {pp['binomial_95_interval']}); planned model "
          f"{rep['effects'][0]['significant']}/{rep['runs']}; wrote {args.docs}")
    ok = pp["within_interval"] and rep["export_check"]["matches"]
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
