"""Health check: the process is up and the database answers."""

from __future__ import annotations

from fastapi import APIRouter
from sqlalchemy import text
from sqlalchemy.orm import Session

from app.deps import SESSION

router = APIRouter()


@router.get("/health/live", tags=["health"])
def live() -> dict[str, str]:
    """The process answers; touches nothing (the load benchmark's ceiling)."""
    return {"status": "ok"}


@router.get("/health", tags=["health"])
def health(session: Session = SESSION) -> dict[str, str]:
    session.execute(text("SELECT 1"))
    return {"status": "ok"}
