"""THE allow-list of routes an anonymous visitor may use. Every other route requires a researcher
(an admin session for /admin, a bearer API token for /api/v1); tests/app/test_public_routes.py
walks every registered route and checks it.

An entry is a path template as FastAPI registers it. `subtree=True` also admits every template
below it: the participant pages and endpoints are all keyed by the experiment's slug or the
participant's unguessable token, so whatever the participation module adds under them is public
by construction, and nothing else is.
"""

from __future__ import annotations

from dataclasses import dataclass

from fastapi import FastAPI
from fastapi.routing import APIRoute, iter_route_contexts
from starlette.routing import Mount, Route


@dataclass(frozen=True)
class PublicRoute:
    path: str
    why: str
    subtree: bool = False

    def admits(self, path: str) -> bool:
        if path == self.path:
            return True
        return self.subtree and path.startswith(self.path.rstrip("/") + "/")


PUBLIC_ROUTES: tuple[PublicRoute, ...] = (
    PublicRoute("/health", "load-balancer health and liveness checks", subtree=True),
    PublicRoute("/static", "CSS and JS, and the vendored Swagger UI", subtree=True),
    PublicRoute("/e/{slug}", "participant entry: consent, instructions", subtree=True),
    PublicRoute("/p/{token}", "participant choice page and done page", subtree=True),
    PublicRoute("/api/v1/participants/{token}", "participant events and choice", subtree=True),
    PublicRoute("/admin/login", "the login form itself"),
    # The API's description; it holds no data.
    PublicRoute("/openapi.json", "OpenAPI schema"),
    PublicRoute("/docs", "OpenAPI UI (vendored Swagger UI)"),
    PublicRoute("/favicon.ico", "the site icon"),
)


def is_public(path: str) -> bool:
    """True when the route template `path` is on the allow-list."""
    return any(entry.admits(path) for entry in PUBLIC_ROUTES)


@dataclass(frozen=True)
class RegisteredRoute:
    path: str
    methods: tuple[str, ...]
    kind: str  # "api" | "route" | "mount"


def registered_routes(app: FastAPI) -> list[RegisteredRoute]:
    """Every route of the app with its full path and methods, through included routers at any
    depth (FastAPI keeps included routers as branches; `iter_route_contexts` flattens them). A
    mount is listed with GET."""
    out: list[RegisteredRoute] = []
    for ctx in iter_route_contexts(app.routes):
        route = ctx.original_route
        path = ctx.path
        if path is None:
            continue
        if isinstance(route, Mount):
            out.append(RegisteredRoute(path, ("GET",), "mount"))
        elif isinstance(route, APIRoute | Route):
            kind = "api" if isinstance(route, APIRoute) else "route"
            out.append(RegisteredRoute(path, tuple(sorted(ctx.methods or ())), kind))
    return out
