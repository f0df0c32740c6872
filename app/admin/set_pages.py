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
from simulation.core.vocabulary import CONTROLS, STYLES, VIEWS

guarded = APIRouter(prefix="/admin", dependencies=[Depends(require_admin)])


# --- stimulus sets and precompute jobs --------------------------------------------------------


@guarded.get("/sets", response_class=HTMLResponse)
def sets_page(
    request: Request, admin: AdminUser = Depends(page_admin), session: Session = SESSION
) -> HTMLResponse:
    return _sets_page(request, session)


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


# The precompute form: which injections and limit rules fit which source (the precompute's own
# rules, `stridelab precompute --help`); the page shows only the fitting ones.
FORM_INJECTIONS = {"runner": ("sensor", "torque"), "clip": ("kinematic",)}
FORM_LIMITS = {"runner": ("auto", "paper-ratio", "number"),
               "clip": ("kinematic", "paper-ratio", "number")}
FORM_NOISES = ("in_phase_sine", "in_phase_triangle", "white", "sinusoidal", "data_driven")
FORM_DEFAULTS = {"source": "runner:male", "noise": "in_phase_sine", "injection": "sensor",
                 "limit": "auto", "limit_rad": "", "levels": "10", "seed": "1",
                 "duration_s": "10", "fps": "30", "size": "640x480", "title": "",
                 "pad_to_same_size": "", "style": "capsule", "view": "", "control": ""}
# "" (the field left out) is the default: capsule, render.toml's camera, no control.
FORM_CHOICES = {"style": ("", *STYLES), "view": ("", *VIEWS), "control": ("", *CONTROLS)}


def _clips() -> list[str]:
    from simulation.core.paths import mocap_dir

    folder = mocap_dir()
    return sorted(p.stem for p in folder.glob("*.bvh")) if folder.is_dir() else []


def _job_args(form: Any) -> tuple[dict[str, Any], list[str], dict[str, str]]:
    """(job args, problems, the form's values to show again). Every problem names its field."""
    values = {k: (form.get(k, "") if isinstance(form.get(k, ""), str) else "").strip()
              for k in FORM_DEFAULTS}
    problems: list[str] = []
    for name, raw in values.items():
        if "\x00" in raw:
            problems.append(f"{name}: must not contain NUL")
    if problems:
        return {}, problems, values
    args: dict[str, Any] = {}
    kind, _sep, name = values["source"].partition(":")
    if kind == "runner" and name in ("male", "female"):
        args["runner"] = name
    elif kind == "clip" and name in _clips():
        from simulation.core.paths import mocap_dir

        args["mocap"] = str(mocap_dir() / f"{name}.bvh")
    else:
        problems.append(f"source: a runner (male, female) or a clip of the mocap folder, got "
                        f"{values['source']!r}")
        kind = ""
    if values["noise"] not in FORM_NOISES:
        problems.append(f"noise: one of {', '.join(FORM_NOISES)}, got {values['noise']!r}")
    else:
        args["noise"] = values["noise"]
    if kind:
        if values["injection"] not in FORM_INJECTIONS[kind]:
            problems.append(f"injection: a {kind} takes {' or '.join(FORM_INJECTIONS[kind])}, "
                            f"got {values['injection']!r}")
        else:
            args["injection"] = values["injection"]
        limit = values["limit"]
        if limit not in FORM_LIMITS[kind]:
            problems.append(f"limit: a {kind} takes {', '.join(FORM_LIMITS[kind])}, got "
                            f"{limit!r}")
        elif limit == "number":
            try:
                args["limit"] = float(values["limit_rad"])
            except ValueError:
                problems.append(f"limit_rad: a number of rad peak to peak, got "
                                f"{values['limit_rad']!r}")
        else:
            args["limit"] = limit
    for field, kind_of in (("levels", int), ("seed", int), ("duration_s", float),
                           ("fps", int)):
        raw = values[field]
        if raw:
            try:
                args[field] = kind_of(raw)
            except ValueError:
                problems.append(f"{field}: {raw!r} is not a {kind_of.__name__}")
    if values["size"]:
        w, sep, h = values["size"].partition("x")
        if not (sep and w.isdigit() and h.isdigit()):
            problems.append(f"size: WIDTHxHEIGHT in pixels (e.g. 640x480), got "
                            f"{values['size']!r}")
        else:
            args["width"], args["height"] = int(w), int(h)
    if values["title"]:
        args["title"] = values["title"]
    for field, allowed in FORM_CHOICES.items():
        if values[field] not in allowed:
            problems.append(f"{field}: one of {', '.join(a or '(none)' for a in allowed)}, got "
                            f"{values[field]!r}")
        elif values[field] and not (field == "style" and values[field] == "capsule"):
            args[field] = values[field]
    if values["pad_to_same_size"] not in ("", "yes"):
        problems.append(f"pad_to_same_size: a checkbox (yes or absent), got "
                        f"{values['pad_to_same_size']!r}")
    elif values["pad_to_same_size"]:
        args["pad_to_same_size"] = True
    return args, problems, values


def _sets_page(request: Request, session: Session, values: dict[str, str] | None = None,
               problems: list[str] | None = None, status_code: int = 200) -> HTMLResponse:
    return render(
        request, "admin/sets.html",
        {"sets": list_sets(session, "newest"), "jobs": jobs.list_jobs(session, limit=20),
         "form": {**FORM_DEFAULTS, **(values or {})}, "form_errors": problems or [],
         "clips": _clips(), "noises": FORM_NOISES, "injections": FORM_INJECTIONS,
         "limits": FORM_LIMITS, "styles": STYLES, "views": VIEWS, "controls": CONTROLS},
        status_code=status_code)


@guarded.post("/jobs", dependencies=[Depends(require_csrf)])
async def start_job(
    request: Request, admin: AdminUser = Depends(page_admin), session: Session = SESSION
) -> Response:
    """Queue a precompute job with the arguments of `stridelab precompute` and make sure the
    detached worker runs (it outlives this process); the sets page shows live progress. A form
    that does not fit comes back with its values and each problem named (422)."""
    args, problems, values = _job_args(await request.form())
    if not problems:
        try:
            job = jobs.enqueue(session, args)
        except ValueError as exc:
            problems = [str(exc)]
    if problems:
        return _sets_page(request, session, values, problems, status_code=422)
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
