"""The names and validators of the files a participant is shown, so that neither reveals a level.

A participant fetches `/api/v1/participants/{token}/files/{name}`, where `name` is
`{trial}-{tag}`: the trial's index and an HMAC of (token, trial, position, kind) under the
server's secret. The same stimulus file therefore has a different name for every participant and
every trial, and a name cannot be made up or compared with another participant's. The ETag is an
HMAC of the same fields and the file's size and modification time, so it changes when the file
does but matches no other URL's; the Last-Modified date is one fixed date, because the files'
modification times order the levels as they were rendered.

What still rises with the level is the file's size: docs/analysis.md says what a participant can
infer from it and how a set pads its levels to one size (`pad_to_same_size`).
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import os
from typing import Literal

Kind = Literal["video", "poster"]
KINDS: tuple[Kind, ...] = ("video", "poster")
TAG_CHARS = 22  # 132 bits of the HMAC, base64url
# Any one date will do; this one says plainly that it is not the file's.
FIXED_LAST_MODIFIED = "Thu, 01 Jan 1970 00:00:00 GMT"


def names_key(secret: str) -> bytes:
    """The key of names and ETags, apart from the other keys derived from the same secret."""
    return hashlib.sha256(("stridelab-participant-files:" + secret).encode()).digest()


def _mac(key: bytes, *fields: object) -> str:
    message = "\x1f".join(str(f) for f in fields).encode()
    digest = hmac.new(key, message, hashlib.sha256).digest()
    return base64.urlsafe_b64encode(digest).decode().rstrip("=")


def file_name(key: bytes, token: str, trial: int, position: int, kind: Kind) -> str:
    return f"{trial}-{_mac(key, 'name', token, trial, position, kind)[:TAG_CHARS]}"


def file_url(key: bytes, token: str, trial: int, position: int, kind: Kind) -> str:
    return f"/api/v1/participants/{token}/files/{file_name(key, token, trial, position, kind)}"


def trial_of(name: str) -> int | None:
    """The trial index a name carries, or None when the name is not of the form `{trial}-{tag}`
    (the caller answers 404 then, as for a wrong tag)."""
    head, sep, tag = name.partition("-")
    if not sep or len(tag) != TAG_CHARS or not head.isdigit() or len(head) > 5:
        return None
    return int(head)


def find(key: bytes, token: str, trial: int, name: str, positions: list[int]
         ) -> tuple[int, Kind] | None:
    """The (position, kind) of the trial whose name this is, or None. Every candidate is
    compared in constant time, so the answer's timing does not say how close a guess was."""
    found: tuple[int, Kind] | None = None
    for position in positions:
        for kind in KINDS:
            if hmac.compare_digest(file_name(key, token, trial, position, kind), name):
                found = (position, kind)
    return found


def file_etag(key: bytes, token: str, trial: int, position: int, kind: Kind,
              stat: os.stat_result) -> str:
    tag = _mac(key, "etag", token, trial, position, kind, stat.st_size, stat.st_mtime_ns)
    return f'"{tag[:27]}"'
