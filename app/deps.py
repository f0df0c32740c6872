"""Request dependencies: the settings and the one session per request (commit or roll back once).

`get_session` first takes one of the app's database slots (as many as the connection pool holds).
Without them, a burst larger than the worker thread pool deadlocks: every thread waits for a
pooled connection while the requests holding the connections wait for a thread to serialise their
responses (FastAPI validates a sync endpoint's response in the thread pool, before the session's
teardown commits and returns the connection). Waiting for a slot happens on the event loop, where
it costs no thread.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Iterator
from contextlib import asynccontextmanager
from weakref import WeakKeyDictionary

import anyio
from fastapi import Depends, FastAPI, Request
from sqlalchemy.orm import Session

from app.config import Settings
from app.db import session_scope
from app.faults import DatabaseBusyError


def get_settings_dep(request: Request) -> Settings:
    return request.app.state.settings


def database_slots(app: FastAPI) -> anyio.Semaphore:
    """The slots of the running event loop. A server has one loop per process; tests may drive
    one app from several loops (one per TestClient), and a semaphore belongs to a single loop."""
    per_loop: WeakKeyDictionary[asyncio.AbstractEventLoop, anyio.Semaphore] | None = getattr(
        app.state, "db_slots", None
    )
    if per_loop is None:
        per_loop = WeakKeyDictionary()
        app.state.db_slots = per_loop
    loop = asyncio.get_running_loop()
    slots = per_loop.get(loop)
    if slots is None:
        settings: Settings = app.state.settings
        size = (
            1
            if settings.database_url in ("sqlite://", "sqlite:///:memory:")
            else (settings.db_pool_size + settings.db_max_overflow)
        )
        slots = anyio.Semaphore(size)
        per_loop[loop] = slots
    return slots


@asynccontextmanager
async def held_database_slot(app: FastAPI) -> AsyncIterator[None]:
    """Hold one of the app's database slots; waiting longer than the pool timeout for one is a
    database fault (503 with Retry-After, `app.faults`)."""
    slots = database_slots(app)
    timeout_s = app.state.settings.db_pool_timeout_s
    try:
        with anyio.fail_after(timeout_s):
            await slots.acquire()
    except TimeoutError:
        raise DatabaseBusyError(
            f"no database slot free within {timeout_s:g} s (STRIDELAB_DB_POOL_TIMEOUT_S)"
        ) from None
    try:
        yield
    finally:
        slots.release()


async def database_slot(request: Request) -> AsyncIterator[None]:
    """Hold one of the app's database slots for the request."""
    async with held_database_slot(request.app):
        yield


def get_session(
    request: Request, _slot: None = Depends(database_slot, scope="function")
) -> Iterator[Session]:
    yield from session_scope(request.app.state.session_factory)


# Every route takes its session through this: "function" scope runs the commit when the endpoint
# returns, before the response is sent (FastAPI's default scope would send the response first, so
# an acknowledged write could still be lost to a crash).
SESSION = Depends(get_session, scope="function")
