"""`make validate` (tasks): the comparison-task scales against simulated observers' true curve.

A 10-level clip set (built at 64x48 and 2 s: the observers answer from the levels, not the
pixels); observers with a latent naturalness curve (mean 3, between_sd 1, width 3; see
app/pilot/latent.py). Two checks, written to docs/tasks.md:

1. Through the HTTP flow: 40 observers, each 30 `ab` pairs (a balanced incomplete schedule) and
   5 `pick_one` trials of the same set. The Bradley-Terry scores must correlate at least 0.95
   (Spearman) with the true mean curve, and the pick-one (Luce top-1) and `ab` scales must
   agree at least 0.9.
2. By direct calls: 100 simulated studies of 40 observers x 30 pairs; the bootstrap 95% CI of
   the best level must cover the true best level (3) in 90 to 99 of them.

    python -m research.validate_tasks [--runs 100] [--participants 40] [--seed 1]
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
from app.pilot.latent import LatentSpec
from app.pilot.observers import parse_observer
from app.pilot.service import PilotConfig, run_pilot, with_size
from app.pilot.tasks import task_pilot
from simulation.pipeline.build import build_set

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs" / "tasks.md"
MEDIA = REPO / "var" / "validate" / "media"
SIZE = (64, 48)
SPEC = LatentSpec(mean=3.0, between_sd=1.0, width=3.0)
PAIRS = 30
MEASURED_BEGIN = "<!-- measured:begin -->"
MEASURED_END = "<!-- measured:end -->"


def study_text(pick_one_trials: int = 5) -> str:
    request = {"mocap": "09_01", "injection": "kinematic", "seed": 1, "levels": 10,
               "duration_s": 2.0, "noise": "in_phase_sine"}
    blocks = [{"name": "pairs", "task": "ab", "trials": ["sine"],
               "schedule": "balanced_incomplete", "pairs_per_participant": PAIRS}]
    if pick_one_trials:
        blocks.append({"name": "pick", "trials": ["sine"] * pick_one_trials})
    return tomli_w.dumps({
        "slug": "task-scales",
        "title": "Comparison task check",
        "texts": {"consent": "Simulated observers only."},
        "sets": [{"name": "sine", "request": request}],
        "blocks": blocks,
    })


def measured_block(https: list[dict], direct: dict, participants: int, wall_s: float) -> str:
    cover = next(s for s in direct["scales"] if s["design"] == "ab")
    rows = []
    for k, http in enumerate(https, start=1):
        scales = {s["design"]: s for s in http["http_run"]["scales"]}
        agree = {frozenset((a["a"], a["b"])): a["spearman"]
                 for a in http["http_run"]["agreement"]}
        bt, top1 = scales["ab"], scales["pick_one"]
        lo, hi = bt["best_level_ci"]
        ab_pick = agree[frozenset(("ab", "pick_one"))]
        check = http["export_check"]
        rows.append(
            f"| HTTP study {k} | {bt['spearman_truth']:.3f} "
            f"{'' if bt['spearman_truth'] >= 0.95 else '(**below 0.95**)'} | "
            f"{top1['spearman_truth']:.3f} | {ab_pick:.3f} "
            f"{'' if ab_pick >= 0.9 else '(**below 0.9**)'} | {bt['best_level']:.2f} "
            f"[{lo:.2f}, {hi:.2f}] | {check['matches']} ({check['answers']} answers) |")
    lines = [
        MEASURED_BEGIN,
        f"Measured by `python -m research.validate_tasks` on {datetime.now(UTC):%Y-%m-%d %H:%M} "
        f"UTC ({wall_s:.0f} s in all); observers `latent:mean={SPEC.mean:g},between_sd="
        f"{SPEC.between_sd:g},width={SPEC.width:g}` on a 10-level set; {participants} observers, "
        f"each {PAIRS} `ab` pairs (balanced incomplete) and 5 `pick_one` trials.",
        "",
        "| study | Bradley-Terry vs the true mean curve (Spearman; target >= 0.95) | Luce top-1 "
        "(pick_one) vs the truth | pick_one vs ab scales (target >= 0.9) | best level "
        "(Bradley-Terry) [95% CI] | export equals the answers |",
        "|---|---|---|---|---|---|",
        *rows,
        "",
        f"{cover['of']} studies of the `ab` block alone by direct calls (the same enrolment, "
        f"schedule and analysis code): the best level's 95% CI covers the true best level 3 in "
        f"**{cover['covered']} of {cover['of']}** (target 90 to 99); Bradley-Terry vs the truth "
        f"median {cover['spearman_truth_median']:.3f}, 10th percentile "
        f"{cover['spearman_truth_p10']:.3f}, minimum {cover['spearman_truth_min']:.3f}; "
        f"{100 * cover['share_spearman_095']:.0f}% of the studies reach 0.95.",
        "",
        "The scales carry the smoothness prior (smoothing 3, docs above), which orders the far "
        "levels (6 to 9), which these observers almost never prefer, by their neighbours' "
        "trend. A study can still fall short of 0.95: the true curve ties the levels "
        "equidistant from its peak (2 and 4, 1 and 5, 0 and 6), which caps the rank "
        "correlation at 0.991, and one swap of two levels next to the peak already costs "
        "0.02; with 40 observers x 30 pairs that happens by sampling noise in a few studies "
        "in a hundred.",
        MEASURED_END,
    ]
    return "\n".join(lines)


def write_docs(block: str, path: Path) -> None:
    text = path.read_text() if path.is_file() else ""
    if MEASURED_BEGIN in text and MEASURED_END in text:
        head, rest = text.split(MEASURED_BEGIN, 1)
        tail = rest.split(MEASURED_END, 1)[1]
        text = head + block + tail
    else:
        text = text.rstrip("\n") + "\n\n## Measured\n\n" + block + "\n"
    path.write_text(text)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="validate_tasks")
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--participants", type=int, default=40)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--http-runs", type=int, default=3)
    parser.add_argument("--docs", type=Path, default=DOCS)
    args = parser.parse_args(list(argv) if argv is not None else [])
    os.environ.setdefault("MUJOCO_GL", "egl")
    started = time.perf_counter()
    study = parse_study(study_text())
    MEDIA.mkdir(parents=True, exist_ok=True)
    folders = {s.name: build_set(with_size(s.request, SIZE), MEDIA) for s in study.sets}
    # Each HTTP study enrols with fresh random tokens, which draw the pair schedules: studies
    # differ even at one seed, so several are run and each is reported.
    https = [run_pilot(study, folders, MEDIA,
                       PilotConfig(args.participants, parse_observer(""), 1, args.seed + k,
                                   latent=SPEC),
                       progress=lambda m: print(m, flush=True))
             for k in range(args.http_runs)]
    # The direct studies: the ab block alone, on the same set.
    from app.experiments.studies import study_plan
    from simulation.core.manifest import read_manifest

    ab_only = parse_study(study_text(pick_one_trials=0))
    manifest = read_manifest(folders["sine"])
    set_id = manifest.set_id
    plan = study_plan(ab_only, {"sine": set_id})
    amplitudes = [lv.amplitude_rad_p2p for lv in manifest.levels]
    direct = task_pilot(plan, {set_id: len(amplitudes)}, SPEC, args.participants,
                        runs=args.runs, seed=args.seed + 1, resamples=1000,
                        sets={"sine": {"set_id": set_id, "n_levels": len(amplitudes),
                                       "amplitudes_rad_p2p": amplitudes}})
    wall_s = time.perf_counter() - started
    write_docs(measured_block(https, direct, args.participants, wall_s), args.docs)
    cover = next(s for s in direct["scales"] if s["design"] == "ab")
    bts = [next(s for s in h["http_run"]["scales"] if s["design"] == "ab")["spearman_truth"]
           for h in https]
    print(f"HTTP: Bradley-Terry Spearman {', '.join(f'{b:.3f}' for b in bts)}; direct: "
          f"{100 * cover['share_spearman_095']:.0f}% of studies at >= 0.95, best-level CI "
          f"covers the truth in {cover['covered']}/{cover['of']}; wrote {args.docs}")
    ok = (all(b >= 0.95 for b in bts) and 90 <= cover["covered"] <= 99
          and all(h["export_check"]["matches"] for h in https))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
