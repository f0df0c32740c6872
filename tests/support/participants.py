"""A scripted participant over HTTP, as a browser would do it: consent, state, events, choice.
Each request carries its client-made id, so a retry after a lost response never stores twice."""

from __future__ import annotations

import re
import secrets

import httpx

_CONSENT_VERSION = re.compile(r'name="consent_version" value="(\d+)"')


def enroll(client: httpx.Client, base_url: str, slug: str, pid: str) -> str:
    """Arrive with a Prolific id, consent, and return the participant token."""
    page = client.get(
        f"{base_url}/e/{slug}",
        params={"PROLIFIC_PID": pid, "STUDY_ID": "s1", "SESSION_ID": f"x{pid}"},
    )
    page.raise_for_status()
    match = _CONSENT_VERSION.search(page.text)
    if match is None:
        raise AssertionError(f"no consent form for {pid}: {page.status_code} {page.text[:300]}")
    response = client.post(
        f"{base_url}/e/{slug}",
        data={
            "consent_version": match.group(1),
            "agree": "yes",
            "PROLIFIC_PID": pid,
            "STUDY_ID": "s1",
            "SESSION_ID": f"x{pid}",
        },
        follow_redirects=False,
    )
    if response.status_code != 303:
        raise AssertionError(f"consent for {pid}: {response.status_code} {response.text[:300]}")
    return response.headers["location"].rsplit("/", 1)[-1]


def client_id() -> str:
    return secrets.token_urlsafe(12)


def event_batch(n: int, position: int) -> dict:
    events = []
    for i in range(n):
        kind = ("play", "pause", "seek", "ended")[i % 4]
        events.append(
            {
                "id": client_id(),
                "type": kind,
                "position": position,
                "media_time_s": 0.5 * i,
                "client_ts_ms": 1.7e12 + i,
            }
        )
    return {"events": events}
