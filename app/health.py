"""Health check: the process is up and the database answers.

`/health` has its own engine of one connection (`app.state.health_engine`) with a one-second
statement timeout on PostgreSQL, and takes no request slot: it answers within a second even while
a lock holds every connection of the requests' pool (a 503 from `app.faults` when the database
does not answer)."""

from __future__ import annotations

from fastapi import APIRouter, Request
from sqlalchemy import text

router = APIRouter()
HEALTH_STATEMENT_TIMEOUT_MS = 1000


@router.get("/health/live", tags=["health"])
def live() -> dict[str, str]:
    """The process answers; touches nothing (the load benchmark's ceiling)."""
    return {"status": "ok"}


@router.get("/health", tags=["health"])
def health(request: Request) -> dict[str, str]:
    with request.app.state.health_engine.connect() as conn:
        conn.execute(text("SELECT 1"))
    return {"status": "ok"}
