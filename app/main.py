"""create_app(settings): the FastAPI application with its routers, static files and media."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, PlainTextResponse
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.config import Settings, get_settings
from app.db import (
    DatabaseUnavailableError,
    check_writable,
    is_migrated,
    make_engine,
    make_sessionmaker,
)
from app.faults import FaultMiddleware
from app.health import HEALTH_STATEMENT_TIMEOUT_MS
from app.participation.file_cache import TrialFiles
from app.participation.file_names import names_key
from app.security_headers import CSP, SecurityHeadersMiddleware

STATIC_DIR = Path(__file__).resolve().parent.parent / "static"
SWAGGER_UI_URL = "/static/vendor/swagger-ui"
# Swagger UI 5 (it reads the OpenAPI 3.1 document FastAPI writes), vendored from the npm
# registry under static/vendor/swagger-ui, started by a static script (the CSP allows no inline
# script).
DOCS_PAGE = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>stridelab API</title>
<link rel="stylesheet" href="{SWAGGER_UI_URL}/swagger-ui.css"></head>
<body><div id="swagger-ui"></div>
<script src="{SWAGGER_UI_URL}/swagger-ui-bundle.js"></script>
<script src="/static/js/api-docs.js"></script></body></html>
"""
DOCS_CSP = f"{CSP}; img-src 'self' data:"


class NotMigratedError(RuntimeError):
    """The database is not at this code's migration head."""


def create_app(settings: Settings | None = None) -> FastAPI:
    """The app; DatabaseUnavailableError (naming the setting) when the database cannot be
    opened or written, NotMigratedError when it is not at this code's migration head."""
    settings = settings or get_settings()
    engine = make_engine(settings)
    try:
        check_writable(engine)
    except DatabaseUnavailableError:
        engine.dispose()
        raise
    if not is_migrated(engine):
        if settings.env == "development" and settings.auto_migrate:
            from app.migrate import upgrade

            upgrade(engine)
        else:
            engine.dispose()
            raise NotMigratedError(
                f"the database {engine.url.render_as_string(hide_password=True)} is not migrated "
                "to this version of stridelab: run `stridelab db upgrade` first"
            )

    health_engine = make_engine(settings, pool_size=1, pool_timeout_s=1.0,
                                statement_timeout_ms=HEALTH_STATEMENT_TIMEOUT_MS)  # fmt: skip

    @asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        yield
        engine.dispose()
        health_engine.dispose()

    from app import __version__

    app = FastAPI(
        title="stridelab",
        version=__version__,
        description="Perceptual experiments on noise in animated human running.",
        lifespan=lifespan,
        docs_url=None,  # served below from vendored files: nothing loads from a CDN
        redoc_url=None,
    )
    app.state.settings = settings
    app.state.engine = engine
    app.state.health_engine = health_engine
    app.state.session_factory = make_sessionmaker(engine)
    app.state.trial_files = TrialFiles()
    app.state.file_key = names_key(settings.resolved_secret_key())
    # Innermost of the two: its 503 and 500 answers get the security headers too.
    app.add_middleware(FaultMiddleware)
    app.add_middleware(SecurityHeadersMiddleware, max_body_bytes=settings.max_body_bytes,
                       hsts=settings.base_url.startswith("https://"))

    from app.admin.router import router as admin_router
    from app.api.router import router as api_router
    from app.api.studies import router as studies_router
    from app.health import router as health_router
    from app.participation.api import router as participation_api_router
    from app.participation.router import router as participation_router
    from app.stimuli.router import router as media_router

    app.include_router(health_router)
    app.include_router(media_router)
    app.include_router(participation_router)
    app.include_router(participation_api_router)
    app.include_router(admin_router)
    app.include_router(api_router)
    app.include_router(studies_router)
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")

    @app.get("/favicon.ico", include_in_schema=False)
    def favicon() -> FileResponse:
        # Browsers ask for it on their own; pages also link the SVG directly.
        return FileResponse(STATIC_DIR / "favicon.svg", media_type="image/svg+xml")

    @app.get("/docs", include_in_schema=False)
    def docs() -> HTMLResponse:
        # Swagger UI draws its icons from data: SVG images; the page's policy adds only that.
        return HTMLResponse(DOCS_PAGE, headers={"Content-Security-Policy": DOCS_CSP})

    @app.exception_handler(RequestValidationError)
    async def _validation(_request: Request, exc: RequestValidationError) -> JSONResponse:
        # FastAPI's documented shape (detail: [{loc, msg, type}]) plus a one-line message.
        errors = [
            {
                "loc": [p if isinstance(p, int) else str(p) for p in e.get("loc", ())],
                "msg": str(e.get("msg", "")),
                "type": str(e.get("type", "value_error")),
            }
            for e in exc.errors()
        ]
        summary = "; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in errors[:5])
        return JSONResponse(
            {"detail": errors, "message": f"invalid request: {summary}"}, status_code=422
        )

    @app.exception_handler(StarletteHTTPException)
    async def _http(
        request: Request, exc: StarletteHTTPException
    ) -> JSONResponse | PlainTextResponse:
        if "application/json" in request.headers.get("accept", "") or request.url.path.startswith(
            "/api/"
        ):
            return JSONResponse(
                {"detail": exc.detail}, status_code=exc.status_code, headers=exc.headers
            )
        return PlainTextResponse(str(exc.detail), status_code=exc.status_code, headers=exc.headers)

    return app
