"""Participant pages: `/e/{slug}` (consent, then enrolment), `/p/{token}` (the choice page, with the
instructions; resumable), `/p/{token}/done` (completion code, redirect to the panel).

Pages carry their data in data- attributes: the Content-Security-Policy allows no inline script
or style. The browser is recognised by a long-lived HttpOnly cookie, so one browser cannot take
part twice even without a panel id.
"""

from __future__ import annotations

import secrets
from pathlib import Path
from typing import Any

from fastapi import APIRouter, Depends, Form, Request
from fastapi.responses import RedirectResponse, Response
from fastapi.templating import Jinja2Templates
from markupsafe import Markup, escape
from sqlalchemy.orm import Session

from app.config import Settings
from app.deps import SESSION, get_settings_dep
from app.i18n import DEFAULT_LANGUAGE, N_, gettext_for, js_strings
from app.models import Experiment, Participant
from app.participation import assignment, errors, file_names, responses, trials
from app.participation.assignment import Identity
from app.participation.errors import ParticipationError
from app.participation.gate import TITLE as GATE_TITLE
from app.participation.gate import GateFacts, gate_facts, gate_minimum, refused_by_gate
from app.participation.language import page_language, study_text_in, title_in

TEMPLATES_DIR = Path(__file__).resolve().parent.parent / "templates"
BROWSER_COOKIE = "stridelab_browser"
BROWSER_COOKIE_MAX_AGE_S = 2 * 365 * 24 * 3600

router = APIRouter(include_in_schema=False)
templates = Jinja2Templates(directory=TEMPLATES_DIR)


def paragraphs(text: str) -> Markup:
    """Researcher-written plain text as HTML paragraphs: blank lines split paragraphs, single
    newlines become line breaks; everything is escaped."""
    blocks = [b.strip() for b in text.replace("\r\n", "\n").split("\n\n") if b.strip()]
    html = "".join(
        "<p>" + "<br>".join(str(escape(line)) for line in block.split("\n")) + "</p>"
        for block in blocks
    )
    return Markup(html)


templates.env.filters["paragraphs"] = paragraphs

DEFAULT_BREAK = N_("Take a short break. Continue when you are ready.")
DEFAULT_INSTRUCTIONS = N_(
    "Below are several short videos of a running figure. Watch each of them, as often as you "
    "like and in any order.\n\n"
    "Then select the one whose motion looks the most natural to you, add a comment if you wish, "
    "and confirm."
)


def _language(request: Request, context: dict[str, Any]) -> str:
    """The page's language: the participant's (fixed at enrolment), else the experiment's for
    this browser (`participation.language`), else the default."""
    experiment = context.get("experiment")
    if experiment is None:
        return DEFAULT_LANGUAGE
    return page_language(experiment, request.headers.get("accept-language", ""),
                         context.get("participant"))


def _page(request: Request, name: str, context: dict[str, Any], status_code: int = 200) -> Response:
    language = _language(request, context)
    translate = gettext_for(language)
    experiment = context.get("experiment")
    full = {"_": translate, "language": language, "js_strings": js_strings(language),
            "page_title": title_in(experiment, language) if experiment is not None else "",
            **context}
    if experiment is not None and context.get("title") == experiment.title:
        full["title"] = full["page_title"]
    response = templates.TemplateResponse(request, name, full, status_code=status_code)
    # A participant page is the state of one moment (the current trial, the done page): Back
    # must fetch it again, never show a stored copy of a trial already answered.
    response.headers["Cache-Control"] = "no-store"
    return response


def _message(request: Request, title: str, message: str, status_code: int) -> Response:
    return _page(
        request,
        "participation/message.html",
        {"title": title, "message": message},
        status_code=status_code,
    )


def _refusal(request: Request, exc: ParticipationError) -> Response:
    titles = {
        errors.ExperimentNotFoundError: N_("Study not found"),
        errors.ExperimentClosedError: N_("Study closed"),
        errors.StudyFullError: N_("Study full"),
        errors.AlreadyParticipatedError: N_("Already taken part"),
        errors.InProgressElsewhereError: N_("In progress in another browser"),
        errors.NotEligibleError: N_("Not eligible"),
        errors.ConsentChangedError: N_("Consent text changed"),
        errors.UnsupportedDesignError: N_("Study unavailable"),
        errors.ParticipantNotFoundError: N_("Session not found"),
        errors.TimeLimitError: N_("The time for this study is up"),
    }
    title = titles.get(type(exc), N_("Cannot continue"))
    return _message(request, title, str(exc), exc.status_code)


def _browser_key(request: Request) -> tuple[str, bool]:
    """The browser's key and whether it is new (then the response must set the cookie)."""
    key = request.cookies.get(BROWSER_COOKIE, "")
    if assignment.token_looks_valid(key):
        return key, False
    return secrets.token_urlsafe(24), True


def _set_browser_cookie(response: Response, key: str, settings: Settings) -> None:
    response.set_cookie(
        BROWSER_COOKIE,
        key,
        max_age=BROWSER_COOKIE_MAX_AGE_S,
        httponly=True,
        samesite="lax",
        secure=settings.secure_cookies,
        path="/",
    )


def _preview_allowed(request: Request, session: Session, asked: str | None) -> bool:
    """A preview (a researcher trying the study, flagged, never counted) needs `preview=1` and a
    valid admin session; without the admin module there are no previews."""
    if asked != "1":
        return False
    try:  # imported here: the admin package is optional to the participant side
        from app.auth import current_admin_optional
    except ImportError:
        return False
    return current_admin_optional(request, session) is not None


def _identity(
    request: Request,
    *,
    prolific_pid: str | None,
    study_id: str | None,
    session_id: str | None,
    pid: str | None,
    browser_key: str,
    is_preview: bool,
) -> Identity:
    return Identity(
        prolific_pid=assignment.clean_external_id(prolific_pid, "PROLIFIC_PID"),
        study_id=assignment.clean_external_id(study_id, "STUDY_ID"),
        session_id=assignment.clean_external_id(session_id, "SESSION_ID"),
        external_pid=assignment.clean_external_id(pid, "pid"),
        browser_key=browser_key,
        user_agent=request.headers.get("user-agent", ""),
        is_preview=is_preview,
    )


def _consent_page(
    request: Request,
    session: Session,
    experiment: Experiment,
    identity: Identity,
    *,
    error: str = "",
    status_code: int = 200,
) -> Response:
    language = _language(request, {"experiment": experiment})
    texts = assignment.consent_texts(session, experiment, language)
    gate = None
    if experiment.device_gate:
        min_w, min_h = gate_minimum(experiment.display_width_px, experiment.display_height_px)
        gate = {"min_w": min_w, "min_h": min_h}
    return _page(
        request,
        "participation/consent.html",
        {
            "title": experiment.title,
            "experiment": experiment,
            "texts": texts,
            "identity": identity,
            "error": error,
            "gate": gate,
        },
        status_code=status_code,
    )


def _gate_refusal(request: Request, experiment: Experiment, facts: GateFacts | None, *,
                  need_facts: bool) -> Response | None:
    """The gate's page when it refuses this visitor (403, nothing stored), else None."""
    if not experiment.device_gate:
        return None
    refusal = refused_by_gate(experiment.display_width_px, experiment.display_height_px,
                              request.headers.get("user-agent", ""), facts,
                              need_facts=need_facts)
    if refusal is None:
        return None
    translate = gettext_for(_language(request, {"experiment": experiment}))
    return _page(request, "participation/message.html", {
        "title": GATE_TITLE, "experiment": experiment,
        "message": translate(refusal.message) % refusal.values if refusal.values
        else refusal.message, "gate_refusal": True}, status_code=403)


def _visitor(request: Request, session: Session, slug: str, *, preview: str | None,
             prolific_pid: str | None, study_id: str | None, session_id: str | None,
             pid: str | None, browser_key: str) -> tuple[Experiment, Identity]:
    """The experiment a visitor of /e/{slug} asks for (a researcher's preview included) and who
    the visitor is."""
    is_preview = _preview_allowed(request, session, preview)
    experiment = assignment.experiment_by_slug(session, slug, preview=is_preview)
    identity = _identity(
        request,
        prolific_pid=prolific_pid,
        study_id=study_id,
        session_id=session_id,
        pid=pid,
        browser_key=browser_key,
        is_preview=is_preview,
    )
    return experiment, identity


@router.get("/e/{slug}")
def consent(
    request: Request,
    slug: str,
    PROLIFIC_PID: str | None = None,
    STUDY_ID: str | None = None,
    SESSION_ID: str | None = None,
    pid: str | None = None,
    preview: str | None = None,
    session: Session = SESSION,
    settings: Settings = Depends(get_settings_dep),
) -> Response:
    key, new_key = _browser_key(request)
    response: Response
    try:
        experiment, identity = _visitor(
            request, session, slug, preview=preview, prolific_pid=PROLIFIC_PID,
            study_id=STUDY_ID, session_id=SESSION_ID, pid=pid, browser_key=key,
        )
        existing = assignment.existing_participant(session, experiment, identity)
        refused = _gate_refusal(request, experiment, None, need_facts=False)
        if existing is not None:
            response = RedirectResponse(f"/p/{existing.token}", status_code=303)
        elif refused is not None:
            response = refused
        else:
            assignment.check_exclusions(session, experiment, identity)
            if not identity.is_preview:
                assignment.check_room(session, experiment)
            assignment.record_arrival(session, experiment, identity)
            response = _consent_page(request, session, experiment, identity)
    except ParticipationError as exc:
        response = _refusal(request, exc)
    if new_key:
        _set_browser_cookie(response, key, settings)
    return response


@router.post("/e/{slug}")
def give_consent(
    request: Request,
    slug: str,
    consent_version: int = Form(...),
    agree: str | None = Form(None),
    PROLIFIC_PID: str | None = Form(None),
    STUDY_ID: str | None = Form(None),
    SESSION_ID: str | None = Form(None),
    pid: str | None = Form(None),
    preview: str | None = Form(None),
    window_w: str | None = Form(None, max_length=8),
    window_h: str | None = Form(None, max_length=8),
    touch_only: str | None = Form(None, max_length=1),
    session: Session = SESSION,
    settings: Settings = Depends(get_settings_dep),
) -> Response:
    key, new_key = _browser_key(request)
    response: Response
    try:
        experiment, identity = _visitor(
            request, session, slug, preview=preview, prolific_pid=PROLIFIC_PID,
            study_id=STUDY_ID, session_id=SESSION_ID, pid=pid, browser_key=key,
        )
        refused = _gate_refusal(request, experiment,
                                gate_facts(window_w, window_h, touch_only), need_facts=True)
        if refused is not None:
            response = refused
        elif agree != "yes":
            response = _consent_page(
                request,
                session,
                experiment,
                identity,
                error=N_("To take part, tick the box to say that you agree, then continue."),
                status_code=422,
            )
        else:
            enrolment = assignment.enroll(
                session, experiment, identity, consent_version=consent_version
            )
            if enrolment.participant.language is None:
                # Every later page is in the language the consent page was in.
                enrolment.participant.language = _language(request, {"experiment": experiment})
            response = RedirectResponse(f"/p/{enrolment.participant.token}", status_code=303)
    except ParticipationError as exc:
        response = _refusal(request, exc)
    if new_key:
        _set_browser_cookie(response, key, settings)
    return response


@router.get("/e/{slug}/declined")
def declined(request: Request, slug: str) -> Response:
    return _message(
        request,
        N_("You chose not to take part"),
        N_("Nothing about you has been stored. You may close this page."),
        200,
    )


def _participant_and_experiment(session: Session, token: str) -> tuple[Participant, Experiment]:
    participant = trials.participant_by_token(session, token)
    return participant, trials.experiment_of(session, participant)


def _break_pending(session: Session, participant: Participant, view: trials.TrialView,
                   experiment: Experiment) -> str | None:
    """The block whose break page comes before this trial, if the participant has not been
    through it yet."""
    if experiment.study is None or view.index == 0:
        return None
    previous = trials.trial_view(session, participant, view.index - 1)
    if previous.block == view.block:
        return None
    blocks = {b["name"]: b for b in experiment.study.get("blocks", [])}
    done = set(participant.breaks_done or [])
    if blocks.get(previous.block, {}).get("break_after") and previous.block not in done:
        return previous.block
    return None


@router.get("/p/{token}")
def choice_page(
    request: Request, token: str, session: Session = SESSION
) -> Response:
    try:
        participant, experiment = _participant_and_experiment(session, token)
    except ParticipationError as exc:
        return _refusal(request, exc)
    if participant.status == "completed":
        return RedirectResponse(f"/p/{token}/done", status_code=303)
    if trials.time_is_up(participant):
        return _message(request, N_("The time for this study is up"), trials.TIME_UP, 410)
    view = trials.trial_view(session, participant)
    pending = _break_pending(session, participant, view, experiment)
    if pending is not None:
        text = study_text_in(experiment, _language(request, {
            "experiment": experiment, "participant": participant}), "break")
        return _page(request, "participation/break.html", {
            "title": experiment.title, "experiment": experiment, "participant": participant,
            "text": text or DEFAULT_BREAK, "block": pending, "done": view.index,
            "count": view.count,
        })
    language = _language(request, {"experiment": experiment, "participant": participant})
    instructions = assignment.consent_texts(session, experiment, language).instructions_text
    api_base = f"/api/v1/participants/{token}"
    key: bytes = request.app.state.file_key
    cache = request.app.state.trial_files
    cache.put(token, view.index, trials.files_of(view))
    urls = {o.position: {kind: file_names.file_url(key, token, view.index, o.position, kind)
                         for kind in file_names.KINDS} for o in view.offered}
    upcoming: list[str] = []
    if view.index + 1 < view.count:
        following = trials.trial_view(session, participant, view.index + 1)
        cache.put(token, following.index, trials.files_of(following))
        upcoming = [file_names.file_url(key, token, following.index, o.position, "video")
                    for o in following.offered]
    task = responses.task_options(experiment, view)
    adjust = None
    if task is not None and task.name == "adjust":
        setup = responses.adjust_setup(session, request.app.state.settings.media_dir, view)
        adjust = {"start": setup.start_position, "fps": setup.fps,
                  "poster_url": urls[setup.start_position]["poster"], "data": [
            {"position": o.position, "url": urls[o.position]["video"],
             "cycle_times_s": setup.cycle_times_s.get(o.position, [])} for o in view.offered]}
        upcoming = upcoming[:3]
    return _page(
        request,
        "participation/choice.html",
        {
            "task": task,
            "adjust": adjust,
            # Videos judged side by side play on one clock, so gait phase is never a cue.
            "together": task is not None and task.name != "adjust" and len(view.offered) > 1,
            "title": experiment.title,
            "experiment": experiment,
            "participant": participant,
            "instructions": instructions or DEFAULT_INSTRUCTIONS,
            "offered": view.offered,
            "view": view,
            "urls": urls,
            "upcoming": upcoming,
            "api_base": api_base,
        },
    )


@router.post("/p/{token}/continue")
def continue_after_break(
    request: Request, token: str, block: str = Form(..., max_length=63),
    session: Session = SESSION,
) -> Response:
    """The participant has read the break page after `block`: the next trial follows."""
    try:
        participant, _experiment = _participant_and_experiment(session, token)
    except ParticipationError as exc:
        return _refusal(request, exc)
    done = list(participant.breaks_done or [])
    if block not in done:
        participant.breaks_done = [*done, block]
        session.flush()
    return RedirectResponse(f"/p/{token}", status_code=303)


def _safe_redirect(url: str) -> str:
    """Only absolute http(s) URLs: a `javascript:` URL must never reach an href."""
    return url if url.startswith(("https://", "http://")) else ""


@router.get("/p/{token}/done")
def done_page(
    request: Request, token: str, session: Session = SESSION
) -> Response:
    try:
        participant, experiment = _participant_and_experiment(session, token)
    except ParticipationError as exc:
        return _refusal(request, exc)
    if participant.status != "completed":
        # The done page is only for a choice the server has stored.
        return RedirectResponse(f"/p/{token}", status_code=303)
    return _page(
        request,
        "participation/done.html",
        {
            "title": experiment.title,
            "experiment": experiment,
            "participant": participant,
            "completion_code": trials.completion_code(experiment, participant),
            "end_text": study_text_in(experiment, _language(request, {
                "experiment": experiment, "participant": participant}), "end"),
            "redirect_url": _safe_redirect(experiment.redirect_url),
        },
    )
