"""Researcher pages under /admin: login, experiments (create, edit, versions, conditions, open,
close, preview), results, comparisons, stimulus sets, precompute jobs, API tokens, and deleting a
participant's data. Thin: the work is in app.admin.experiments, app.admin.auth, app.analysis."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Annotated, Any
from urllib.parse import quote

import numpy as np
from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi import Path as FPath
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from fastapi.templating import Jinja2Templates
from pydantic import ValidationError
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.admin import auth
from app.admin import experiments as svc
from app.admin.auth import require_admin, require_csrf
from app.analysis import plots, report
from app.analysis.exclusions import ExclusionRules
from app.analysis.selection import padded, selection_counts
from app.deps import SESSION
from app.models import (
    AdminUser,
    ApiToken,
    AuditLog,
    Choice,
    Experiment,
    Participant,
    PrecomputeJob,
    StimulusSet,
)

# Integer ids in paths stay within the database's 32-bit integers (a larger one is a 422).
MAX_ID = 2**31 - 1

TEMPLATES = Jinja2Templates(directory=str(Path(__file__).resolve().parent.parent / "templates"))

router = APIRouter(include_in_schema=False)
public = APIRouter(prefix="/admin")
# Every page below needs a researcher; the login page is the one exception (public_routes.py).
guarded = APIRouter(prefix="/admin", dependencies=[Depends(require_admin)])


def _fmt(value: Any, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


TEMPLATES.env.filters["fmt"] = _fmt


def render(
    request: Request, name: str, context: dict[str, Any], status_code: int = 200
) -> HTMLResponse:
    admin = getattr(request.state, "admin", None)
    ctx = {"admin": admin, "csrf_token": auth.session_csrf_token(request), **context}
    return TEMPLATES.TemplateResponse(request, name, ctx, status_code=status_code)


def _admin(request: Request, admin: AdminUser = Depends(require_admin)) -> AdminUser:
    request.state.admin = admin
    return admin


def _experiment_or_404(session: Session, slug: str) -> Experiment:
    experiment = svc.get_experiment(session, slug)
    if experiment is None:
        raise HTTPException(status_code=404, detail=f"no experiment {slug!r}")
    return experiment


def _see_other(url: str) -> RedirectResponse:
    return RedirectResponse(url, status_code=303)


# --- login ---------------------------------------------------------------------------------


def _login_page(
    request: Request, error: str = "", status_code: int = 200, nxt: str = "/admin"
) -> HTMLResponse:
    settings = request.app.state.settings
    nonce = request.cookies.get(auth.PRE_COOKIE) or ""
    if len(nonce) < 16:
        import secrets

        nonce = secrets.token_urlsafe(18)
    token = auth.csrf_token_for(settings, "login|" + nonce)
    response = TEMPLATES.TemplateResponse(
        request,
        "admin/login.html",
        {"admin": None, "csrf_token": token, "error": error, "next": nxt},
        status_code=status_code,
    )
    auth.set_cookie(settings, response, auth.PRE_COOKIE, nonce, max_age=3600)
    return response


@public.get("/login", response_class=HTMLResponse)
def login_form(request: Request, next: str = "/admin") -> HTMLResponse:  # noqa: A002
    return _login_page(request, nxt=auth.safe_next(next))


@public.post("/login")
async def login(request: Request, session: Session = SESSION) -> Response:
    settings = request.app.state.settings
    form = await request.form()
    username = str(form.get("username", ""))[:200]
    password = str(form.get("password", ""))[:1000]
    nxt = auth.safe_next(str(form.get("next", "")))
    nonce = request.cookies.get(auth.PRE_COOKIE, "")
    sent = str(form.get(auth.CSRF_FIELD, ""))
    expected = auth.csrf_token_for(settings, "login|" + nonce)
    import hmac

    if not nonce or not hmac.compare_digest(sent, expected):
        return _login_page(request, "The form expired; please try again.", 403, nxt)
    result = auth.attempt_login(session, settings, username, password)
    if result.admin is None:
        if result.locked_for_s:
            response = _login_page(
                request,
                f"Too many failed logins: try again in {result.locked_for_s} s.",
                429,
                nxt,
            )
            response.headers["Retry-After"] = str(result.locked_for_s)
            return response
        return _login_page(request, "Wrong username or password.", 401, nxt)
    response = _see_other(nxt)
    # A fresh session id at every login (rotation); the pre-login nonce is dropped.
    auth.set_cookie(
        settings,
        response,
        auth.SESSION_COOKIE,
        auth.make_session_cookie(settings, result.admin),
        auth.SESSION_MAX_AGE_S,
    )
    response.delete_cookie(auth.PRE_COOKIE, path="/")
    return response


@guarded.post("/logout", dependencies=[Depends(require_csrf)])
def logout(request: Request) -> Response:
    response = _see_other("/admin/login")
    response.delete_cookie(auth.SESSION_COOKIE, path="/")
    return response


# --- dashboard -----------------------------------------------------------------------------


@guarded.get("", response_class=HTMLResponse)
def dashboard(
    request: Request, admin: AdminUser = Depends(_admin), session: Session = SESSION
) -> HTMLResponse:
    experiments = list(session.scalars(select(Experiment).order_by(Experiment.created_at.desc())))
    chosen = dict(
        session.execute(
            select(Participant.experiment_id, func.count(Choice.id))
            .join(Choice, Choice.participant_id == Participant.id)
            .where(Participant.is_preview.is_(False))
            .group_by(Participant.experiment_id)
        ).all()
    )
    sets = list(session.scalars(select(StimulusSet).order_by(StimulusSet.imported_at.desc())))
    return render(
        request,
        "admin/dashboard.html",
        {"experiments": experiments, "chosen": chosen, "sets": sets},
    )


# --- experiments ---------------------------------------------------------------------------


def _form_input(form: Any) -> dict[str, Any]:
    def text(name: str) -> str:
        value = form.get(name, "")
        return value if isinstance(value, str) else ""

    def integer(name: str, default: int) -> int | str:
        raw = text(name).strip()
        if not raw:
            return default
        try:
            return int(raw)
        except ValueError:
            return raw  # pydantic names the field in its error

    dropped = text("max_dropped_frame_fraction").strip()
    rules: dict[str, Any] = {
        "require_all_ended": text("require_all_ended") == "on",
        "exclude_rate_changed": text("exclude_rate_changed") == "on",
        "exclude_hidden_while_playing": text("exclude_hidden_while_playing") == "on",
        "exclude_small_display": text("exclude_small_display") == "on",
        "max_dropped_frame_fraction": None,
    }
    if dropped:
        try:
            rules["max_dropped_frame_fraction"] = float(dropped)
        except ValueError:
            rules["max_dropped_frame_fraction"] = dropped
    return {
        "title": text("title").strip(),
        "slug": text("slug").strip(),
        "consent_text": text("consent_text"),
        "instructions_text": text("instructions_text"),
        "design": text("design") or "pick_one",
        "display_order": text("display_order") or "increasing",
        "label_base": integer("label_base", 0),
        "assignment_timeout_min": integer("assignment_timeout_min", 30),
        "completion_code": text("completion_code").strip(),
        "redirect_url": text("redirect_url").strip(),
        "exclude_experiments": [
            s.strip() for s in text("exclude_experiments").split(",") if s.strip()
        ],
        "exclusion_rules": rules,
    }


def _edit_page(
    request: Request,
    values: dict[str, Any],
    errors: dict[str, str],
    experiment: Experiment | None,
    status_code: int = 200,
) -> HTMLResponse:
    return render(
        request,
        "admin/experiment_form.html",
        {"values": values, "errors": errors, "experiment": experiment},
        status_code=status_code,
    )


@guarded.get("/experiments/new", response_class=HTMLResponse)
def new_experiment(request: Request, admin: AdminUser = Depends(_admin)) -> HTMLResponse:
    values = svc.ExperimentInput(title="x", slug="x").model_dump() | {"title": "", "slug": ""}
    return _edit_page(request, values, {}, None)


@guarded.post("/experiments", dependencies=[Depends(require_csrf)])
async def create_experiment(
    request: Request, admin: AdminUser = Depends(_admin), session: Session = SESSION
) -> Response:
    values = _form_input(await request.form())
    try:
        data = svc.ExperimentInput.model_validate(values)
        experiment = svc.create_experiment(session, admin, data)
    except ValidationError as exc:
        return _edit_page(request, values, svc.explain(exc), None, 422)
    except svc.ExperimentServiceError as exc:
        return _edit_page(request, values, _service_error(exc), None, 422)
    return _see_other(f"/admin/experiments/{experiment.slug}")


def _service_error(exc: Exception) -> dict[str, str]:
    field, _, msg = str(exc).partition(": ")
    return {field: msg or str(exc)}


@guarded.get("/experiments/{slug}", response_class=HTMLResponse)
def experiment_page(
    request: Request,
    slug: str,
    admin: AdminUser = Depends(_admin),
    session: Session = SESSION,
    error: str = "",
) -> HTMLResponse:
    experiment = _experiment_or_404(session, slug)
    settings = request.app.state.settings
    used = {c.stimulus_set_id for c in svc.conditions_of(session, experiment) if c.active}
    sets = [
        s
        for s in session.scalars(select(StimulusSet).order_by(StimulusSet.imported_at))
        if s.id not in used
    ]
    return render(
        request,
        "admin/experiment.html",
        {
            "experiment": experiment,
            "conditions": svc.conditions_of(session, experiment),
            "versions": svc.versions_of(session, experiment),
            "counts": svc.participant_counts(session, experiment),
            "link": svc.prolific_link(settings.base_url, experiment.slug),
            "sets": sets,
            "rules": ExclusionRules.model_validate(experiment.exclusion_rules or {}).describe(),
            "error": error[:300],
        },
    )


@guarded.get("/experiments/{slug}/edit", response_class=HTMLResponse)
def edit_experiment_form(
    request: Request,
    slug: str,
    admin: AdminUser = Depends(_admin),
    session: Session = SESSION,
) -> HTMLResponse:
    experiment = _experiment_or_404(session, slug)
    values = {name: getattr(experiment, name) for name in svc.VERSIONED_FIELDS}
    values["slug"] = experiment.slug
    return _edit_page(request, values, {}, experiment)


@guarded.post("/experiments/{slug}/edit", dependencies=[Depends(require_csrf)])
async def edit_experiment(
    request: Request,
    slug: str,
    admin: AdminUser = Depends(_admin),
    session: Session = SESSION,
) -> Response:
    experiment = _experiment_or_404(session, slug)
    values = _form_input(await request.form())
    values["slug"] = experiment.slug
    try:
        data = svc.ExperimentInput.model_validate(values)
        svc.update_experiment(session, admin, experiment, data)
    except ValidationError as exc:
        return _edit_page(request, values, svc.explain(exc), experiment, 422)
    except svc.ExperimentServiceError as exc:
        return _edit_page(request, values, _service_error(exc), experiment, 422)
    return _see_other(f"/admin/experiments/{slug}")


def _redirect_with_error(slug: str, exc: Exception) -> RedirectResponse:
    return _see_other(f"/admin/experiments/{slug}?error={quote(str(exc))}")


@guarded.post("/experiments/{slug}/conditions", dependencies=[Depends(require_csrf)])
async def add_condition(
    request: Request,
    slug: str,
    admin: AdminUser = Depends(_admin),
    session: Session = SESSION,
) -> Response:
    experiment = _experiment_or_404(session, slug)
    form = await request.form()
    try:
        data = svc.ConditionInput.model_validate(
            {
                "stimulus_set_id": str(form.get("stimulus_set_id", "")),
                "label": str(form.get("label", "")).strip(),
                "target_n": str(form.get("target_n", "10")).strip() or "10",
            }
        )
        svc.add_condition(session, admin, experiment, data)
    except ValidationError as exc:
        return _redirect_with_error(
            slug, "; ".join(f"{k}: {v}" for k, v in svc.explain(exc).items())
        )
    except svc.ExperimentServiceError as exc:
        return _redirect_with_error(slug, exc)
    return _see_other(f"/admin/experiments/{slug}")


@guarded.post(
    "/experiments/{slug}/conditions/{condition_id}/{action}", dependencies=[Depends(require_csrf)]
)
def toggle_condition(
    slug: str,
    condition_id: Annotated[int, FPath(ge=1, le=MAX_ID)],
    action: str,
    admin: AdminUser = Depends(_admin),
    session: Session = SESSION,
) -> Response:
    if action not in ("activate", "deactivate"):
        raise HTTPException(status_code=404, detail="action must be activate or deactivate")
    experiment = _experiment_or_404(session, slug)
    try:
        svc.set_condition_active(session, admin, experiment, condition_id, action == "activate")
    except svc.ExperimentServiceError as exc:
        return _redirect_with_error(slug, exc)
    return _see_other(f"/admin/experiments/{slug}")


@guarded.post("/experiments/{slug}/{action}", dependencies=[Depends(require_csrf)])
def open_or_close(
    slug: str,
    action: str,
    admin: AdminUser = Depends(_admin),
    session: Session = SESSION,
) -> Response:
    experiment = _experiment_or_404(session, slug)
    try:
        if action == "open":
            svc.open_experiment(session, admin, experiment)
        elif action == "close":
            svc.close_experiment(session, admin, experiment)
        else:
            raise HTTPException(status_code=404, detail="action must be open or close")
    except svc.ExperimentServiceError as exc:
        return _redirect_with_error(slug, exc)
    return _see_other(f"/admin/experiments/{slug}")


@guarded.get("/experiments/{slug}/preview")
def preview(
    slug: str, admin: AdminUser = Depends(_admin), session: Session = SESSION
) -> Response:
    """The participant flow, as a flagged preview participant (never counted)."""
    experiment = _experiment_or_404(session, slug)
    return _see_other(f"/e/{experiment.slug}?preview=1")


# --- results -------------------------------------------------------------------------------


def _parse_half_width(raw: str) -> float | None:
    if not raw:
        return None
    try:
        value = float(raw)
    except ValueError:
        raise HTTPException(status_code=422, detail="half_width: must be a number") from None
    if not (value > 0 and math.isfinite(value)):
        raise HTTPException(status_code=422, detail="half_width: must be a positive number")
    return value


@guarded.get("/experiments/{slug}/results", response_class=HTMLResponse)
def results_page(
    request: Request,
    slug: str,
    half_width: str = "",
    admin: AdminUser = Depends(_admin),
    session: Session = SESSION,
) -> HTMLResponse:
    experiment = _experiment_or_404(session, slug)
    hw = _parse_half_width(half_width)
    data = report.load(session, experiment)
    rep = report.experiment_report(session, experiment, data=data, planner_half_width=hw)
    charts = {}
    for row in rep["conditions"] + (
        [rep["pooled"]] if rep["pooled"] and "counts" in rep["pooled"] else []
    ):
        if sum(row["counts"]):
            charts[row["key"]] = plots.histogram_svg(
                row["counts"],
                title=f"Choices: {row['label']}",
                label_base=experiment.label_base,
                highlight=row["modes"],
            )
    excluded = _participant_rows(session, experiment, data.excluded, only_excluded=True)
    return render(
        request,
        "admin/results.html",
        {
            "experiment": experiment,
            "rep": rep,
            "charts": charts,
            "excluded": excluded,
            "label_base": experiment.label_base,
        },
    )


def _participant_rows(
    session: Session,
    experiment: Experiment,
    excluded: dict[int, list[str]],
    only_excluded: bool = False,
    limit: int = 500,
) -> list[dict[str, Any]]:
    query = (
        select(Participant, Choice)
        .outerjoin(Choice, Choice.participant_id == Participant.id)
        .where(Participant.experiment_id == experiment.id)
        .order_by(Participant.id.desc())
        .limit(limit)
    )
    if only_excluded:
        if not excluded:
            return []
        query = query.where(Participant.id.in_(list(excluded)[:limit]))
    rows = []
    for p, c in session.execute(query).all():
        rows.append({"p": p, "c": c, "reasons": excluded.get(p.id, [])})
    return rows


@guarded.get("/experiments/{slug}/participants", response_class=HTMLResponse)
def participants_page(
    request: Request,
    slug: str,
    admin: AdminUser = Depends(_admin),
    session: Session = SESSION,
) -> HTMLResponse:
    experiment = _experiment_or_404(session, slug)
    from app.analysis import queries

    excluded = queries.exclusions(session, experiment)
    rows = _participant_rows(session, experiment, excluded)
    return render(
        request,
        "admin/participants.html",
        {"experiment": experiment, "rows": rows, "label_base": experiment.label_base},
    )


@guarded.get("/compare", response_class=HTMLResponse)
def compare_page(
    request: Request,
    a: str = "",
    b: str = "",
    pool: str = "",
    admin: AdminUser = Depends(_admin),
    session: Session = SESSION,
) -> HTMLResponse:
    """Compare two experiments or conditions (`a`, `b`: `slug`, its conditions pooled, or
    `slug:condition_id`), and pool several into one row (`pool`: comma-separated selections;
    the paper's "All")."""
    experiments = list(session.scalars(select(Experiment).order_by(Experiment.slug)))
    result = None
    pooled = None
    error = ""
    seed = report.DEFAULT_BOOTSTRAP_SEED
    try:
        if a and b:
            ca, la = selection_counts(session, a)
            cb, lb = selection_counts(session, b)
            ca, cb = padded(ca, cb)
            result = {
                "a": la,
                "b": lb,
                "rows": [
                    report.summary_row("a", la, ca, None, seed),
                    report.summary_row("b", lb, cb, None, seed),
                ],
                "tests": report.comparison_dict(ca, cb),
            }
        selections = [p.strip() for p in pool.split(",") if p.strip()]
        if len(selections) > 50:
            raise report.AnalysisError("pool: at most 50 selections")
        if selections:
            parts = [selection_counts(session, p) for p in selections]
            if len({c.size for c, _ in parts}) != 1:
                raise report.AnalysisError(
                    "pool: pooled selections must have the same number of levels"
                )
            total = np.sum([c for c, _ in parts], axis=0)
            label = "All: " + " + ".join(lbl for _, lbl in parts)
            pooled = {
                "rows": [
                    report.summary_row(*r)
                    for r in [(f"part-{i}", lbl, c, None, seed) for i, (c, lbl) in enumerate(parts)]
                ]
                + [report.summary_row("pooled", label, total, None, seed)],
                "distribution": report.distribution_checks(total),
                "chart": plots.histogram_svg(total, title=label) if total.sum() else "",
            }
    except report.AnalysisError as exc:
        error = str(exc)
    return render(
        request,
        "admin/compare.html",
        {
            "experiments": experiments,
            "result": result,
            "pooled": pooled,
            "error": error,
            "a": a,
            "b": b,
            "pool": pool,
        },
        status_code=422 if error else 200,
    )


# --- participant data deletion ---------------------------------------------------------------


@guarded.get("/data-requests", response_class=HTMLResponse)
def data_requests_page(
    request: Request,
    admin: AdminUser = Depends(_admin),
    session: Session = SESSION,
    done: str = "",
) -> HTMLResponse:
    log = list(
        session.scalars(
            select(AuditLog)
            .where(AuditLog.action == "participant_data_deleted")
            .order_by(AuditLog.id.desc())
            .limit(50)
        )
    )
    return render(request, "admin/data_requests.html", {"log": log, "done": done[:40]})


@guarded.post("/data-requests", dependencies=[Depends(require_csrf)])
async def delete_by_pid(
    request: Request, admin: AdminUser = Depends(_admin), session: Session = SESSION
) -> Response:
    form = await request.form()
    try:
        n = svc.delete_participant_data(session, admin, str(form.get("prolific_pid", "")))
    except svc.ExperimentServiceError as exc:
        raise HTTPException(status_code=422, detail=str(exc)) from None
    return _see_other(f"/admin/data-requests?done={n}")


# --- stimulus sets and precompute jobs --------------------------------------------------------


@guarded.get("/sets", response_class=HTMLResponse)
def sets_page(
    request: Request, admin: AdminUser = Depends(_admin), session: Session = SESSION
) -> HTMLResponse:
    sets = list(session.scalars(select(StimulusSet).order_by(StimulusSet.imported_at.desc())))
    jobs = list(session.scalars(select(PrecomputeJob).order_by(PrecomputeJob.id.desc()).limit(20)))
    return render(request, "admin/sets.html", {"sets": sets, "jobs": jobs})


_CRITERION = re.compile(r"(\d+)\s+of\s+(\d+)")


def _criterion_fraction(stability: dict[str, Any]) -> float | None:
    """The criterion as a share of the seeds; manifests older than `criterion_fraction` carry only
    the sentence ("at least 9 of 10 seeds survive 10 s")."""
    if stability.get("criterion_fraction") is not None:
        return float(stability["criterion_fraction"])
    found = _CRITERION.search(str(stability.get("criterion", "")))
    if found and int(found.group(2)) > 0:
        return int(found.group(1)) / int(found.group(2))
    return None


def _survival(sset: StimulusSet, manifest: dict[str, Any]) -> tuple[str | None, str | None]:
    """The set's survival curve as SVG, or why there is none."""
    stability = manifest.get("stability") or {}
    amps = stability.get("curve_amplitudes_rad") or []
    survivors = stability.get("curve_survivors") or []
    seeds = stability.get("seeds") or []
    scaling = manifest.get("scaling") or {}
    nominal = (scaling.get("nominal_p2p_rad") or {}).get(scaling.get("reference_dof"))
    nominal = nominal or sset.reference_nominal_p2p_rad
    if amps and len(amps) == len(survivors) and seeds and nominal:
        svg = plots.survival_svg(
            [float(a) for a in amps],
            [int(n) for n in survivors],
            n_seeds=len(seeds),
            nominal_p2p_rad=float(nominal),
            criterion_fraction=_criterion_fraction(stability),
            limit_rad=stability.get("limit_rad_p2p"),
            limit_above_grid=bool(stability.get("limit_above_grid")),
            maximum_rad=sset.maximum_rad_p2p,
            title=f"survival over {len(seeds)} seeds against amplitude, set {sset.id}",
        )
        return svg, None
    how = str((manifest.get("maximum") or {}).get("how", ""))
    if how.startswith("given"):
        return None, "no survival curve: the maximum was given (--limit RAD)"
    if how.startswith("rule"):
        return None, f"no survival curve: the maximum was set by the {how}"
    if stability.get("limit_rad_p2p") is not None:
        return None, "no survival curve: this set's manifest predates the curve fields"
    return None, f"no survival curve: the maximum came from {how or 'an unstated rule'}"


@guarded.get("/sets/{set_id}", response_class=HTMLResponse)
def set_page(
    request: Request,
    set_id: str,
    admin: AdminUser = Depends(_admin),
    session: Session = SESSION,
) -> HTMLResponse:
    sset = svc.get_stimulus_set(session, set_id)
    if sset is None:
        raise HTTPException(status_code=404, detail=f"no stimulus set {set_id!r}")
    manifest = sset.manifest or {}
    survival, no_survival = _survival(sset, manifest)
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


def _job_dict(job: PrecomputeJob) -> dict[str, Any]:
    return {
        "id": job.id,
        "state": job.state,
        "stage": job.stage,
        "fraction": job.fraction,
        "error": job.error,
        "set_id": job.set_id,
        "cancel_requested": job.cancel_requested,
        "created_at": job.created_at.isoformat() if job.created_at else None,
        "heartbeat_at": job.heartbeat_at.isoformat() if job.heartbeat_at else None,
    }


@guarded.get("/jobs/{job_id}.json")
def job_status(
    job_id: Annotated[int, FPath(ge=1, le=MAX_ID)],
    admin: AdminUser = Depends(_admin),
    session: Session = SESSION,
) -> dict[str, Any]:
    job = session.get(PrecomputeJob, job_id)
    if job is None:
        raise HTTPException(status_code=404, detail=f"no job {job_id}")
    return _job_dict(job)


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
    request: Request, admin: AdminUser = Depends(_admin), session: Session = SESSION
) -> Response:
    """Queue a precompute job with the arguments of `stridelab precompute` and make sure the
    detached worker runs (it outlives this process); the sets page shows live progress."""
    from app import jobs

    args = _job_args(await request.form())
    try:
        job = jobs.enqueue(session, args)
    except ValueError as exc:
        raise HTTPException(status_code=422, detail=str(exc)) from None
    auth.audit(session, admin.id, "job_enqueued", {"job_id": job.id, "args": args})
    session.commit()  # the worker must see the row
    jobs.start_detached_worker(request.app.state.settings)
    return _see_other("/admin/sets")


@guarded.post("/jobs/{job_id}/cancel", dependencies=[Depends(require_csrf)])
def cancel_job(
    job_id: Annotated[int, FPath(ge=1, le=MAX_ID)],
    admin: AdminUser = Depends(_admin),
    session: Session = SESSION,
) -> Response:
    from app import jobs

    try:
        jobs.cancel(session, job_id)
    except jobs.JobError as exc:
        raise HTTPException(status_code=404, detail=str(exc)) from None
    auth.audit(session, admin.id, "job_cancelled", {"job_id": job_id})
    return _see_other("/admin/sets")


# --- API tokens ------------------------------------------------------------------------------


@guarded.get("/tokens", response_class=HTMLResponse)
def tokens_page(
    request: Request, admin: AdminUser = Depends(_admin), session: Session = SESSION
) -> HTMLResponse:
    return render(request, "admin/tokens.html", {"tokens": _tokens(session, admin), "new": None})


def _tokens(session: Session, admin: AdminUser) -> list[ApiToken]:
    return list(
        session.scalars(
            select(ApiToken).where(ApiToken.admin_id == admin.id).order_by(ApiToken.id.desc())
        )
    )


@guarded.post("/tokens", dependencies=[Depends(require_csrf)])
async def create_token(
    request: Request, admin: AdminUser = Depends(_admin), session: Session = SESSION
) -> HTMLResponse:
    form = await request.form()
    try:
        _row, plaintext = auth.create_api_token(session, admin, str(form.get("name", "")))
    except auth.AuthError as exc:
        raise HTTPException(status_code=422, detail=str(exc)) from None
    # Shown once, on this response only; never stored in plaintext.
    response = render(
        request, "admin/tokens.html", {"tokens": _tokens(session, admin), "new": plaintext}
    )
    response.headers["Cache-Control"] = "no-store"
    return response


@guarded.post("/tokens/{token_id}/revoke", dependencies=[Depends(require_csrf)])
def revoke_token(
    token_id: Annotated[int, FPath(ge=1, le=MAX_ID)],
    admin: AdminUser = Depends(_admin),
    session: Session = SESSION,
) -> Response:
    if not auth.revoke_api_token(session, admin, token_id):
        raise HTTPException(status_code=404, detail=f"no token {token_id}")
    return _see_other("/admin/tokens")


# --- downloads (the same exports as the API) -------------------------------------------------


@guarded.get("/experiments/{slug}/export.{fmt}")
def export_download(
    request: Request,
    slug: str,
    fmt: str,
    admin: AdminUser = Depends(_admin),
    session: Session = SESSION,
) -> Response:
    from app.api import exports

    experiment = _experiment_or_404(session, slug)
    if fmt not in ("csv", "json", "zip"):
        raise HTTPException(status_code=404, detail="format must be csv, json or zip")
    return exports.export_response(request.app, session, experiment, fmt, exports.Filters())


router.include_router(public)
router.include_router(guarded)
