"""Study files on the dashboard: paste or upload one to check it (its plan, or every problem),
see its diff against a running study of the same slug, and open it when its sets are imported;
download a study experiment's file."""

from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi.responses import HTMLResponse, PlainTextResponse, Response
from sqlalchemy.orm import Session

from app import experiments as svc
from app.admin.rendering import page_admin, render, see_other
from app.auth import require_admin, require_csrf
from app.deps import SESSION
from app.experiments.studies import open_study, study_diff, study_file_of, study_set_ids
from app.experiments.study_file import KEYS, REQUIRED, StudyFileError, parse_study
from app.experiments.study_plan import format_plan, plan_study
from app.models import AdminUser

guarded = APIRouter(prefix="/admin", dependencies=[Depends(require_admin)])
MAX_STUDY_CHARS = 500_000


def _page(request: Request, text: str, *, problems: list[str] | None = None, plan: str = "",
          diff: str = "", status_code: int = 200) -> HTMLResponse:
    keys = [{"path": k.path, "type": k.type, "meaning": k.meaning,
             "default": "required" if k.default is REQUIRED else k.default} for k in KEYS]
    return render(request, "admin/study.html",
                  {"text": text, "problems": problems or [], "plan": plan, "diff": diff,
                   "keys": keys}, status_code=status_code)


@guarded.get("/studies/new", response_class=HTMLResponse)
def new_study(request: Request, admin: AdminUser = Depends(page_admin)) -> HTMLResponse:
    return _page(request, "")


@guarded.post("/studies", dependencies=[Depends(require_csrf)], response_class=HTMLResponse)
async def check_or_open_study(
    request: Request, admin: AdminUser = Depends(page_admin), session: Session = SESSION
) -> Response:
    form = await request.form()
    text = str(form.get("study_text") or "")
    upload = form.get("study_file")
    if upload is not None and hasattr(upload, "read"):
        raw = await upload.read()
        if raw:
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError:
                return _page(request, "", problems=["study file: must be UTF-8 text"],
                             status_code=422)
    if not text.strip():
        return _page(request, text, problems=["study file: paste it or choose a file"],
                     status_code=422)
    if len(text) > MAX_STUDY_CHARS:
        return _page(request, "", problems=[f"study file: at most {MAX_STUDY_CHARS} characters"],
                     status_code=422)
    try:
        study = parse_study(text)
    except StudyFileError as exc:
        return _page(request, text, problems=exc.problems, status_code=422)
    running = svc.get_experiment(session, study.slug)
    diff = study_diff(running, text) if running is not None and running.study_text else ""
    plan = format_plan(plan_study(study, request.app.state.settings.media_dir))
    if form.get("action") != "open":
        return _page(request, text, plan=plan, diff=diff)
    try:
        experiment = open_study(session, admin, study, study_set_ids(session, study))
    except svc.ExperimentServiceError as exc:
        return _page(request, text, problems=[str(exc)], plan=plan, diff=diff, status_code=422)
    return see_other(f"/admin/experiments/{experiment.slug}")


@guarded.get("/experiments/{slug}/study.toml", response_class=PlainTextResponse)
def download_study(slug: str, admin: AdminUser = Depends(page_admin),
                   session: Session = SESSION) -> PlainTextResponse:
    experiment = svc.get_experiment(session, slug)
    if experiment is None:
        raise HTTPException(status_code=404, detail=f"no experiment {slug!r}")
    return PlainTextResponse(study_file_of(session, experiment), media_type="application/toml",
                             headers={
        "Content-Disposition": f'attachment; filename="{slug}.toml"'})
