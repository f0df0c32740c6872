"""Security properties that cut across the app: headers on every kind of response, body-size
limits, participant isolation and token entropy, escaping of researcher-written texts, and no
secret in any log line."""

from __future__ import annotations

import logging
import re

import pytest

from tests.app.test_participation_support import consent_form, make_experiment, token_of

CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self'; media-src 'self' blob:; "
    "frame-ancestors 'none'"
)


def _enrol(client, slug: str, pid: str) -> str:  # noqa: ANN001
    client.cookies.clear()
    response = client.post(
        f"/e/{slug}?PROLIFIC_PID={pid}",
        data=consent_form(PROLIFIC_PID=pid),
        follow_redirects=False,
    )
    assert response.status_code == 303, response.text
    return token_of(response.headers["location"])


def test_headers_on_pages_api_errors_media_and_static(
    client,
    session_factory,
    make_stimulus_set,  # noqa: ANN001
) -> None:
    set_id = make_stimulus_set()
    make_experiment(session_factory, [set_id], slug="hdr")
    token = _enrol(client, "hdr", "pid-hdr")
    responses = {
        "consent page": client.get("/e/hdr?PROLIFIC_PID=other"),
        "choice page": client.get(f"/p/{token}"),
        "api": client.get(f"/api/v1/participants/{token}"),
        "api 404": client.get("/api/v1/participants/" + "x" * 43),
        "page 404": client.get("/no/such/page"),
        "media": client.get(f"/media/{set_id}/level-00.jpg"),
        "static": client.get("/static/js/participation.js"),
        "admin login": client.get("/admin/login"),
        "anonymous api": client.get("/api/v1/experiments"),
    }
    for name, response in responses.items():
        assert response.status_code < 500, name
        assert response.headers.get("content-security-policy") == CSP, name
        assert response.headers.get("x-content-type-options") == "nosniff", name
        assert response.headers.get("referrer-policy"), name


def test_request_bodies_are_capped(client, session_factory, make_stimulus_set, settings) -> None:  # noqa: ANN001
    make_experiment(session_factory, [make_stimulus_set()], slug="cap")
    token = _enrol(client, "cap", "pid-cap")
    huge_comment = "x" * (settings.max_body_bytes + 10)
    response = client.post(
        f"/api/v1/participants/{token}/choice",
        json={"id": "abcdefgh12", "position": 0, "comment": huge_comment},
    )
    assert response.status_code == 413
    assert "larger than" in response.json()["detail"]
    # A long but acceptable-size comment over the field's own limit is a 422 naming the field.
    response = client.post(
        f"/api/v1/participants/{token}/choice",
        json={"id": "abcdefgh12", "position": 0, "comment": "y" * 6000},
    )
    assert response.status_code == 422 and "comment" in response.text
    too_many = {
        "events": [
            {"id": f"ev{i:08d}", "type": "play", "position": 0}
            for i in range(settings.max_event_batch + 1)
        ]
    }
    response = client.post(f"/api/v1/participants/{token}/events", json=too_many)
    assert response.status_code in (413, 422)
    # Nothing was stored by the refused requests.
    state = client.get(f"/api/v1/participants/{token}").json()
    assert state["chosen_position"] is None


def test_participant_tokens_are_long_and_isolated(
    client,
    session_factory,
    make_stimulus_set,  # noqa: ANN001
) -> None:
    make_experiment(session_factory, [make_stimulus_set()], slug="iso", display_order="shuffled")
    first = _enrol(client, "iso", "pid-a")
    second = _enrol(client, "iso", "pid-b")
    for token in (first, second):
        # URL-safe base64: 6 bits a character; at least 128 bits of randomness.
        assert len(token) * 6 >= 128, token
    assert first != second
    assert (
        client.post(
            f"/api/v1/participants/{first}/choice", json={"id": "choice-a-1", "position": 1}
        ).status_code
        == 201
    )
    # The second participant's state does not show the first one's choice, and a guessed or
    # truncated token reaches nothing.
    assert client.get(f"/api/v1/participants/{second}").json()["chosen_position"] is None
    assert client.get(f"/api/v1/participants/{first[:-1]}").status_code == 404
    assert (
        client.post(
            f"/api/v1/participants/{first[:-2]}xx/choice", json={"id": "choice-x-1", "position": 0}
        ).status_code
        == 404
    )


def test_researcher_texts_are_escaped(client, session_factory, make_stimulus_set) -> None:  # noqa: ANN001
    make_experiment(
        session_factory,
        [make_stimulus_set()],
        slug="xss",
        consent_text='<script>alert("c")</script> & <img src=x onerror=alert(1)>',
        instructions_text="<script>alert('i')</script>",
    )
    page = client.get("/e/xss?PROLIFIC_PID=p1")
    assert page.status_code == 200
    assert "<script>alert" not in page.text
    assert "&lt;script&gt;" in page.text
    assert "<img src=x" not in page.text


def test_no_secret_in_logs(
    client,
    session_factory,
    caplog: pytest.LogCaptureFixture,  # noqa: ANN001
) -> None:
    from app.auth import create_admin, create_api_token

    password = "a-very-secret-password-42"
    with session_factory() as session:
        admin = create_admin(session, "logger", password)
        _row, api_token = create_api_token(session, admin, "log test")
        session.commit()
    caplog.set_level(logging.DEBUG)
    page = client.get("/admin/login")
    csrf = re.search(r'name="csrf_token" value="([^"]+)"', page.text)
    form = {"username": "logger", "password": password}
    if csrf:
        form["csrf_token"] = csrf.group(1)
    client.post("/admin/login", data=form, follow_redirects=False)
    client.post("/admin/login", data={**form, "password": password + "x"}, follow_redirects=False)
    client.get("/api/v1/experiments", headers={"Authorization": f"Bearer {api_token}"})
    client.get("/api/v1/experiments", headers={"Authorization": f"Bearer {api_token}x"})
    text = "\n".join(r.getMessage() for r in caplog.records)
    assert password not in text
    assert api_token not in text


def test_api_docs_load_nothing_from_the_internet(client) -> None:  # noqa: ANN001
    page = client.get("/docs")
    assert page.status_code == 200
    refs = re.findall(r'(?:src|href)="([^"]+)"', page.text)
    assert refs and all(ref.startswith("/") for ref in refs), refs
    for ref in refs:
        assert client.get(ref).status_code == 200, ref
    assert "<script>" not in page.text.replace(" ", "")  # the CSP allows no inline script


def test_hsts_only_when_the_base_url_is_https(settings) -> None:  # noqa: ANN001
    from fastapi.testclient import TestClient

    from app.main import create_app

    with TestClient(create_app(settings)) as plain:
        assert "strict-transport-security" not in plain.get("/health/live").headers
    secure = settings.model_copy(update={"base_url": "https://study.example.org"})
    with TestClient(create_app(secure)) as c:
        assert c.get("/health/live").headers["strict-transport-security"].startswith(
            "max-age=31536000")


def test_admin_posts_from_another_site_are_refused(client, session_factory) -> None:  # noqa: ANN001
    from tests.app.test_admin_support import login, make_admin, page_csrf

    make_admin(session_factory)
    assert login(client).status_code == 303
    admin_client = client
    token = page_csrf(admin_client, "/admin/experiments/new")
    data = {"title": "T", "slug": "from-elsewhere", "csrf_token": token}
    foreign = admin_client.post("/admin/experiments", data=data, follow_redirects=False,
                                headers={"Origin": "https://evil.example"})
    assert foreign.status_code == 403 and "origin" in foreign.text
    same = admin_client.post("/admin/experiments", data=data, follow_redirects=False,
                             headers={"Origin": "http://testserver"})
    assert same.status_code == 303
    login_page = admin_client.get("/admin/login")
    assert admin_client.post("/admin/login", data={"username": "a", "password": "b"},
                             headers={"Origin": "https://evil.example"}).status_code == 403
    assert login_page.status_code in (200, 303)
