"""Researcher pages under /admin: login and logout, the dashboard, API tokens and deleting a
participant's data; the experiment pages (experiment_pages.py) and the stimulus-set and
precompute-job pages (set_pages.py) are included below. Thin: routes parse the request, call a
service (app.experiments, app.auth, app.analysis, app.stimuli.service, app.jobs), map its
errors and render; the queries and computations are in the services."""

from __future__ import annotations

import hmac
import secrets
from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi import Path as FPath
from fastapi.responses import HTMLResponse, Response
from sqlalchemy.orm import Session

from app import auth
from app import experiments as svc
from app.admin import experiment_pages, set_pages, study_pages
from app.admin.rendering import MAX_ID, TEMPLATES, page_admin, render, see_other
from app.auth import require_admin, require_csrf
from app.deps import SESSION
from app.models import AdminUser
from app.stimuli.service import list_sets

router = APIRouter(include_in_schema=False)
public = APIRouter(prefix="/admin")
# Every page below needs a researcher; the login page is the one exception (public_routes.py).
guarded = APIRouter(prefix="/admin", dependencies=[Depends(require_admin)])


# --- login ---------------------------------------------------------------------------------


def _login_page(
    request: Request, error: str = "", status_code: int = 200, nxt: str = "/admin"
) -> HTMLResponse:
    settings = request.app.state.settings
    nonce = request.cookies.get(auth.PRE_COOKIE) or ""
    if len(nonce) < 16:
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
    auth.check_origin(request)
    form = await request.form()
    username = str(form.get("username", ""))[:200]
    password = str(form.get("password", ""))[:1000]
    nxt = auth.safe_next(str(form.get("next", "")))
    nonce = request.cookies.get(auth.PRE_COOKIE, "")
    sent = str(form.get(auth.CSRF_FIELD, ""))
    expected = auth.csrf_token_for(settings, "login|" + nonce)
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
    response = see_other(nxt)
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
def logout(
    request: Request, admin: AdminUser = Depends(page_admin), session: Session = SESSION
) -> Response:
    """Log out: the cookie goes, and every session of the account ends on the server."""
    auth.end_sessions(session, admin, "logout")
    response = see_other("/admin/login")
    response.delete_cookie(auth.SESSION_COOKIE, path="/")
    return response


@guarded.get("/password", response_class=HTMLResponse)
def password_form(request: Request, admin: AdminUser = Depends(page_admin)) -> HTMLResponse:
    return render(request, "admin/password.html", {"error": ""})


@guarded.post("/password", dependencies=[Depends(require_csrf)])
async def change_password(
    request: Request, admin: AdminUser = Depends(page_admin), session: Session = SESSION
) -> Response:
    """Change the password: every session of the account ends, this one too (log in again)."""
    form = await request.form()
    values = [str(form.get(k, ""))[:1000] for k in ("current_password", "new_password",
                                                     "new_password_again")]
    try:
        auth.change_password(session, admin, *values)
    except auth.AuthError as exc:
        return render(request, "admin/password.html", {"error": str(exc)}, status_code=422)
    response = see_other("/admin/login")
    response.delete_cookie(auth.SESSION_COOKIE, path="/")
    return response


# --- dashboard -----------------------------------------------------------------------------


@guarded.get("", response_class=HTMLResponse)
def dashboard(
    request: Request, admin: AdminUser = Depends(page_admin), session: Session = SESSION
) -> HTMLResponse:
    return render(
        request,
        "admin/dashboard.html",
        {
            "experiments": svc.list_experiments(session, "newest"),
            "chosen": svc.chosen_counts(session),
            "sets": list_sets(session, "newest"),
        },
    )


# --- participant data deletion ---------------------------------------------------------------


@guarded.get("/data-requests", response_class=HTMLResponse)
def data_requests_page(
    request: Request,
    admin: AdminUser = Depends(page_admin),
    session: Session = SESSION,
    done: str = "",
) -> HTMLResponse:
    log = svc.data_deletion_log(session)
    return render(request, "admin/data_requests.html", {"log": log, "done": done[:40]})


@guarded.post("/data-requests", dependencies=[Depends(require_csrf)])
async def delete_by_pid(
    request: Request, admin: AdminUser = Depends(page_admin), session: Session = SESSION
) -> Response:
    form = await request.form()
    try:
        n = svc.delete_participant_data(session, admin, str(form.get("prolific_pid", "")))
    except svc.ExperimentServiceError as exc:
        raise HTTPException(status_code=422, detail=str(exc)) from None
    return see_other(f"/admin/data-requests?done={n}")


# --- API tokens ------------------------------------------------------------------------------


@guarded.get("/tokens", response_class=HTMLResponse)
def tokens_page(
    request: Request, admin: AdminUser = Depends(page_admin), session: Session = SESSION
) -> HTMLResponse:
    tokens = auth.api_tokens_of(session, admin)
    return render(request, "admin/tokens.html", {"tokens": tokens, "new": None})


@guarded.post("/tokens", dependencies=[Depends(require_csrf)])
async def create_token(
    request: Request, admin: AdminUser = Depends(page_admin), session: Session = SESSION
) -> HTMLResponse:
    form = await request.form()
    days_raw = str(form.get("expires_in_days", "")).strip()
    try:
        days = int(days_raw) if days_raw else None
    except ValueError:
        raise HTTPException(status_code=422,
                            detail="expires_in_days: a whole number of days") from None
    scope = "read" if form.get("read_only") else "full"
    try:
        _row, plaintext = auth.create_api_token(session, admin, str(form.get("name", "")),
                                                expires_in_days=days, scope=scope)
    except auth.AuthError as exc:
        raise HTTPException(status_code=422, detail=str(exc)) from None
    # Shown once, on this response only; never stored in plaintext.
    response = render(
        request,
        "admin/tokens.html",
        {"tokens": auth.api_tokens_of(session, admin), "new": plaintext},
    )
    response.headers["Cache-Control"] = "no-store"
    return response


@guarded.post("/tokens/{token_id}/revoke", dependencies=[Depends(require_csrf)])
def revoke_token(
    token_id: Annotated[int, FPath(ge=1, le=MAX_ID)],
    admin: AdminUser = Depends(page_admin),
    session: Session = SESSION,
) -> Response:
    if not auth.revoke_api_token(session, admin, token_id):
        raise HTTPException(status_code=404, detail=f"no token {token_id}")
    return see_other("/admin/tokens")


router.include_router(public)
router.include_router(guarded)
router.include_router(experiment_pages.guarded)
router.include_router(set_pages.guarded)
router.include_router(study_pages.guarded)
