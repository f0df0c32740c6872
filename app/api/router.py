"""Researcher REST API under /api/v1 (bearer API tokens made in the dashboard), documented in
OpenAPI: experiments and versions, conditions, stimulus sets with manifests, participants,
choices and view events (JSON or CSV, streamed, filtered), the analysis (the dashboard's numbers),
comparisons, pooled rows, the codebook and the publication bundle."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from fastapi import APIRouter, Depends, HTTPException, Query, Request
from fastapi.responses import Response
from pydantic import BaseModel, Field
from sqlalchemy.orm import Session

from app import experiments as svc
from app.analysis import psychophysics, report, selection, stats, study_report, task_scales
from app.api import exports
from app.auth import require_api_user
from app.db import as_utc
from app.deps import SESSION
from app.models import AdminUser, Experiment, StimulusSet
from app.stimuli import service as stimuli

router = APIRouter(prefix="/api/v1", tags=["researcher"], dependencies=[Depends(require_api_user)])

ERRORS: dict[int | str, dict[str, Any]] = {
    401: {"description": "missing, invalid or revoked API token"},
    404: {"description": "no such experiment, condition or set"},
    422: {"description": "invalid parameter (the message names it)"},
}


def _experiment(session: Session, slug: str) -> Experiment:
    experiment = svc.get_experiment(session, slug)
    if experiment is None:
        raise HTTPException(status_code=404, detail=f"no experiment {slug!r}")
    return experiment


def _experiment_summary(e: Experiment) -> dict[str, Any]:
    return {
        "slug": e.slug,
        "title": e.title,
        "status": e.status,
        "design": e.design,
        "current_version": e.current_version,
        "created_at": exports.iso(e.created_at),
        "opened_at": exports.iso(e.opened_at),
        "closed_at": exports.iso(e.closed_at),
    }


def _service_call(fn, *args):  # noqa: ANN001, ANN202
    try:
        return fn(*args)
    except svc.ExperimentServiceError as exc:
        raise HTTPException(status_code=422, detail=svc.service_error_fields(exc)) from None


# --- experiments ---------------------------------------------------------------------------


@router.get("/experiments", responses=ERRORS)
def list_experiments(session: Session = SESSION) -> list[dict[str, Any]]:
    return [_experiment_summary(e) for e in svc.list_experiments(session)]


@router.post("/experiments", status_code=201, responses=ERRORS)
def create_experiment(
    data: svc.ExperimentInput,
    admin: AdminUser = Depends(require_api_user),
    session: Session = SESSION,
) -> dict[str, Any]:
    experiment = _service_call(svc.create_experiment, session, admin, data)
    return exports.experiment_document(session, experiment)


@router.get("/experiments/{slug}", responses=ERRORS)
def get_experiment(slug: str, session: Session = SESSION) -> dict[str, Any]:
    return exports.experiment_document(session, _experiment(session, slug))


@router.put("/experiments/{slug}", responses=ERRORS)
def update_experiment(
    slug: str,
    data: svc.ExperimentInput,
    admin: AdminUser = Depends(require_api_user),
    session: Session = SESSION,
) -> dict[str, Any]:
    """Replace the editable settings; once opened, a change makes a new version."""
    experiment = _experiment(session, slug)
    _service_call(svc.update_experiment, session, admin, experiment, data)
    return exports.experiment_document(session, experiment)


@router.get("/experiments/{slug}/versions", responses=ERRORS)
def list_versions(slug: str, session: Session = SESSION) -> list[dict[str, Any]]:
    return exports.experiment_document(session, _experiment(session, slug))["versions"]


@router.get("/experiments/{slug}/conditions", responses=ERRORS)
def list_conditions(slug: str, session: Session = SESSION) -> list[dict[str, Any]]:
    return svc.condition_dicts(session, _experiment(session, slug))


@router.post("/experiments/{slug}/conditions", status_code=201, responses=ERRORS)
def add_condition(
    slug: str,
    data: svc.ConditionInput,
    admin: AdminUser = Depends(require_api_user),
    session: Session = SESSION,
) -> list[dict[str, Any]]:
    experiment = _experiment(session, slug)
    _service_call(svc.add_condition, session, admin, experiment, data)
    return svc.condition_dicts(session, experiment)


class StatusChange(BaseModel):
    status: Literal["open", "closed"]


@router.post("/experiments/{slug}/status", responses=ERRORS)
def change_status(
    slug: str,
    body: StatusChange,
    admin: AdminUser = Depends(require_api_user),
    session: Session = SESSION,
) -> dict[str, Any]:
    experiment = _experiment(session, slug)
    fn = svc.open_experiment if body.status == "open" else svc.close_experiment
    _service_call(fn, session, admin, experiment)
    return _experiment_summary(experiment)


# --- stimulus sets -------------------------------------------------------------------------


def _set_summary(s: StimulusSet) -> dict[str, Any]:
    return {
        "id": s.id,
        "title": s.title,
        "source_kind": s.source_kind,
        "source_name": s.source_name,
        "noise_type": s.noise_type,
        "injection": s.injection,
        "seed": s.seed,
        "n_levels": s.n_levels,
        "reference_dof": s.reference_dof,
        "reference_nominal_p2p_rad": s.reference_nominal_p2p_rad,
        "maximum_rad_p2p": s.maximum_rad_p2p,
        "maximum_pct_p2p": s.maximum_pct_p2p,
        "imported_at": exports.iso(s.imported_at),
    }


@router.get("/stimulus-sets", responses=ERRORS)
def list_sets(session: Session = SESSION) -> list[dict[str, Any]]:
    return [_set_summary(s) for s in stimuli.list_sets(session, "id")]


@router.get("/stimulus-sets/{set_id}", responses=ERRORS)
def get_set(set_id: str, session: Session = SESSION) -> dict[str, Any]:
    s = stimuli.get_stimulus_set(session, set_id)
    if s is None:
        raise HTTPException(status_code=404, detail=f"no stimulus set {set_id!r}")
    return {**_set_summary(s), "manifest": s.manifest, "manifest_sha256": s.manifest_sha256}


# --- data ----------------------------------------------------------------------------------


def filters_dep(
    condition: int | None = Query(None, ge=1, le=2**31 - 1, description="only this condition id"),
    completed: bool | None = Query(None, description="true: only participants who chose"),
    excluded: bool | None = Query(None, description="true: only excluded; false: only included"),
    since: datetime | None = Query(None, description="arrived (events: stored) at or after, UTC"),
    until: datetime | None = Query(None, description="arrived (events: stored) before, UTC"),
) -> exports.Filters:
    if since and until and as_utc(since) >= as_utc(until):
        raise HTTPException(status_code=422, detail="since: must be earlier than until")
    return exports.Filters(condition, completed, excluded, since, until)


Format = Literal["json", "csv"]


@router.get("/experiments/{slug}/participants", responses=ERRORS)
def participants(
    request: Request,
    slug: str,
    format: Format = "json",  # noqa: A002
    filters: exports.Filters = Depends(filters_dep),
    session: Session = SESSION,
) -> Response:
    """One row per participant (see /codebook), whether or not they chose."""
    return exports.export_response(
        request.app, session, _experiment(session, slug), format, filters
    )


@router.get("/experiments/{slug}/choices", responses=ERRORS)
def choices(
    request: Request,
    slug: str,
    format: Format = "json",  # noqa: A002
    filters: exports.Filters = Depends(filters_dep),
    session: Session = SESSION,
) -> Response:
    """One row per participant who chose: ids, condition, set_id, level, amplitude, shown label,
    times, views, exclusion and reason, comment (see /codebook)."""
    if filters.completed is False:
        raise HTTPException(
            status_code=422,
            detail="completed: choices are completed; use /participants for the others",
        )
    filters = exports.Filters(
        filters.condition_id, True, filters.excluded, filters.since, filters.until
    )
    return exports.export_response(
        request.app, session, _experiment(session, slug), format, filters
    )


@router.get("/experiments/{slug}/events", responses=ERRORS)
def events(
    request: Request,
    slug: str,
    format: Format = "json",  # noqa: A002
    filters: exports.Filters = Depends(filters_dep),
    session: Session = SESSION,
) -> Response:
    """Every view event of the experiment's (non-preview) participants."""
    return exports.export_response(
        request.app, session, _experiment(session, slug), format, filters, kind="events"
    )


@router.get("/experiments/{slug}/responses", responses=ERRORS)
def responses(
    request: Request,
    slug: str,
    format: Format = "json",  # noqa: A002
    session: Session = SESSION,
) -> Response:
    """A study's comparison and rating answers, one row per pick, ranking or rating, with the
    stimuli offered and the trial's clock drift (see /codebook)."""
    experiment = _experiment(session, slug)
    if experiment.study is None:
        raise HTTPException(status_code=422, detail=(
            f"experiment {slug} was not opened from a study file: it has choices, not responses"))
    return exports.export_response(
        request.app, session, experiment, format, exports.Filters(), kind="responses")


@router.get("/experiments/{slug}/bundle", responses=ERRORS, response_class=Response)
def bundle(request: Request, slug: str, session: Session = SESSION) -> Response:
    """The publication bundle (zip): choices, events, manifests, experiment versions, analysis,
    codebook, versions."""
    return exports.export_response(
        request.app, session, _experiment(session, slug), "zip", exports.Filters()
    )


@router.get("/codebook")
def codebook() -> dict[str, Any]:
    return exports.codebook()


class DataRequest(BaseModel):
    prolific_pid: str = Field(min_length=1, max_length=64)


@router.post("/data-requests", responses=ERRORS)
def delete_participant_data(
    body: DataRequest,
    admin: AdminUser = Depends(require_api_user),
    session: Session = SESSION,
) -> dict[str, int]:
    """Delete every record with this Prolific PID (a data-protection request); logged."""
    n = _service_call(svc.delete_participant_data, session, admin, body.prolific_pid)
    return {"deleted_participants": n}


# --- analysis ------------------------------------------------------------------------------


@router.get("/experiments/{slug}/analysis", responses=ERRORS)
def analysis(
    slug: str,
    bootstrap_seed: int = Query(report.DEFAULT_BOOTSTRAP_SEED, ge=0),
    half_width: float | None = Query(
        None, ge=stats.MIN_HALF_WIDTH_LEVELS, le=100,
        description=f"planner: CI half-width in levels (at least {stats.MIN_HALF_WIDTH_LEVELS})",
    ),
    session: Session = SESSION,
) -> dict[str, Any]:
    """The results page's numbers: Table 2 per condition and pooled, amplitudes, histogram
    counts, funnel, exclusions, distribution checks, comparisons, planner."""
    experiment = _experiment(session, slug)
    try:
        return report.experiment_report(
            session, experiment, bootstrap_seed, planner_half_width=half_width
        )
    except (report.AnalysisError, ValueError) as exc:
        raise HTTPException(status_code=422, detail=str(exc)) from None


@router.get("/experiments/{slug}/study-analysis", responses=ERRORS)
def study_analysis(slug: str, session: Session = SESSION) -> dict[str, Any]:
    """A study's analysis: per set n, mean, SD and CI; within-subject pairs (paired t, Wilcoxon,
    d_z), Friedman per block, test-retest consistency, and the planned mixed model with its
    ordinal alternative (as `stridelab analyze --study FILE --json`). 422 for an experiment that
    was not opened from a study file."""
    experiment = _experiment(session, slug)
    try:
        return study_report.study_report(session, experiment)
    except report.AnalysisError as exc:
        raise HTTPException(status_code=422, detail=str(exc)) from None


@router.get("/experiments/{slug}/scales", responses=ERRORS)
def scales(
    slug: str,
    resamples: int = Query(task_scales.BOOTSTRAP_RESAMPLES, ge=100, le=10_000,
                           description="bootstrap resamples over participants"),
    seed: int = Query(task_scales.DEFAULT_SEED, ge=0, le=2**63 - 1,
                      description="the bootstrap's seed"),
    smoothing: float = Query(task_scales.SMOOTHING, ge=0.0, le=1000.0,
                             description="the smoothness prior's weight over the levels (0: the "
                             "plain models, fitted by choix)"),
    session: Session = SESSION,
) -> dict[str, Any]:
    """A study's naturalness scale per set and design: Bradley-Terry (ab), Luce top-1 (abc
    picks, pick_one), Plackett-Luce (abc ranks), each with bootstrap CIs, the best level and its
    amplitude; the designs' agreement (Spearman); ratings per level with the mixed model. 422
    for an experiment not opened from a study file."""
    experiment = _experiment(session, slug)
    try:
        return task_scales.task_scales(session, experiment, seed=seed, resamples=resamples,
                                       smoothing=smoothing)
    except task_scales.NotAStudyError as exc:
        raise HTTPException(status_code=422, detail=str(exc)) from None


@router.get("/experiments/{slug}/psychophysics", responses=ERRORS)
def psychophysics_report(slug: str, session: Session = SESSION) -> dict[str, Any]:
    """A study's method of adjustment (final levels, mean with t CI, the mixed model with the
    start level as covariate) and detection thresholds (per participant and pooled ML fits in
    rad and % of the reference range with CIs, beside each run's QUEST+ or staircase
    estimate). 422 for an experiment not opened from a study file."""
    experiment = _experiment(session, slug)
    try:
        return psychophysics.psychophysics(session, experiment)
    except psychophysics.NotAStudyError as exc:
        raise HTTPException(status_code=422, detail=str(exc)) from None


@router.get("/experiments/{slug}/adjustments", responses=ERRORS)
def adjustments(request: Request, slug: str, format: Format = "json",  # noqa: A002
                session: Session = SESSION) -> Response:
    """A study's adjustment trials, one row each: start and final level, amplitude, moves."""
    return _study_table(request, session, slug, format, "adjustments")


@router.get("/experiments/{slug}/detections", responses=ERRORS)
def detections(request: Request, slug: str, format: Format = "json",  # noqa: A002
               session: Session = SESSION) -> Response:
    """A study's detection trials, one row each: the noisy level, its amplitude, correct."""
    return _study_table(request, session, slug, format, "detections")


def _study_table(request: Request, session: Session, slug: str, fmt: str, kind: str
                 ) -> Response:
    experiment = _experiment(session, slug)
    if experiment.study is None:
        raise HTTPException(status_code=422, detail=(
            f"experiment {slug} was not opened from a study file: it has no {kind}"))
    return exports.export_response(request.app, session, experiment, fmt, exports.Filters(),
                                   kind=kind)


@router.get("/analysis/compare", responses=ERRORS)
def compare(
    a: str = Query(..., description="slug (conditions pooled) or slug:condition_id"),
    b: str = Query(..., description="slug (conditions pooled) or slug:condition_id"),
    session: Session = SESSION,
) -> dict[str, Any]:
    try:
        comparison = selection.compare(session, a, b)
    except report.AnalysisError as exc:
        raise HTTPException(status_code=422, detail=str(exc)) from None
    rows = comparison.rows(report.DEFAULT_BOOTSTRAP_SEED)
    return {"a": rows[0], "b": rows[1], "tests": comparison.tests()}


@router.get("/analysis/pooled", responses=ERRORS)
def pooled(
    select_: list[str] = Query(
        ..., alias="select", description="repeat: slug or slug:condition_id"
    ),
    session: Session = SESSION,
) -> dict[str, Any]:
    """The paper's "All" row over chosen experiments or conditions (same number of levels)."""
    try:
        pool = selection.pool(session, select_, max_selections=selection.MAX_POOLED)
    except selection.PoolError as exc:
        raise HTTPException(status_code=422, detail=f"select: {exc}") from None
    except report.AnalysisError as exc:
        raise HTTPException(status_code=422, detail=str(exc)) from None
    row = pool.row("pooled", pool.joined_label, report.DEFAULT_BOOTSTRAP_SEED)
    return {"pooled": row, "distribution": pool.distribution()}
