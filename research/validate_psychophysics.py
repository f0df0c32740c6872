"""`make validate` (adjust and detect): the method of adjustment's mean and QUEST+'s thresholds
against simulated observers whose truth is known (app/pilot/psychophysics.py).

1. By direct calls, 100 simulated adjustment studies of 30 observers on a 41-level ladder
   (preferred level ~ N(20, 4^2) between observers, stopping within N(0, 2^2) of it): the
   analysis's 95% t interval of the mean final level (`analyse_adjust`) must cover the true mean
   preferred level 20 in 90 to 99 of them.
2. By direct calls, 50 observers through QUEST+ runs of 40 trials on a 40-level ladder above
   level 0 (0.025 to 1.0 rad), thresholds drawn log-normally around 0.3 rad: the run's 95%
   credible interval must contain the observer's true threshold for at least 90% of them, and
   still for at least 80% when the observers' slope is half and their lapse double what QUEST+
   is told (the run the server stores is the same `QuestRun`, as a test checks answer by answer).
3. Through the HTTP API (a real server, SQLite): a 41-level clip set (64x48, 2 s; the observers
   answer from the levels, not the pixels), a study of one adjust trial (random start) and one
   40-trial QUEST+ run per observer, 30 observers who stop 0.3 of the way back toward their
   start; the report's mean with its CI, the mixed model's start_level slope (truth 0.3) and the
   stored thresholds' coverage.

    python -m research.validate_psychophysics [--studies 100] [--observers 50] [--seed 1]
"""

from __future__ import annotations

import argparse
import os
import secrets
import sys
import tempfile
import time
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

import httpx
import numpy as np
import tomli_w

from app.analysis.psychophysics import analyse_adjust
from app.experiments.adaptive import QuestSpec
from app.pilot.psychophysics import (
    Detector,
    LadderSpec,
    adjust_final,
    draw_detector,
    draw_ladder_observer,
    quest_run,
)

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs" / "tasks.md"
MEDIA = REPO / "var" / "validate" / "media"
BEGIN = "<!-- psychophysics:begin -->"
END = "<!-- psychophysics:end -->"
N_LEVELS = 41
ADJUST = LadderSpec(mean_level=20.0, between_sd=4.0, within_sd=2.0)
LADDER_RAD = tuple(np.linspace(1.0 / 40, 1.0, 40))
THRESHOLD_RAD, SLOPE, LAPSE, BETWEEN_LOG_SD = 0.3, 3.0, 0.02, 0.3
TRIALS = 40


def adjust_coverage(studies: int, observers: int, seed: int) -> dict[str, float]:
    covered, widths = 0, []
    for k in range(studies):
        rng = np.random.default_rng(np.random.SeedSequence([seed, 1, k]))
        rows = []
        for i in range(observers):
            preferred = ADJUST.mean_level + rng.normal(0.0, ADJUST.between_sd)
            start = int(rng.integers(N_LEVELS))
            rows.append({"participant": f"P{i:04d}", "set": "ladder", "start_level": start,
                         "final_level": adjust_final(preferred, N_LEVELS, ADJUST.within_sd, rng),
                         "amplitude_rad_p2p": None, "amplitude_pct_p2p": None, "moves": 0,
                         "excluded": False})
        (report,) = analyse_adjust(rows, {"ladder": {"n_levels": N_LEVELS}})
        lo, hi = report["mean_level_ci"]
        covered += lo <= ADJUST.mean_level <= hi
        widths.append(hi - lo)
    return {"covered": covered, "of": studies, "median_width": float(np.median(widths))}


def quest_coverage(observers: int, seed: int, slope_factor: float, lapse_factor: float
                   ) -> dict[str, float]:
    spec = QuestSpec(LADDER_RAD, slope=SLOPE, lapse=LAPSE)
    outcomes = []
    for i in range(observers):
        rng = np.random.default_rng(np.random.SeedSequence([seed, 2, i]))
        d = draw_detector(THRESHOLD_RAD, SLOPE * slope_factor, LAPSE * lapse_factor,
                          BETWEEN_LOG_SD, rng)
        outcomes.append(quest_run(spec, Detector(d.threshold_rad, d.slope, d.lapse), TRIALS,
                                  rng))
    ratio = [o.estimate_rad / o.true_threshold_rad for o in outcomes]
    return {"covered": sum(o.covered for o in outcomes), "of": observers,
            "median_ratio": float(np.median(ratio)),
            "median_ci_width_rad": float(np.median([o.ci_rad[1] - o.ci_rad[0]
                                                    for o in outcomes]))}


def http_study(observers: int, seed: int, workdir: Path) -> dict[str, object]:
    """The study through a real server; the report and the stored thresholds' coverage."""
    from sqlalchemy import select

    from app.analysis.psychophysics import psychophysics
    from app.auth import create_admin
    from app.config import load_settings
    from app.db import make_engine, make_sessionmaker, session_scope
    from app.experiments.service import get_experiment
    from app.experiments.studies import open_study
    from app.experiments.study_file import parse_study
    from app.main import create_app
    from app.migrate import upgrade
    from app.models import DetectionRun, Participant, Stimulus
    from app.pilot.http_flow import run_participant
    from app.pilot.service import LocalServer, levels_lookup, with_size
    from app.stimuli.service import import_set
    from simulation.pipeline.build import build_set

    request = {"mocap": "09_01", "injection": "kinematic", "seed": 1, "levels": N_LEVELS,
               "duration_s": 2.0, "noise": "in_phase_sine"}
    text = tomli_w.dumps({
        "slug": "ladder-check", "title": "Ladder check",
        "texts": {"consent": "Simulated observers only."},
        "recruitment": {"target_participants": observers, "time_limit_min": 120},
        "sets": [{"name": "ladder", "request": request}],
        "blocks": [{"name": "adjusting", "task": "adjust", "trials": ["ladder"]},
                   {"name": "detecting", "task": "detect", "trials": ["ladder"],
                    "trials_per_run": TRIALS, "slope": SLOPE, "lapse": LAPSE}],
    })
    study = parse_study(text)
    MEDIA.mkdir(parents=True, exist_ok=True)
    folder = build_set(with_size(study.sets[0].request, (64, 48)), MEDIA)
    settings = load_settings(
        env="development", database_url=f"sqlite:///{workdir / 'ladder.sqlite3'}",
        media_dir=MEDIA, var_dir=workdir / "var", secret_key=secrets.token_urlsafe(40),
        base_url="http://127.0.0.1")
    engine = make_engine(settings)
    upgrade(engine)
    factory = make_sessionmaker(engine)
    for session in session_scope(factory):
        set_id = import_set(session, folder, MEDIA).set_id
        admin = create_admin(session, "validate", secrets.token_urlsafe(24))
        open_study(session, admin, study, {"ladder": set_id})
        amplitudes = [s.amplitude_rad_p2p for s in session.scalars(
            select(Stimulus).where(Stimulus.set_id == set_id, Stimulus.is_catch.is_(False))
            .order_by(Stimulus.level))]
    app = create_app(settings)
    spec = LadderSpec(mean_level=20.0, between_sd=4.0, within_sd=2.0, start_pull=0.3,
                      threshold_rad=THRESHOLD_RAD * amplitudes[-1], slope=SLOPE, lapse=LAPSE,
                      between_log_sd=BETWEEN_LOG_SD)
    truth: dict[str, float] = {}
    levels_of = levels_lookup(factory)
    started = time.perf_counter()
    with LocalServer(app) as server, httpx.Client(base_url=server.url, timeout=60) as client:
        for i in range(observers):
            client.cookies.clear()
            rng = np.random.default_rng(np.random.SeedSequence([seed, 3, i]))
            observer = draw_ladder_observer(spec, rng)
            pid = f"ladder{i:05d}"
            run_participant(client, study.slug, pid, observer, rng, levels_of,
                            lambda _name: amplitudes)
            truth[pid] = observer.detector.threshold_rad
    wall_s = time.perf_counter() - started
    with factory() as session:
        experiment = get_experiment(session, study.slug)
        report = psychophysics(session, experiment)
        stored = {p.prolific_pid: r for r, p in session.execute(
            select(DetectionRun, Participant).join(
                Participant, Participant.id == DetectionRun.participant_id))}
    covered = sum(r.ci_low_rad <= truth[pid] <= r.ci_high_rad for pid, r in stored.items())
    app.state.engine.dispose()
    engine.dispose()
    (adjust,) = report["adjust"]
    (detect,) = report["detect"]
    pull = next((c for c in adjust["start_model"].get("coefficients", [])
                 if c["name"] == "start_level"), {"error": adjust["start_model"].get("error")})
    return {"observers": observers, "wall_s": wall_s, "mean_level": adjust["mean_level"],
            "mean_level_ci": adjust["mean_level_ci"], "pull": pull,
            "covered": covered, "runs": len(stored), "pooled": detect["pooled"],
            "top_rad": amplitudes[-1]}


def measured_block(adjust: dict, quest: dict, misspecified: dict, http: dict,
                   wall_s: float) -> str:
    pull = http["pull"]
    pooled = http["pooled"]
    lines = [
        BEGIN,
        f"Measured by `python -m research.validate_psychophysics` on "
        f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC ({wall_s:.0f} s in all).",
        "",
        "| check | result | target |",
        "|---|---|---|",
        f"| `adjust`: {adjust['of']} studies of 30 observers, 41 levels, the mean's 95% t CI "
        f"covers the true mean preferred level 20 | **{adjust['covered']} of {adjust['of']}** "
        f"(median CI width {adjust['median_width']:.2f} levels) | 90 to 99 |",
        f"| QUEST+, {TRIALS} trials, {quest['of']} observers: the 95% credible interval holds "
        f"the true threshold | **{quest['covered']} of {quest['of']}** (median estimate / "
        f"truth {quest['median_ratio']:.2f}, median interval {quest['median_ci_width_rad']:.3f}"
        f" rad) | at least 90% |",
        f"| the same, observers' slope half and lapse double QUEST+'s | **{misspecified['covered']}"
        f" of {misspecified['of']}** (median estimate / truth "
        f"{misspecified['median_ratio']:.2f}) | at least 80% |",
        f"| HTTP study ({http['observers']} observers, {http['wall_s']:.0f} s): mean final "
        f"level (truth 20: the random starts pull both ways) | {http['mean_level']:.2f} "
        f"[{http['mean_level_ci'][0]:.2f}, {http['mean_level_ci'][1]:.2f}] | |",
        "| HTTP study: the mixed model's start_level slope (truth 0.3) | "
        + (f"{pull['estimate']:.3f} [{pull['ci'][0]:.3f}, {pull['ci'][1]:.3f}]"
           if "estimate" in pull else f"not fitted: {pull['error']}") + " | |",
        f"| HTTP study: the stored QUEST+ intervals hold the observers' thresholds | "
        f"{http['covered']} of {http['runs']} | |",
        f"| HTTP study: the pooled ML threshold (population median "
        f"{THRESHOLD_RAD * http['top_rad']:.3f} rad) | "
        + (f"{pooled['threshold_rad_p2p']:.3f} rad [{pooled['threshold_ci_rad_p2p'][0]:.3f}, "
           f"{pooled['threshold_ci_rad_p2p'][1]:.3f}]" if "threshold_rad_p2p" in pooled
           else pooled.get("error", "")) + " | |",
        "",
        "The targets are binomial: 100 studies whose intervals cover at the nominal 95% land "
        "between 90 and 99 covered 95% of the time. The pooled fit describes everyone's answers "
        "together: with thresholds varying between observers its curve is shallower and its "
        "threshold need not be the median observer's; the per-participant thresholds are the "
        "measure of individual sensitivity.",
        END,
    ]
    return "\n".join(lines)


def write_docs(block: str, path: Path) -> None:
    text = path.read_text()
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        text = head + block + rest.split(END, 1)[1]
    else:
        text = text.rstrip("\n") + "\n\n### Adjustment and detection, measured\n\n" + block + "\n"
    path.write_text(text)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="validate_psychophysics")
    parser.add_argument("--studies", type=int, default=100)
    parser.add_argument("--observers", type=int, default=50)
    parser.add_argument("--http-observers", type=int, default=30)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--docs", type=Path, default=DOCS)
    args = parser.parse_args(list(argv) if argv is not None else [])
    os.environ.setdefault("MUJOCO_GL", "egl")
    started = time.perf_counter()
    adjust = adjust_coverage(args.studies, 30, args.seed)
    print(f"adjust: {adjust}", flush=True)
    quest = quest_coverage(args.observers, args.seed, 1.0, 1.0)
    print(f"QUEST+: {quest}", flush=True)
    misspecified = quest_coverage(args.observers, args.seed + 1, 0.5, 2.0)
    print(f"QUEST+ misspecified: {misspecified}", flush=True)
    with tempfile.TemporaryDirectory(prefix="stridelab-ladder-") as tmp:
        http = http_study(args.http_observers, args.seed, Path(tmp))
    print(f"HTTP: {http}", flush=True)
    write_docs(measured_block(adjust, quest, misspecified, http, time.perf_counter() - started),
               args.docs)
    ok = (90 <= adjust["covered"] <= 99 and quest["covered"] >= 0.9 * quest["of"]
          and misspecified["covered"] >= 0.8 * misspecified["of"])
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
