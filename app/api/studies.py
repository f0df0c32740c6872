"""Study files through the researcher API: check one (its plan, or every problem), open one whose
sets are imported, download an experiment's study file, and diff a proposed file against the
running version's."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi.responses import PlainTextResponse
from sqlalchemy.orm import Session

from app import experiments as svc
from app.auth import require_api_user
from app.config import Settings
from app.deps import SESSION, get_settings_dep
from app.experiments.studies import open_study, study_diff, study_file_of, study_set_ids
from app.experiments.study_file import Study, StudyFileError, parse_study
from app.experiments.study_plan import format_plan, plan_study
from app.models import AdminUser

router = APIRouter(prefix="/api/v1", tags=["researcher"], dependencies=[Depends(require_api_user)])

MAX_STUDY_BYTES = 500_000
# The body is the study file itself (TOML text), not JSON.
STUDY_REQUEST_BODY = {"requestBody": {"required": True, "content": {
    "application/toml": {"schema": {"type": "string"}},
    "text/plain": {"schema": {"type": "string"}}}}}


async def study_text(request: Request) -> str:
    body = await request.body()
    if not body.strip():
        raise HTTPException(status_code=422, detail="body: send the study file (TOML) as the body")
    if len(body) > MAX_STUDY_BYTES:
        raise HTTPException(status_code=413,
                            detail=f"body: a study file is at most {MAX_STUDY_BYTES} bytes")
    try:
        return body.decode("utf-8")
    except UnicodeDecodeError:
        raise HTTPException(status_code=422, detail="body: the study file must be UTF-8") from None


STUDY_BODY = Depends(study_text)
ERRORS: dict[int | str, dict[str, Any]] = {
    401: {"description": "missing, invalid or revoked API token"},
    404: {"description": "no such experiment"},
    422: {"description": "the study file's problems, each naming its key and line"},
}


def _parse(text: str) -> Study:
    try:
        return parse_study(text)
    except StudyFileError as exc:
        raise HTTPException(status_code=422, detail=exc.problems) from None


@router.post("/studies/check", responses=ERRORS, openapi_extra=STUDY_REQUEST_BODY)
def check_study(text: str = STUDY_BODY, settings: Settings = Depends(get_settings_dep)
                ) -> dict[str, Any]:
    """Validate a study file: its plan (as `stridelab study check` prints it), or 422 with
    every problem."""
    plan = plan_study(_parse(text), settings.media_dir)
    main, catch = plan.trials_per_participant
    return {"slug": plan.study.slug, "main_trials": main, "catch_trials": catch,
            "plan": format_plan(plan)}


@router.post("/studies", status_code=201, responses=ERRORS,
             openapi_extra=STUDY_REQUEST_BODY)
def create_study(
    text: str = STUDY_BODY,
    admin: AdminUser = Depends(require_api_user),
    session: Session = SESSION,
    settings: Settings = Depends(get_settings_dep),
) -> dict[str, Any]:
    """Open a study whose sets are all imported (by id): the experiment at a frozen version."""
    study = _parse(text)
    try:
        experiment = open_study(session, admin, study, study_set_ids(session, study))
    except svc.ExperimentServiceError as exc:
        raise HTTPException(status_code=422, detail=str(exc)) from None
    return {"slug": experiment.slug, "version": experiment.current_version,
            "participant_url": f"{settings.base_url}/e/{experiment.slug}"}


def _study_experiment(session: Session, slug: str):  # noqa: ANN202
    experiment = svc.get_experiment(session, slug)
    if experiment is None:
        raise HTTPException(status_code=404, detail=f"no experiment {slug!r}")
    if experiment.study_text is None:
        raise HTTPException(status_code=404,
                            detail=f"experiment {slug!r} was not opened from a study file")
    return experiment


TOML_200 = {200: {"description": "the study file",
                  "content": {"application/toml": {"schema": {"type": "string"}}}}}
DIFF_200 = {200: {"description": "a unified diff (empty when the files are equal)",
                  "content": {"text/x-diff": {"schema": {"type": "string"}}}}}


@router.get("/experiments/{slug}/study.toml", response_class=PlainTextResponse,
            responses={**ERRORS, **TOML_200})
def download_study(slug: str, session: Session = SESSION) -> PlainTextResponse:
    """The study file the experiment runs, as written; a single-trial experiment's written from
    its settings (one between block over its conditions)."""
    experiment = svc.get_experiment(session, slug)
    if experiment is None:
        raise HTTPException(status_code=404, detail=f"no experiment {slug!r}")
    return PlainTextResponse(study_file_of(session, experiment), media_type="application/toml")


@router.post("/experiments/{slug}/study/diff", response_class=PlainTextResponse,
             responses={**ERRORS, **DIFF_200}, openapi_extra=STUDY_REQUEST_BODY)
def diff_study(slug: str, text: str = STUDY_BODY, session: Session = SESSION
               ) -> PlainTextResponse:
    """A unified diff from the running study file to a proposed one (checked first)."""
    experiment = _study_experiment(session, slug)
    _parse(text)
    return PlainTextResponse(study_diff(experiment, text), media_type="text/x-diff")
