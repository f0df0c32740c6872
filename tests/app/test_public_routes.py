"""Every registered route that is not on the allow-list refuses an anonymous request."""

from __future__ import annotations

import re

from app.admin.public_routes import PUBLIC_ROUTES, is_public, registered_routes

# Path parameters get a value of the right shape, so a refusal cannot come from validation.
SAMPLE = {"set_id": "0123456789abcdef", "slug": "some-study", "token": "x" * 32}


def _fill(path: str) -> str:
    def value(match: re.Match[str]) -> str:
        name = match.group(1).split(":")[0]
        return SAMPLE.get(name, "1")

    return re.sub(r"\{([^}]+)\}", value, path)


def test_every_private_route_refuses_anonymous(client) -> None:  # noqa: ANN001
    checked = 0
    for route in registered_routes(client.app):
        if is_public(route.path):
            continue
        for method in route.methods:
            if method == "HEAD":
                continue
            url = _fill(route.path)
            response = client.request(method, url, follow_redirects=False)
            refused = response.status_code in (401, 403) or (
                response.status_code == 303
                and response.headers["location"].startswith("/admin/login")
            )
            assert refused, f"{method} {route.path} answered {response.status_code} to anonymous"
            checked += 1
    assert checked >= 20  # the admin pages and the researcher API are all in the walk


def test_api_refusals_ask_for_a_bearer_token(client) -> None:  # noqa: ANN001
    response = client.get("/api/v1/experiments")
    assert response.status_code == 401
    assert response.headers["www-authenticate"] == "Bearer"
    response = client.get("/api/v1/experiments", headers={"Authorization": "Bearer nope"})
    assert response.status_code == 401


def test_allow_list_has_no_stale_exact_entries(client) -> None:  # noqa: ANN001
    paths = {r.path for r in registered_routes(client.app)}
    for entry in PUBLIC_ROUTES:
        if entry.subtree:
            assert any(entry.admits(p) for p in paths), f"{entry.path} admits no route"
        else:
            assert entry.path in paths, f"allow-list entry {entry.path} matches no route"


def test_public_routes_do_not_swallow_admin_or_api() -> None:
    assert not is_public("/admin")
    assert not is_public("/admin/experiments/{slug}")
    assert not is_public("/api/v1/experiments")
    assert not is_public("/api/v1/participants")  # the bare prefix is not token-keyed
    assert is_public("/api/v1/participants/{token}/events")
    assert is_public("/p/{token}/done")
    assert not is_public("/pxyz")
