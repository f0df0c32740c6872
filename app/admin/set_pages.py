"""Researcher pages for stimulus sets and precompute jobs under /admin: the sets and their
survival curves, and starting, following and cancelling a precompute job."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi import Path as FPath
from fastapi.responses import HTMLResponse, Response
from sqlalchemy.orm import Session

from app import auth, jobs
from app.admin.rendering import MAX_ID, page_admin, render, see_other
from app.analysis import plots
from app.auth import require_admin, require_csrf
from app.deps import SESSION
from app.models import AdminUser
from app.stimuli.service import get_stimulus_set, list_sets

guarded = APIRouter(prefix="/admin", dependencies=[Depends(require_admin)])


# --- stimulus sets and precompute jobs --------------------------------------------------------


@guarded.get("/sets", response_class=HTMLResponse)
def sets_page(
    request: Request, admin: AdminUser = Depends(page_admin), session: Session = SESSION
) -> HTMLResponse:
    return render(
        request,
        "admin/sets.html",
        {"sets": list_sets(session, "newest"), "jobs": jobs.list_jobs(session, limit=20)},
    )


@guarded.get("/sets/{set_id}", response_class=HTMLResponse)
def set_page(
    request: Request,
    set_id: str,
    admin: AdminUser = Depends(page_admin),
    session: Session = SESSION,
) -> HTMLResponse:
    sset = get_stimulus_set(session, set_id)
    if sset is None:
        raise HTTPException(status_code=404, detail=f"no stimulus set {set_id!r}")
    manifest = sset.manifest or {}
    survival, no_survival = plots.set_survival_curve(sset)
    return render(
        request,
        "admin/set.html",
        {
            "s": sset,
            "m": manifest,
            "survival_svg": survival,
            "no_survival": no_survival,
            "scaling": manifest.get("scaling") or {},
            "levels": manifest.get("levels") or [],
            "figures": [f.get("path") for f in manifest.get("figures") or [] if f.get("path")],
        },
    )


@guarded.get("/jobs/{job_id}.json")
def job_status(
    job_id: Annotated[int, FPath(ge=1, le=MAX_ID)],
    admin: AdminUser = Depends(page_admin),
    session: Session = SESSION,
) -> dict[str, Any]:
    job = jobs.get_job(session, job_id)
    if job is None:
        raise HTTPException(status_code=404, detail=f"no job {job_id}")
    return jobs.job_summary(job)


# Dashboard form fields -> job args (the names of `stridelab precompute`'s SetRequest), with
# the type each is parsed as; a value that does not parse is a 422 naming the field.
JOB_FORM_FIELDS: dict[str, type] = {
    "runner": str,
    "mocap": str,
    "noise": str,
    "injection": str,
    "levels": int,
    "seed": int,
    "limit": str,
    "duration_s": float,
    "title": str,
}


def _job_args(form: Any) -> dict[str, Any]:
    args: dict[str, Any] = {}
    for name, kind in JOB_FORM_FIELDS.items():
        raw = form.get(name, "")
        raw = raw.strip() if isinstance(raw, str) else ""
        if not raw:
            continue
        if "\x00" in raw:
            raise HTTPException(status_code=422, detail=f"{name}: must not contain NUL")
        try:
            value = kind(raw)
        except ValueError:
            raise HTTPException(
                status_code=422, detail=f"{name}: {raw!r} is not a {kind.__name__}"
            ) from None
        if name == "limit" and raw != "auto":
            try:
                value = float(raw)
            except ValueError:
                raise HTTPException(
                    status_code=422, detail="limit: give a number of rad or auto"
                ) from None
        args[name] = value
    return args


@guarded.post("/jobs", dependencies=[Depends(require_csrf)])
async def start_job(
    request: Request, admin: AdminUser = Depends(page_admin), session: Session = SESSION
) -> Response:
    """Queue a precompute job with the arguments of `stridelab precompute` and make sure the
    detached worker runs (it outlives this process); the sets page shows live progress."""
    args = _job_args(await request.form())
    try:
        job = jobs.enqueue(session, args)
    except ValueError as exc:
        raise HTTPException(status_code=422, detail=str(exc)) from None
    auth.audit(session, admin.id, "job_enqueued", {"job_id": job.id, "args": args})
    session.commit()  # the worker must see the row
    jobs.start_detached_worker(request.app.state.settings)
    return see_other("/admin/sets")


@guarded.post("/jobs/{job_id}/cancel", dependencies=[Depends(require_csrf)])
def cancel_job(
    job_id: Annotated[int, FPath(ge=1, le=MAX_ID)],
    admin: AdminUser = Depends(page_admin),
    session: Session = SESSION,
) -> Response:
    try:
        jobs.cancel(session, job_id)
    except jobs.JobError as exc:
        raise HTTPException(status_code=404, detail=str(exc)) from None
    auth.audit(session, admin.id, "job_cancelled", {"job_id": job_id})
    return see_other("/admin/sets")
