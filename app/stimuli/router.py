"""Media: `/media/{set_id}/{file}` through FileResponse (Range requests, ETag), for researchers
only (a dashboard session or an API token): the names say the level, so a participant who could
fetch them could read their trials' levels off a byte-identical file. Cached privately and
immutably, since a set's id is the hash of everything that made it."""

from __future__ import annotations

import re
from pathlib import Path

from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi.responses import Response

from app.auth import require_researcher
from app.config import Settings
from app.deps import get_settings_dep
from app.models import AdminUser
from app.stimuli.responses import MediaFileResponse

router = APIRouter()

CACHE_CONTROL = "private, max-age=31536000, immutable"

_SET_ID = re.compile(r"^[0-9a-f]{16}$")
_MEDIA_TYPES = {
    ".mp4": "video/mp4",
    ".jpg": "image/jpeg",
    ".png": "image/png",
    ".json": "application/json",
    ".npz": "application/octet-stream",
    ".svg": "image/svg+xml",
}


def resolve_media(media_dir: Path, set_id: str, file_path: str) -> Path | None:
    """The file inside the set folder, or None when the path is invalid or escapes it."""
    if not _SET_ID.match(set_id):
        return None
    root = (media_dir / set_id).resolve()
    try:
        candidate = (root / file_path).resolve()
    except (OSError, ValueError):
        return None
    if root not in candidate.parents or not candidate.is_file():
        return None
    if candidate.name.startswith("."):
        return None
    return candidate


@router.api_route("/media/{set_id}/{file_path:path}", methods=["GET", "HEAD"], tags=["media"],
                  include_in_schema=False)
def media(
    request: Request,
    set_id: str,
    file_path: str,
    settings: Settings = Depends(get_settings_dep),
    _researcher: AdminUser = Depends(require_researcher),
) -> Response:
    path = resolve_media(settings.media_dir, set_id, file_path)
    if path is None:
        raise HTTPException(status_code=404, detail="no such media file")
    response = MediaFileResponse(
        path,
        media_type=_MEDIA_TYPES.get(path.suffix.lower(), "application/octet-stream"),
        headers={"Cache-Control": CACHE_CONTROL},
        stat_result=path.stat(),
    )
    etag = response.headers.get("etag")
    if etag and etag in _etags(request.headers.get("if-none-match", "")):
        return Response(status_code=304, headers={"ETag": etag, "Cache-Control": CACHE_CONTROL})
    return response


def _etags(header: str) -> set[str]:
    return {tag.strip().removeprefix("W/") for tag in header.split(",") if tag.strip()}
