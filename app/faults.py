"""Errors no request caused: the database unwritable, full, refusing or dropping connections, or
every pool slot taken; and any other unhandled error.

`FaultMiddleware` (pure ASGI, inside the security headers) answers them itself:
- a database fault: 503 with Retry-After, JSON for the API and for clients that ask for JSON, a
  short page for browsers (the participant page keeps its queued events and choice, and retries);
- anything else: 500 with the same two shapes.
In both cases the exception stops here, so the server never sees it: uvicorn closes a keep-alive
connection whose application raised, even after a complete response, without telling the
client, whose next request on it then fails. An error after a complete response (a teardown)
is logged and stops here too; only an error in the middle of a response is passed on, since
closing the connection is then the one way to tell the client its answer is cut short.
"""

from __future__ import annotations

import html
import json
import logging

from sqlalchemy.exc import DBAPIError, DisconnectionError, OperationalError
from sqlalchemy.exc import TimeoutError as PoolTimeoutError
from starlette.types import ASGIApp, Message, Receive, Scope, Send

log = logging.getLogger("stridelab.faults")

RETRY_AFTER_S = 5
UNAVAILABLE = (
    "The study's database is not available at the moment. Nothing you did caused this; please "
    "wait a few seconds and try again. Your progress so far is kept."
)
INTERNAL = (
    "Something went wrong on the server. Please try again; if it goes on, tell the researcher."
)


class DatabaseBusyError(RuntimeError):
    """Every database slot stayed taken for the whole pool timeout."""


def is_database_fault(exc: BaseException) -> bool:
    """Whether an exception is the database being unavailable (not a bad request): a pool slot
    not found in time, a dropped or refused connection, an unwritable or full database, a
    statement cancelled by the statement timeout, a lock not granted in time."""
    if isinstance(exc, DatabaseBusyError | PoolTimeoutError | DisconnectionError
                  | OperationalError):  # fmt: skip
        return True
    if isinstance(exc, DBAPIError):
        if exc.connection_invalidated:
            return True
        sqlstate = getattr(getattr(exc, "orig", None), "sqlstate", None) or ""
        # 08: connection exceptions; 53: insufficient resources (disk full, out of memory);
        # 57: operator intervention (admin shutdown, statement cancelled by the timeout);
        # 25006: read-only transaction (a hot standby); 55P03: lock not available.
        return sqlstate.startswith(("08", "53", "57")) or sqlstate in ("25006", "55P03")
    return False


def _wants_json(scope: Scope) -> bool:
    if str(scope.get("path", "")).startswith("/api/"):
        return True
    for name, value in scope.get("headers", []):
        if name == b"accept" and b"application/json" in value:
            return True
    return False


def _page(title: str, message: str) -> bytes:
    return (
        "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\">"
        f"<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"><title>{title}"
        "</title><link rel=\"stylesheet\" href=\"/static/css/stridelab.css\"></head><body><main>"
        f"<h1>{html.escape(title)}</h1><p>{html.escape(message)}</p></main></body></html>"
    ).encode()


def fault_response(exc: BaseException, json_body: bool) -> tuple[int, list[tuple[bytes, bytes]],
                                                                  bytes]:  # fmt: skip
    """(status, headers, body) of the answer to an unhandled exception."""
    if is_database_fault(exc):
        status, title, message = 503, "Temporarily unavailable", UNAVAILABLE
        extra = [(b"retry-after", str(RETRY_AFTER_S).encode())]
    else:
        status, title, message = 500, "Server error", INTERNAL
        extra = []
    if json_body:
        body = json.dumps({"detail": message, "status": status}).encode()
        kind = b"application/json"
    else:
        body = _page(title, message)
        kind = b"text/html; charset=utf-8"
    headers = [(b"content-type", kind), (b"content-length", str(len(body)).encode()),
               (b"cache-control", b"no-store"), *extra]  # fmt: skip
    return status, headers, body


class FaultMiddleware:
    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False
        ended = False

        async def tracking_send(message: Message) -> None:
            nonlocal started, ended
            if message["type"] == "http.response.start":
                started = True
            elif message["type"] == "http.response.body" and not message.get("more_body"):
                ended = True
            await send(message)

        try:
            await self.app(scope, receive, tracking_send)
        except Exception as exc:  # noqa: BLE001 - the one place every unhandled error ends
            fault = is_database_fault(exc)
            log.error("%s %s: %s", scope.get("method"), scope.get("path"),
                      "database unavailable" if fault else "unhandled error",
                      exc_info=exc)  # fmt: skip
            if ended:
                return  # the client has its whole answer; the connection stays usable
            if started:
                raise  # a half-sent response: only closing the connection tells the client
            status, headers, body = fault_response(exc, _wants_json(scope))
            await send({"type": "http.response.start", "status": status, "headers": headers})
            await send({"type": "http.response.body", "body": body})
