"""The participant's JSON endpoints, keyed by the participant's token (public by design: the token
is the credential, >= 128 bits):

- `GET  /api/v1/participants/{token}`: what the page shows (positions, labels, sizes) and state;
- `POST /api/v1/participants/{token}/events`: a batch of view events, idempotent per event id;
- `POST /api/v1/participants/{token}/choice`: the one choice of a pick_one trial; 201 stored,
  200 a retry of the same choice, 409 any other second choice (the first stands);
- `POST /api/v1/participants/{token}/responses`: a comparison or rating trial's whole answer (a
  pick, a ranking, or a rating per video), with the same 201 / 200 / 409;
- `GET  /api/v1/participants/{token}/files/{name}`: a shown video or poster under an opaque
  per-trial name, with an ETag of its own (`file_names`), so neither the URL, the validators nor
  a public URL reveals the noise level.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, HTTPException, Path, Request, Response
from fastapi.responses import FileResponse
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from app.config import Settings
from app.deps import SESSION, get_settings_dep, held_database_slot
from app.models import Participant
from app.participation import file_names, responses, trials
from app.participation.errors import ParticipationError
from app.participation.file_cache import TrialFiles
from app.participation.schemas import (
    ChoiceIn,
    ChoiceOut,
    EventBatchIn,
    EventBatchOut,
    ParticipantStateOut,
    ResponseIn,
    ResponseOut,
    StimulusOut,
    SwitchOut,
    TaskOut,
)
from app.stimuli.responses import MediaFileResponse
from app.stimuli.router import resolve_media

router = APIRouter(prefix="/api/v1/participants", tags=["participants"])
# Sessions are function-scoped: the commit happens before the response is sent, so an
# acknowledgement (201, 200) always means the rows are durable. With FastAPI's default request
# scope the commit would run after the response, and a crash in between would lose an
# acknowledged choice.

# Per participant the position -> file mapping never changes, but it is the participant's own.
FILE_CACHE_CONTROL = "private, max-age=86400"
_MEDIA_TYPES = {
    ".mp4": "video/mp4",
    ".webm": "video/webm",
    ".jpg": "image/jpeg",
    ".png": "image/png",
}
ERRORS = {404: {"description": "unknown participant token"}}


def _http(exc: ParticipationError) -> HTTPException:
    return HTTPException(status_code=exc.status_code, detail=str(exc))


def _participant(session: Session, token: str) -> Participant:
    try:
        return trials.participant_by_token(session, token)
    except ParticipationError as exc:
        raise _http(exc) from None


@router.get("/{token}", response_model=ParticipantStateOut, responses=ERRORS)
def participant_state(
    request: Request, token: str, session: Session = SESSION
) -> ParticipantStateOut:
    participant = _participant(session, token)
    view = trials.trial_view(session, participant)
    request.app.state.trial_files.put(token, view.index, trials.files_of(view))
    choice = trials.stored_choice(session, view.trial_id)
    base = f"/api/v1/participants/{token}"
    key: bytes = request.app.state.file_key
    task = (None if view.design == "pick_one" else
            responses.task_options(trials.experiment_of(session, participant), view))
    setup = (responses.adjust_setup(session, request.app.state.settings.media_dir, view)
             if task is not None and task.name == "adjust" else None)
    start = None if setup is None else setup.start_position
    switch = None if setup is None else [SwitchOut(position=p, cycle_times_s=times)
                                         for p, times in setup.cycle_times_s.items()]
    return ParticipantStateOut(
        status=participant.status,
        design=view.design,
        stimuli=[
            StimulusOut(
                position=o.position,
                label=o.label,
                width=o.width,
                height=o.height,
                duration_s=o.duration_s,
                video_url=file_names.file_url(key, token, view.index, o.position, "video"),
                poster_url=file_names.file_url(key, token, view.index, o.position, "poster"),
            )
            for o in view.offered
        ],
        chosen_position=choice.position if choice else None,
        done_url=f"/p/{token}/done",
        trial_index=view.index,
        trial_count=view.count,
        block=view.block,
        kind=view.kind,
        catch_label=view.catch_label if view.catch_kind == "instructed" else None,
        task=None if task is None else TaskOut(
            name=task.name, answer=task.answer,
            scale_points=task.scale_points if task.name == "rate" else None,
            labels=list(task.labels) if task.name == "rate" else None,
            start_position=start, switch=switch,
            confirm_after_s=task.confirm_after_s if task.name == "adjust" else None,
            responses_url=f"{base}/responses"),
    )


@router.post(
    "/{token}/events",
    response_model=EventBatchOut,
    responses={**ERRORS, 422: {"description": "malformed batch"}},
)
def post_events(
    token: str,
    batch: EventBatchIn,
    session: Session = SESSION,
    settings: Settings = Depends(get_settings_dep),
) -> EventBatchOut:
    if len(batch.events) > settings.max_event_batch:
        raise HTTPException(
            status_code=422,
            detail=f"events: at most {settings.max_event_batch} events per batch",
        )
    participant = _participant(session, token)
    try:
        result = trials.record_events(session, participant, batch)
    except ParticipationError as exc:
        raise _http(exc) from None
    return EventBatchOut(
        received=result.received, stored=result.stored, duplicates=result.duplicates
    )


@router.post(
    "/{token}/choice",
    response_model=ChoiceOut,
    status_code=201,
    responses={
        **ERRORS,
        200: {"description": "a retry of the stored choice", "model": ChoiceOut},
        409: {"description": "a different choice is already stored; the first stands"},
    },
)
def post_choice(
    token: str,
    body: ChoiceIn,
    response: Response,
    session: Session = SESSION,
) -> ChoiceOut:
    participant = _participant(session, token)
    try:
        result = trials.record_choice(session, participant, body)
    except ParticipationError as exc:
        raise _http(exc) from None
    if not result.newly_stored:
        response.status_code = 200
    done_url = f"/p/{token}/done"
    finished = participant.status == "completed"  # record_choice refreshed and updated it
    return ChoiceOut(
        stored=True,
        position=result.choice.position,
        label=result.choice.shown_label,
        done_url=done_url,
        trial_index=result.trial_index,
        next_url=done_url if finished else f"/p/{token}",
    )


@router.post(
    "/{token}/responses",
    response_model=ResponseOut,
    status_code=201,
    responses={
        **ERRORS,
        200: {"description": "a retry of the stored answer", "model": ResponseOut},
        409: {"description": "a different answer is already stored; the first stands"},
        410: {"description": "the study's time limit has passed"},
        422: {"description": "an answer that does not fit the trial (the message names it)"},
    },
)
def post_response(
    token: str,
    body: ResponseIn,
    response: Response,
    session: Session = SESSION,
) -> ResponseOut:
    participant = _participant(session, token)
    try:
        result = responses.record_response(
            session, participant, trials.experiment_of(session, participant), body)
    except ParticipationError as exc:
        raise _http(exc) from None
    if not result.newly_stored:
        response.status_code = 200
    done_url = f"/p/{token}/done"
    finished = participant.status == "completed"
    first = result.rows[0]
    ratings = [int(r.value) for r in result.rows if r.value is not None]
    return ResponseOut(
        stored=True, kind=first.kind,
        positions=[int(r.positions[0]) for r in result.rows] if first.kind == "rating"
        else list(first.positions),
        values=ratings if first.kind == "rating" else None,
        trial_index=result.trial_index,
        next_url=done_url if finished else f"/p/{token}",
    )


def _lookup_files(app: Any, token: str, trial: int) -> dict[int, trials.OfferedFile]:
    """A trial's files from the database, into the cache."""
    with app.state.session_factory() as session:  # reads only
        files = trials.trial_files(session, token, trial)
    app.state.trial_files.put(token, trial, files)
    return files


_NOT_SHOWN = "no such file: the name is not one of this participant's trials' files"


async def _file(request: Request, token: str, name: str) -> Response:
    """A shown video or poster by its opaque name. The trial's files usually come from the cache
    the page or the state request primed (no database round trip, no thread); otherwise from the
    database, holding a slot like every other request."""
    trial = file_names.trial_of(name)
    if trial is None:
        raise HTTPException(status_code=404, detail=_NOT_SHOWN)
    cache: TrialFiles = request.app.state.trial_files
    files = cache.get(token, trial)
    if files is None:
        try:
            async with held_database_slot(request.app):
                files = await run_in_threadpool(_lookup_files, request.app, token, trial)
        except ParticipationError as exc:
            raise HTTPException(status_code=404, detail=str(exc)) from None
    key: bytes = request.app.state.file_key
    found = file_names.find(key, token, trial, name, sorted(files))
    if found is None:
        raise HTTPException(status_code=404, detail=_NOT_SHOWN)
    position, kind = found
    offered = files[position]
    relative = offered.video if kind == "video" else offered.poster
    settings: Settings = request.app.state.settings
    path = resolve_media(settings.media_dir, offered.set_id, relative)
    if path is None:
        raise HTTPException(status_code=404, detail=f"the {kind} file of this trial is missing")
    stat = path.stat()
    etag = file_names.file_etag(key, token, trial, position, kind, stat)
    headers = {"Cache-Control": FILE_CACHE_CONTROL, "ETag": etag,
               "Last-Modified": file_names.FIXED_LAST_MODIFIED}
    if etag in _etags(request.headers.get("if-none-match", "")):
        return Response(status_code=304, headers=headers)
    return MediaFileResponse(
        path,
        media_type=_MEDIA_TYPES.get(path.suffix.lower(), "application/octet-stream"),
        headers=headers,
        stat_result=stat,
    )


def _etags(header: str) -> set[str]:
    return {tag.strip().removeprefix("W/") for tag in header.split(",") if tag.strip()}


@router.get("/{token}/files/{name}", response_class=FileResponse, responses={
    404: {"description": "unknown participant token, or a name that is not one of its files"}})
@router.head("/{token}/files/{name}", include_in_schema=False)
async def shown_file(
    request: Request,
    token: str,
    name: Annotated[str, Path(max_length=40, description=(
        "the file's opaque name, as the state's video_url and poster_url give it"))],
) -> Response:
    return await _file(request, token, name)
