"""Opening a study from its study file: the experiment with its texts and recruitment settings,
one condition row per distinct set (so the dashboard and the frozen version list them), and the
resolved plan participants are enrolled from (`Experiment.study`)."""

from __future__ import annotations

import difflib
import re
from typing import Any

import tomli_w
from sqlalchemy.orm import Session

from app.experiments.orders import design
from app.experiments.schemas import (
    ConditionInput,
    ExperimentInput,
    ExperimentServiceError,
    TextsInput,
)
from app.experiments.service import (
    add_condition,
    conditions_of,
    create_experiment,
    get_experiment,
    open_experiment,
)
from app.experiments.study_file import NAME, Study
from app.models import AdminUser, Experiment, StimulusSet

PLAN_SCHEMA = "stridelab.study-plan/1"


def study_plan(study: Study, set_ids: dict[str, str],
               with_catch: set[str] | frozenset[str] = frozenset()) -> dict[str, Any]:
    """The study as participants are enrolled from it: every block with its trials' set ids and
    order table, the catch trials, the time limit and the texts of the break and end pages.
    `with_catch`: the set ids with a catch clip (a generated catch trial's source needs one)."""
    missing = [s.name for s in study.sets if s.name not in set_ids]
    if missing:
        raise ExperimentServiceError(f"sets: no stimulus set for {', '.join(missing)}")
    for i, c in enumerate(study.catch):
        if c.kind == "generated" and set_ids[str(c.source)] not in with_catch:
            raise ExperimentServiceError(
                f"catch[{i}].source: set {c.source} ({set_ids[str(c.source)]}) has no catch clip; "
                "build it with `stridelab precompute ... --catch` (or give it by its request: "
                "`stridelab study open` adds the clip)")
    return {
        "schema": PLAN_SCHEMA,
        "language": study.language,
        "blocks": [
            {
                "name": b.name,
                "task": b.task,
                "trials": list(b.trials),
                "set_ids": [set_ids[name] for name in b.trials],
                "order": b.order,
                "between": b.between,
                # A between block's rows are its single trials: least-filled, one per participant.
                "rows": ([[slot] for slot in range(len(b.trials))] if b.between
                         else design(b.order, len(b.trials))),
                "display_order": b.display_order,
                "break_after": b.break_after,
                # The task's own keys (docs/tasks.md); pick_one ignores them.
                "schedule": b.schedule,
                "pairs_per_participant": b.pairs_per_participant,
                "rank": b.rank,
                "scale_points": b.scale_points,
                "labels": list(b.labels),
                "per_screen": b.per_screen,
                "start": b.start,
                "confirm_after_s": b.confirm_after_s,
                "method": b.method,
                "trials_per_run": b.trials_per_run,
                "family": b.family,
                "slope": b.slope,
                "lapse": b.lapse,
                "rule": b.rule,
            }
            for b in study.blocks
        ],
        "catch": [{"kind": c.kind, "every": c.every, "source": c.source} for c in study.catch],
        "sets": dict(sorted(set_ids.items())),
        "time_limit_min": int(study.recruitment["time_limit_min"]),
        "target_participants": int(study.recruitment["target_participants"]),
        "max_failed_catch": study.max_failed_catch,
        "max_sync_drift_s": study.max_sync_drift_s,
        "texts": {"break": study.texts["break"], "end": study.texts["end"]},
        "translations": {lang: {"break": t["break"], "end": t["end"]}
                         for lang, t in sorted(study.translations.items())},
        "analysis": dict(study.analysis),
    }


def open_study(session: Session, admin: AdminUser, study: Study, set_ids: dict[str, str]
               ) -> Experiment:
    """Create the study's experiment from its file, with its sets (already imported), and open
    it at a frozen version. ExperimentServiceError names what is wrong."""
    with_catch = {sid for sid in set(set_ids.values())
                  if (s := session.get(StimulusSet, sid)) is not None
                  and (s.manifest or {}).get("catch")}
    plan = study_plan(study, set_ids, with_catch)
    _check_ladders(session, study, set_ids)
    if get_experiment(session, study.slug) is not None:
        raise ExperimentServiceError(f"slug: an experiment {study.slug!r} exists already")
    first = study.blocks[0]
    settings = ExperimentInput(
        title=study.title or study.slug,
        slug=study.slug,
        consent_text=study.texts["consent"],
        instructions_text=study.texts["instructions"],
        design="pick_one",
        display_order=first.display_order,
        assignment_timeout_min=int(study.recruitment["time_limit_min"]),
        completion_code=study.recruitment["completion_code"],
        redirect_url=study.recruitment["redirect_url"],
        exclusion_rules=study.exclusions,
        display_width_px=int(study.display["width_px"]),
        display_height_px=int(study.display["height_px"]),
        device_gate=bool(study.display["device_gate"]),
        language=study.language,
        browser_language=bool(study.browser_language),
        translations={lang: TextsInput(title=t["title"], consent_text=t["consent"],
                                       instructions_text=t["instructions"])
                      for lang, t in study.translations.items()},
    )
    experiment = create_experiment(session, admin, settings)
    experiment.study_text = study.text
    experiment.study = plan
    target = int(study.recruitment["target_participants"])
    names_of: dict[str, list[str]] = {}
    for name, set_id in sorted(set_ids.items()):
        names_of.setdefault(set_id, []).append(name)
    for set_id, names in names_of.items():
        label = ", ".join(names)[:120]
        add_condition(session, admin, experiment,
                      ConditionInput(stimulus_set_id=set_id, label=label, target_n=target))
    open_experiment(session, admin, experiment)
    session.flush()
    return experiment


# The fewest levels a task's set needs: detect a ladder of at least 3 levels above level 0.
MIN_LEVELS = {"adjust": 2, "detect": 4}


def _check_ladders(session: Session, study: Study, set_ids: dict[str, str]) -> None:
    """A study's adjust and detect sets have enough levels; a detect set's amplitudes rise from
    0 (QUEST+ and the staircases need an ordered ladder above its level 0)."""
    def levels_of(name: str) -> list[dict[str, Any]]:
        manifest = session.get_one(StimulusSet, set_ids[name]).manifest or {}
        return sorted(manifest.get("levels", []), key=lambda lv: int(lv["level"]))

    for i, b in enumerate(study.blocks):
        need = MIN_LEVELS.get(b.task)
        if need is None:
            continue
        for name in b.trials:
            levels = levels_of(name)
            if len(levels) < need:
                raise ExperimentServiceError(
                    f"blocks[{i}].trials: task {b.task} needs a set of at least {need} levels; "
                    f"{name} has {len(levels)}")
            amplitudes = [float(lv["amplitude_rad_p2p"]) for lv in levels]
            if b.task == "detect" and (amplitudes[0] != 0.0 or any(
                    hi <= lo for lo, hi in zip(amplitudes, amplitudes[1:], strict=False))):
                raise ExperimentServiceError(
                    f"blocks[{i}].trials: detect needs level 0 at amplitude 0 and each level "
                    f"above it larger; {name} has {amplitudes}")


def study_set_ids(session: Session, study: Study) -> dict[str, str]:
    """The set ids of a study whose sets are all given by id and imported; ExperimentServiceError
    names a set given by its request (built by `stridelab study open`) or not imported."""
    ids: dict[str, str] = {}
    for i, s in enumerate(study.sets):
        if s.set_id is None:
            raise ExperimentServiceError(
                f"sets[{i}].request: {s.name} must be built first; open a study with requests "
                "through `stridelab study open`, or give the built set's id")
        if session.get(StimulusSet, s.set_id) is None:
            raise ExperimentServiceError(f"sets[{i}].set: no imported stimulus set {s.set_id!r}")
        ids[s.name] = s.set_id
    return ids


def study_diff(experiment: Experiment, text: str) -> str:
    """A unified diff from the running version's study file to `text` (empty when equal)."""
    old = (experiment.study_text or "").splitlines(keepends=True)
    new = text.splitlines(keepends=True)
    return "".join(difflib.unified_diff(old, new, f"{experiment.slug} (running)", "proposed"))


def study_file_of(session: Session, experiment: Experiment) -> str:
    """The experiment's study file: the one it was opened from, or for a single-trial experiment
    one written from its settings, a between block over its active conditions (opening it makes
    a study experiment that assigns the sets the same way)."""
    if experiment.study_text is not None:
        return experiment.study_text
    conditions = [c for c in conditions_of(session, experiment) if c.active]
    names: list[str] = []
    for i, c in enumerate(conditions):
        label = re.sub(r"[^a-z0-9_-]+", "-", (c.label or "").lower()).strip("-_")[:50]
        name = label if label and NAME.match(label) and label not in names else f"set-{i + 1}"
        names.append(name)
    targets = ", ".join(f"{n}: {c.target_n}" for n, c in zip(names, conditions, strict=True))
    doc: dict[str, Any] = {
        "slug": experiment.slug,
        "title": experiment.title,
        "language": experiment.language,
        "texts": {"consent": experiment.consent_text,
                  "instructions": experiment.instructions_text},
        "display": {"width_px": experiment.display_width_px,
                    "height_px": experiment.display_height_px,
                    "device_gate": experiment.device_gate},
        "recruitment": {
            "target_participants": max(1, sum(c.target_n for c in conditions)),
            "completion_code": experiment.completion_code,
            "redirect_url": experiment.redirect_url,
            "time_limit_min": experiment.assignment_timeout_min,
        },
        "sets": [{"name": n, "set": c.stimulus_set_id}
                 for n, c in zip(names, conditions, strict=True)],
        "blocks": [{"name": "main", "task": experiment.design, "trials": names,
                    "between": True, "display_order": experiment.display_order}],
        "exclusions": {k: v for k, v in (experiment.exclusion_rules or {}).items()
                       if v is not None},
    }
    if experiment.browser_language:
        doc["browser_language"] = True
    if experiment.translations:
        doc["translations"] = {
            lang: {"title": t.get("title", ""), "consent": t.get("consent_text", ""),
                   "instructions": t.get("instructions_text", "")}
            for lang, t in sorted(experiment.translations.items())}
    header = (f"# The single-trial experiment {experiment.slug!r} (version "
              f"{experiment.current_version}) as a study file of one between block.\n"
              f"# Its conditions' targets were {targets or 'none'}; a study balances them "
              "equally.\n")
    if experiment.label_base:
        header += "# Its labels started at 1; a study's labels start at 0.\n"
    return header + tomli_w.dumps(doc)
