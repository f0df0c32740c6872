"""The simulated pilot of a study: simulated observers take the study on a local server through
the real HTTP flow (run 0, on a fresh SQLite database of its own, so no real data is touched),
its export is checked against the answers they gave, and further runs call the same assignment
and ordering code directly (`app.pilot.direct`). Every run is analysed with the study's planned
model; over the runs, the share that finds each effect (p < 0.05) is the design's power.

The observers' effects are in levels, so the pilot fits the planned model on `chosen_level`
whatever the study's `analysis.outcome` (it says so in its report)."""

from __future__ import annotations

import math
import secrets
import tempfile
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import httpx
import numpy as np
from sqlalchemy import select

from app.analysis import planned_model, within
from app.analysis.psychophysics import psychophysics
from app.analysis.responses import response_rows
from app.analysis.stats import StatsError
from app.analysis.study_report import factor_order, presentations, usable_rows
from app.analysis.task_scales import task_scales
from app.analysis.trials import trial_rows
from app.auth import create_admin
from app.config import Settings, load_settings
from app.db import make_engine, make_sessionmaker, session_scope
from app.experiments import ExperimentServiceError, get_experiment
from app.experiments.studies import open_study
from app.experiments.study_file import Study
from app.migrate import upgrade
from app.models import Participant, Stimulus, Trial, TrialStimulus
from app.participation.assignment import seeded_tokens
from app.pilot.direct import SetInfo, participant_rng, simulate_run
from app.pilot.http_flow import ShownTrial, run_participant
from app.pilot.latent import LatentObserver, LatentSpec, draw_latent
from app.pilot.observers import Observer, ObserverSpec, draw_observer
from app.pilot.power import binomial_interval, paired_power
from app.pilot.psychophysics import (
    LadderObserver,
    LadderSpec,
    adjust_study,
    draw_ladder_observer,
    ladder_text,
)
from app.pilot.tasks import score_run, task_pilot
from app.stimuli.service import SetImportError, import_set

ALPHA = 0.05
Progress = Callable[[str], None]


class PilotError(ValueError):
    """A pilot that cannot run as asked; the message names the option or the study key."""


@dataclass(frozen=True)
class PilotConfig:
    participants: int
    observer: ObserverSpec
    runs: int = 1
    seed: int = 0
    # Latent-curve observers (comparison and rating tasks): when set, they take the study and
    # the pilot scores the naturalness scales instead of the planned model.
    latent: LatentSpec | None = None
    resamples: int = 1000
    # Ladder observers (adjust and detect tasks): when set, they take the study and the pilot
    # scores the adjustment mean and the detection thresholds against their truth.
    ladder: LadderSpec | None = None

    def validated(self) -> PilotConfig:
        if isinstance(self.participants, bool) or not 2 <= self.participants <= 100_000:
            raise PilotError(f"participants: from 2 to 100000, got {self.participants!r}")
        if isinstance(self.runs, bool) or not 1 <= self.runs <= 100_000:
            raise PilotError(f"runs: from 1 to 100000, got {self.runs!r}")
        if isinstance(self.seed, bool) or self.seed < 0:
            raise PilotError(f"seed: an integer >= 0, got {self.seed!r}")
        if not 100 <= self.resamples <= 10_000:
            raise PilotError(f"resamples: from 100 to 10000, got {self.resamples!r}")
        return self


class LocalServer:
    """The app under uvicorn in a thread on a loopback port."""

    def __init__(self, app: Any) -> None:
        import socket

        import uvicorn

        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            self.port = int(sock.getsockname()[1])
        self.url = f"http://127.0.0.1:{self.port}"
        self.server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=self.port,
                                                    log_level="warning"))
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self) -> LocalServer:
        self.thread.start()
        deadline = time.monotonic() + 30
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise PilotError("the local server did not start")
            time.sleep(0.02)
        return self

    def __exit__(self, *exc: object) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=10)


def levels_lookup(factory: Any) -> Callable[[str, int], ShownTrial]:
    def levels_of(token: str, index: int) -> ShownTrial:
        with factory() as session:
            participant = session.scalar(select(Participant).where(Participant.token == token))
            trial = session.scalar(select(Trial).where(Trial.participant_id == participant.id,
                                                       Trial.index == index))
            shown = session.execute(
                select(TrialStimulus.position, Stimulus.level, Stimulus.is_catch)
                .join(Stimulus, Stimulus.id == TrialStimulus.stimulus_id)
                .where(TrialStimulus.trial_id == trial.id).order_by(TrialStimulus.position)
            ).all()
            n_levels = sum(1 for _p, _lv, c in shown if not c)
            return ShownTrial(kind=trial.kind, catch_kind=trial.catch_kind,
                              set_name=trial.set_name or "", block=trial.block or "",
                              levels=[int(lv) for _p, lv, _c in shown],
                              is_catch=[bool(c) for _p, _lv, c in shown],
                              catch_position=trial.catch_position, n_levels=n_levels,
                              design=trial.design)
    return levels_of


def set_infos(session: Any, set_ids: Mapping[str, str]) -> dict[str, SetInfo]:
    out: dict[str, SetInfo] = {}
    for set_id in set(set_ids.values()):
        stimuli = list(session.scalars(select(Stimulus).where(Stimulus.set_id == set_id)
                                       .order_by(Stimulus.is_catch, Stimulus.level)))
        levels = [s for s in stimuli if not s.is_catch]
        out[set_id] = SetInfo(tuple(float(s.amplitude_rad_p2p or 0.0) for s in levels),
                              any(s.is_catch for s in stimuli))
    return out


def http_run(study: Study, set_folders: Mapping[str, Path], media_dir: Path,
             config: PilotConfig, workdir: Path, progress: Progress
             ) -> tuple[dict[str, Any], dict[str, SetInfo], list[dict[str, Any]], dict[str, Any]]:
    """Run 0 through HTTP. Returns (plan, set infos, the exported rows, the export check)."""
    from app.main import create_app

    settings: Settings = load_settings(
        env="development", database_url=f"sqlite:///{workdir / 'pilot.sqlite3'}",
        media_dir=media_dir, var_dir=workdir / "var", secret_key=secrets.token_urlsafe(40),
        base_url="http://127.0.0.1")
    engine = make_engine(settings)
    upgrade(engine)
    factory = make_sessionmaker(engine)
    try:
        for session in session_scope(factory):
            set_ids = {name: import_set(session, folder, media_dir).set_id
                       for name, folder in set_folders.items()}
            admin = create_admin(session, "pilot", secrets.token_urlsafe(24))
            experiment = open_study(session, admin, study, set_ids)
            plan = dict(experiment.study or {})
            infos = set_infos(session, set_ids)
    except (SetImportError, ExperimentServiceError) as exc:
        engine.dispose()
        raise PilotError(f"the study cannot be opened: {exc}") from None
    app = create_app(settings)
    answers: list[list[Any]] = []
    levels_of = levels_lookup(factory)
    amplitudes = {name: list(infos[sid].amplitudes_rad) for name, sid in set_ids.items()}
    thresholds: dict[str, float] = {}
    started = time.perf_counter()
    # Seeded tokens: a participant's shown order and trials follow from the token, so the
    # HTTP run repeats exactly for the same seed (its statistics are then checkable).
    with seeded_tokens(config.seed), LocalServer(app) as server, \
            httpx.Client(base_url=server.url, timeout=30) as client:
        for i in range(config.participants):
            client.cookies.clear()
            rng = participant_rng(config.seed, 0, i)
            observer: Observer | LatentObserver | LadderObserver
            if config.ladder is not None:
                observer = draw_ladder_observer(config.ladder, rng)
                thresholds[f"P{i + 1:04d}"] = observer.detector.threshold_rad
            elif config.latent is not None:
                observer = draw_latent(config.latent, rng)
            else:
                observer = draw_observer(config.observer, rng)
            answers.append(run_participant(client, study.slug, f"pilot{i + 1:05d}", observer,
                                           rng, levels_of, amplitudes.__getitem__))
            if (i + 1) % max(1, config.participants // 10) == 0:
                progress(f"  HTTP run: {i + 1}/{config.participants} participants")
    wall_s = time.perf_counter() - started
    with factory() as session:
        experiment = get_experiment(session, study.slug)
        rows = list(trial_rows(session, experiment))
        # A trial's answer row (an adjustment's moves come before it and are not answers).
        answered = {(r["participant"], r["trial_index"]): r
                    for r in response_rows(session, experiment) if r["kind"] != "move"}
        scales = (task_scales(session, experiment, seed=config.seed,
                              resamples=config.resamples)
                  if config.latent is not None else None)
        ladders = psychophysics(session, experiment) if config.ladder is not None else None
    app.state.engine.dispose()
    engine.dispose()
    given = [(f"P{i + 1:04d}", a.trial_index, a.position, a.level)
             for i, per in enumerate(answers) for a in per]

    def exported_answer(r: Mapping[str, Any]) -> tuple[Any, ...]:
        if r["chosen_position"] is not None:
            return (r["participant"], r["trial_index"], r["chosen_position"], r["chosen_level"])
        # A comparison or rating trial: its (first) response's position and level.
        resp = answered.get((r["participant"], r["trial_index"]))
        if resp is None:
            return (r["participant"], r["trial_index"], None, None)
        return (r["participant"], r["trial_index"], int(resp["positions"].split()[0]),
                int(resp["levels"].split()[0]))

    exported = [exported_answer(r) for r in rows]
    check = {"rows": len(rows), "answers": len(given), "matches": given == exported,
             "mismatches": [list(map(list, pair)) for pair in zip(given, exported, strict=False)
                            if pair[0] != pair[1]][:5],
             "wall_s": round(wall_s, 2)}
    if scales is not None:
        check["scales"] = scales
    if ladders is not None:
        check["psychophysics"] = ladders
        check["true_thresholds_rad"] = thresholds
    return plan, infos, rows, check


def true_contrasts(plan: Mapping[str, Any], spec: ObserverSpec, fixed: Sequence[str]
                   ) -> dict[str, float]:
    """The planned model's coefficients the observers imply: each non-reference level of a
    factor in `fixed`, as its effect minus the reference's; trial_index 0."""
    order = factor_order(plan)
    out: dict[str, float] = {}
    for factor in ("set", "block"):
        if factor not in fixed or len(order[factor]) < 2:
            continue
        reference = order[factor][0]
        for level in order[factor][1:]:
            out[f"{factor}[{level}]"] = (spec.effects.get((factor, level), 0.0)
                                         - spec.effects.get((factor, reference), 0.0))
    if "trial_index" in fixed:
        out["trial_index"] = 0.0
    return out


def analyse_run(rows: Sequence[Mapping[str, Any]], plan: Mapping[str, Any], fixed: Sequence[str]
                ) -> dict[str, Any]:
    """One run: the planned model's coefficients and the paired t-test of each pair of sets
    (first presentations)."""
    used = usable_rows(rows)
    order = factor_order(plan)
    out: dict[str, Any] = {"participants": len({r["participant"] for r in used})}
    try:
        fit = planned_model.fit_mixed(used, "chosen_level", fixed, order)
        out["coefficients"] = {c.name: {"estimate": c.estimate, "ci": c.ci, "p": c.p}
                               for c in fit.coefficients}
        out["random_intercept_variance"] = fit.random_intercept_variance
        out["residual_variance"] = fit.residual_variance
    except StatsError as exc:
        out["error"] = str(exc)
    shown = presentations(used, "chosen_level")
    paired: dict[str, float] = {}
    names = order["set"]
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            both = sorted(set(shown.get(a, {})) & set(shown.get(b, {})))
            try:
                res = within.paired_comparison([shown[a][p][0] for p in both],
                                               [shown[b][p][0] for p in both])
                paired[f"{a}|{b}"] = res.p_t
            except StatsError:
                paired[f"{a}|{b}"] = math.nan
    out["paired_p"] = paired
    return out


def _once_each(plan: Mapping[str, Any]) -> list[str] | None:
    """The two sets when the design shows exactly two sets once each (within participants)."""
    trials = [t for b in plan["blocks"] if not b.get("between") for t in b["trials"]]
    if len(trials) == 2 and len(set(trials)) == 2 and all(not b.get("between")
                                                          for b in plan["blocks"]):
        return trials
    return None


def summarise(runs: Sequence[Mapping[str, Any]], truth: Mapping[str, float],
              plan: Mapping[str, Any], spec: ObserverSpec, infos: Mapping[str, SetInfo]
              ) -> dict[str, Any]:
    fitted = [r for r in runs if "coefficients" in r]
    effects = []
    for name, true in truth.items():
        est = [r["coefficients"][name] for r in fitted if name in r["coefficients"]]
        if not est:
            continue
        significant = sum(e["p"] < ALPHA for e in est)
        covered = sum(e["ci"][0] <= true <= e["ci"][1] for e in est)
        effects.append({
            "term": name, "true": true, "runs": len(est),
            "mean_estimate": float(np.mean([e["estimate"] for e in est])),
            "first_run": est[0],
            "significant": significant, "share_significant": significant / len(est),
            "ci_covers_truth": covered,
            "kind": "power" if true != 0 else "false-positive rate",
        })
    out: dict[str, Any] = {"effects": effects, "runs_fitted": len(fitted), "runs": len(runs),
                           "failed_fits": [r["error"] for r in runs if "error" in r][:3]}
    pair = _once_each(plan)
    if pair is not None:
        a, b = pair
        set_id = plan["sets"][a]
        analytic = paired_power(
            mean=spec.mean, effect_a=spec.effect_of(a, ""), effect_b=spec.effect_of(b, ""),
            between_sd=spec.between_sd, within_sd=spec.within_sd,
            n_levels=infos[set_id].n_levels, n=int(np.median([r["participants"] for r in runs])),
            alpha=ALPHA)
        ps = [r["paired_p"].get(f"{a}|{b}", math.nan) for r in runs]
        hits = sum(p < ALPHA for p in ps if math.isfinite(p))
        lo, hi = binomial_interval(analytic.power, len(runs))
        term = f"set[{b}]"
        cis = [r["coefficients"][term]["ci"] for r in fitted if term in r["coefficients"]]
        out["paired_power"] = {
            "a": a, "b": b, "analytic": analytic.power, "analytic_continuous":
            analytic.continuous_power, "d_z": analytic.d_z, "n": analytic.n,
            # Rounding and clipping shrink the latent effect on the observed 0..N-1 scale.
            "expected_difference": analytic.mean_difference,
            "ci_covers_expected_difference": sum(lo <= analytic.mean_difference <= hi
                                                 for lo, hi in cis),
            "simulated_paired_t": hits / len(runs), "simulated_paired_t_hits": hits,
            "binomial_95_interval": [lo, hi], "within_interval": lo <= hits <= hi,
        }
    return out


def run_pilot(study: Study, set_folders: Mapping[str, Path], media_dir: Path,
              config: PilotConfig, progress: Progress = lambda _m: None) -> dict[str, Any]:
    """The whole pilot; a dict the CLI prints (or writes as JSON)."""
    config = config.validated()
    missing = [s.name for s in study.sets if s.name not in set_folders]
    if missing:
        raise PilotError(f"sets: no built set for {', '.join(missing)}")
    fixed = list(study.analysis.get("fixed", ["set"]))
    with tempfile.TemporaryDirectory(prefix="stridelab-pilot-") as tmp:
        plan, infos, rows, check = http_run(study, set_folders, media_dir, config, Path(tmp),
                                            progress)
    if config.latent is not None:
        return _latent_pilot(study, config, plan, infos, check, progress)
    if config.ladder is not None:
        return _ladder_pilot(study, config, plan, infos, check)
    truth = true_contrasts(plan, config.observer, fixed)
    runs = [analyse_run(rows, plan, fixed)]
    started = time.perf_counter()
    for run in range(1, config.runs):
        simulated = simulate_run(plan, infos, config.observer, config.participants,
                                 seed=config.seed, run=run)
        runs.append(analyse_run(simulated, plan, fixed))
        if (run + 1) % max(1, config.runs // 10) == 0:
            progress(f"  direct runs: {run + 1}/{config.runs}")
    return {
        "study": study.slug, "observer": config.observer.text(),
        "participants": config.participants, "runs": config.runs, "seed": config.seed,
        "outcome_note": ("the observers' effects are in levels: the pilot fits chosen_level"
                         if study.analysis.get("outcome") != "chosen_level" else None),
        "fixed": fixed,
        "sets": {name: {"set_id": plan["sets"][name],
                        "levels": infos[plan["sets"][name]].n_levels} for name in plan["sets"]},
        "export_check": check,
        "direct_runs_wall_s": round(time.perf_counter() - started, 2),
        **summarise(runs, truth, plan, config.observer, infos),
    }


def _latent_pilot(study: Study, config: PilotConfig, plan: Mapping[str, Any],
                  infos: Mapping[str, SetInfo], check: dict[str, Any], progress: Progress
                  ) -> dict[str, Any]:
    """Run 0's scales (through HTTP) scored against the observers' true curve; then the direct
    runs' Spearman and best-level coverage."""
    assert config.latent is not None
    scales = check.pop("scales")
    n_levels = {sid: info.n_levels for sid, info in infos.items()}
    sets = {name: {"set_id": sid, "n_levels": infos[sid].n_levels,
                   "amplitudes_rad_p2p": list(infos[sid].amplitudes_rad)}
            for name, sid in plan["sets"].items()}
    started = time.perf_counter()
    direct = (task_pilot(plan, n_levels, config.latent, config.participants,
                         runs=config.runs - 1, seed=config.seed, resamples=config.resamples,
                         sets=sets) if config.runs > 1 else None)
    progress(f"  direct runs: {config.runs - 1} in {time.perf_counter() - started:.0f} s")
    spec = config.latent
    return {
        "study": study.slug, "observer": (f"latent:mean={spec.mean:g},between_sd="
                                          f"{spec.between_sd:g},width={spec.width:g},"
                                          f"within_sd={spec.within_sd:g}"),
        "participants": config.participants, "runs": config.runs, "seed": config.seed,
        "export_check": check,
        "http_run": {"scales": score_run(scales, spec),
                     "agreement": [{"set": s["set"], **a} for s in scales["sets"]
                                   for a in s["agreement"]]},
        "direct_runs": direct,
        "direct_runs_wall_s": round(time.perf_counter() - started, 2),
    }


def _ladder_pilot(study: Study, config: PilotConfig, plan: Mapping[str, Any],
                  infos: Mapping[str, SetInfo], check: dict[str, Any]) -> dict[str, Any]:
    """Run 1's adjustment means and detection thresholds (through HTTP) against the observers'
    truth; runs 2..R of each adjust set by direct calls (the CI's coverage of the true mean)."""
    spec = config.ladder
    assert spec is not None
    report = check.pop("psychophysics")
    truth = check.pop("true_thresholds_rad")
    adjust = []
    for a in report["adjust"]:
        lo, hi = a["mean_level_ci"]
        n_levels = int(a["n_levels"])
        covered = []
        for run in range(1, config.runs):
            rng = participant_rng(config.seed, run, 0)
            _m, (rlo, rhi) = adjust_study(config.participants, n_levels, spec.mean_level,
                                          spec.between_sd, spec.within_sd, rng)
            covered.append(rlo <= spec.mean_level <= rhi)
        pull = next((c for c in a["start_model"].get("coefficients", [])
                     if c["name"] == "start_level"), None)
        adjust.append({"set": a["set"], "mean_level": a["mean_level"], "ci": [lo, hi],
                       "covers": lo <= spec.mean_level <= hi, "start_pull": pull,
                       "direct_covered": sum(covered), "direct_runs": len(covered)})
    detect = []
    for d in report["detect"]:
        stored = [(p["participant"], p["run"]) for p in d["participants"] if p["run"]]
        with_ci = [(who, r) for who, r in stored if r["threshold_ci_rad_p2p"] is not None]
        covered = sum(r["threshold_ci_rad_p2p"][0] <= truth[who] <= r["threshold_ci_rad_p2p"][1]
                      for who, r in with_ci if who in truth)
        detect.append({"block": d["block"], "set": d["set"], "method": d["method"],
                       "runs": len(stored), "with_interval": len(with_ci), "covered": covered,
                       "pooled": d["pooled"]})
    return {"study": study.slug, "observer": ladder_text(spec),
            "participants": config.participants, "runs": config.runs, "seed": config.seed,
            "export_check": check, "adjust": adjust, "detect": detect}


def with_size(request: Any, size: tuple[int, int] | None) -> Any:
    """A set request at the pilot's size (the observers answer from levels, not pixels)."""
    return request if size is None else replace(request, width=size[0], height=size[1])
