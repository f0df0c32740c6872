"""Login, sessions (rotation, cookie flags, expiry, password change), CSRF, throttling, tokens."""

from __future__ import annotations

from datetime import timedelta

from sqlalchemy import select

from app import auth
from app.db import utcnow
from app.models import AdminUser, ApiToken, AuditLog
from tests.app.test_admin_support import (
    PASSWORD,
    csrf_from,
    fast_argon2,  # noqa: F401 - autouse fixture
    login,
    make_admin,
    page_csrf,
)


def test_password_is_hashed_with_argon2(session_factory) -> None:  # noqa: ANN001
    make_admin(session_factory)
    with session_factory() as session:
        admin = session.scalar(select(AdminUser))
        assert admin.password_hash.startswith("$argon2id$")
        assert PASSWORD not in admin.password_hash


def test_short_password_and_duplicate_user_are_refused(session_factory) -> None:  # noqa: ANN001
    import pytest

    with session_factory() as session:
        with pytest.raises(auth.AuthError, match="password"):
            auth.create_admin(session, "bob", "short")
        auth.create_admin(session, "bob", PASSWORD)
        with pytest.raises(auth.AuthError, match="already exists"):
            auth.create_admin(session, "bob", PASSWORD)


def test_login_sets_a_safe_cookie_and_rotates(client, session_factory) -> None:  # noqa: ANN001
    make_admin(session_factory)
    first = login(client)
    assert first.status_code == 303 and first.headers["location"] == "/admin"
    cookie = first.headers["set-cookie"]
    assert "stridelab_admin=" in cookie
    assert "HttpOnly" in cookie and "samesite=lax" in cookie.lower()
    assert "Secure" not in cookie  # http base URL in tests; https sets Secure (below)
    value1 = client.cookies.get(auth.SESSION_COOKIE)
    assert client.get("/admin").status_code == 200
    second = login(client)
    assert second.status_code == 303
    assert client.cookies.get(auth.SESSION_COOKIE) != value1  # a fresh session id per login


def test_secure_cookie_over_https(settings) -> None:  # noqa: ANN001
    from fastapi import Response

    https = settings.model_copy(update={"base_url": "https://lab.example.org"})
    response = Response()
    auth.set_cookie(https, response, auth.SESSION_COOKIE, "v", 60)
    assert "Secure" in response.headers["set-cookie"]


def test_wrong_password_and_forged_cookie(client, session_factory) -> None:  # noqa: ANN001
    make_admin(session_factory)
    bad = login(client, password="not the password")
    assert bad.status_code == 401
    assert "Wrong username or password" in bad.text
    assert login(client, username="nobody").status_code == 401
    client.cookies.set(auth.SESSION_COOKIE, "eyJ4Ijo.forged")
    assert client.get("/admin", follow_redirects=False).status_code == 303


def test_login_form_needs_its_csrf_token(client, session_factory) -> None:  # noqa: ANN001
    make_admin(session_factory)
    client.get("/admin/login")
    response = client.post(
        "/admin/login", data={"username": "alice", "password": PASSWORD, "csrf_token": "forged"}
    )
    assert response.status_code == 403


def test_forms_need_the_session_csrf_token(client, session_factory) -> None:  # noqa: ANN001
    make_admin(session_factory)
    login(client)
    data = {"title": "T", "slug": "t1", "consent_text": "ok"}
    assert client.post("/admin/experiments", data=data).status_code == 403
    assert client.post("/admin/experiments", data=data | {"csrf_token": "x"}).status_code == 403
    token = page_csrf(client, "/admin/experiments/new")
    ok = client.post(
        "/admin/experiments", data=data | {"csrf_token": token}, follow_redirects=False
    )
    assert ok.status_code == 303


def test_repeated_failures_lock_the_account(client, session_factory, settings) -> None:  # noqa: ANN001
    make_admin(session_factory)
    for _ in range(settings.login_max_failures - 1):
        assert login(client, password="wrong password!").status_code == 401
    locked = login(client, password="wrong password!")
    assert locked.status_code == 429
    assert int(locked.headers["retry-after"]) >= auth.LOCK_BASE_S - 1
    # Even the right password is refused while locked.
    assert login(client).status_code == 429
    with session_factory() as session:
        admin = session.scalar(select(AdminUser))
        assert admin.locked_until is not None
        admin.locked_until = utcnow() - timedelta(seconds=1)
        session.commit()
    assert login(client).status_code == 303
    with session_factory() as session:
        assert session.scalar(select(AdminUser)).failed_logins == 0


def test_session_expires_and_ends_on_password_change(client, session_factory, settings) -> None:  # noqa: ANN001
    make_admin(session_factory)
    login(client)
    value = client.cookies.get(auth.SESSION_COOKIE)
    assert auth.parse_session_cookie(settings, value) is not None
    import time

    later = time.time() + auth.SESSION_MAX_AGE_S + 5
    assert auth.parse_session_cookie(settings, value, now_s=later) is None
    with session_factory() as session:
        admin = session.scalar(select(AdminUser))
        admin.password_hash = auth.hash_password("another good password")
        session.commit()
    assert client.get("/admin", follow_redirects=False).status_code == 303


def test_logout(client, session_factory) -> None:  # noqa: ANN001
    make_admin(session_factory)
    login(client)
    token = page_csrf(client)
    assert (
        client.post("/admin/logout", data={"csrf_token": token}, follow_redirects=False).status_code
        == 303
    )
    assert client.get("/admin", follow_redirects=False).status_code == 303


def test_logout_ends_the_session_on_the_server(client, session_factory) -> None:  # noqa: ANN001
    """A cookie copied before the logout (a stolen one) stops working: logout ends every session
    of the account, not just this browser's cookie."""
    make_admin(session_factory)
    login(client)
    stolen = client.cookies.get(auth.SESSION_COOKIE)
    assert stolen
    token = page_csrf(client)
    client.post("/admin/logout", data={"csrf_token": token}, follow_redirects=False)
    client.cookies.set(auth.SESSION_COOKIE, stolen)
    assert client.get("/admin", follow_redirects=False).status_code == 303
    with session_factory() as session:
        assert session.scalar(select(AdminUser)).session_generation == 1
        assert session.scalar(select(AuditLog).where(AuditLog.action == "sessions_ended"))


def test_password_change_in_the_dashboard(client, session_factory) -> None:  # noqa: ANN001
    make_admin(session_factory)
    login(client)
    old_cookie = client.cookies.get(auth.SESSION_COOKIE)

    def change(current: str, new: str, again: str):  # noqa: ANN202
        token = page_csrf(client, "/admin/password")
        return client.post("/admin/password", follow_redirects=False, data={
            "current_password": current, "new_password": new, "new_password_again": again,
            "csrf_token": token})

    wrong = change("not my password", "a new long password", "a new long password")
    assert wrong.status_code == 422 and "current_password" in wrong.text
    differ = change(PASSWORD, "a new long password", "another long password")
    assert differ.status_code == 422 and "differ" in differ.text
    short = change(PASSWORD, "short", "short")
    assert short.status_code == 422 and "at least 10" in short.text
    done = change(PASSWORD, "a new long password", "a new long password")
    assert done.status_code == 303 and done.headers["location"] == "/admin/login"
    client.cookies.set(auth.SESSION_COOKIE, old_cookie)
    assert client.get("/admin", follow_redirects=False).status_code == 303
    client.cookies.clear()
    assert login(client, password="a new long password").status_code == 303
    assert client.get("/admin", follow_redirects=False).status_code == 200


def test_next_is_kept_and_open_redirects_refused(client, session_factory) -> None:  # noqa: ANN001
    make_admin(session_factory)
    response = client.get("/admin/tokens", follow_redirects=False)
    assert response.status_code == 303
    assert response.headers["location"] == "/admin/login?next=%2Fadmin%2Ftokens"
    assert auth.safe_next("https://evil.example") == "/admin"
    assert auth.safe_next("//evil.example/admin") == "/admin"
    assert auth.safe_next("/admin/sets") == "/admin/sets"


def test_api_tokens_shown_once_hashed_revocable(client, session_factory) -> None:  # noqa: ANN001
    make_admin(session_factory)
    login(client)
    token_csrf = page_csrf(client, "/admin/tokens")
    created = client.post("/admin/tokens", data={"name": "laptop", "csrf_token": token_csrf})
    assert created.status_code == 200
    assert created.headers["cache-control"] == "no-store"
    import re

    plaintext = re.search(r'<code class="token">([^<]+)</code>', created.text).group(1)
    assert plaintext.startswith(auth.TOKEN_PREFIX)
    assert plaintext not in client.get("/admin/tokens").text  # shown once
    with session_factory() as session:
        row = session.scalar(select(ApiToken))
        assert row.token_hash != plaintext and len(row.token_hash) == 64
        token_id = row.id
    headers = {"Authorization": f"Bearer {plaintext}"}
    assert client.get("/api/v1/experiments", headers=headers).status_code == 200
    revoke_csrf = csrf_from(client.get("/admin/tokens").text)
    assert (
        client.post(
            f"/admin/tokens/{token_id}/revoke",
            data={"csrf_token": revoke_csrf},
            follow_redirects=False,
        ).status_code
        == 303
    )
    assert client.get("/api/v1/experiments", headers=headers).status_code == 401
    with session_factory() as session:
        actions = set(session.scalars(select(AuditLog.action)))
    assert {"api_token_created", "api_token_revoked", "login"} <= actions


def test_parallel_wrong_passwords_are_checked_no_more_than_the_limit(
        session_factory, settings) -> None:  # noqa: ANN001
    """30 wrong passwords at the same instant (each its own browser): the failures are counted
    without a lost update, and no more than `login_max_failures` passwords are checked before the
    account locks (the others are refused as locked, 429)."""
    import threading
    import time

    from fastapi.testclient import TestClient

    from app.main import create_app

    make_admin(session_factory)
    # The logins take turns on the account's row: on a busy machine 30 of them can queue for
    # longer than the default wait for a connection, which this test is not about.
    app = create_app(settings.model_copy(update={"db_pool_timeout_s": 120.0}))
    n = 30
    # A thread that fails before the barrier breaks it for all (never a hang), and says why.
    barrier = threading.Barrier(n, timeout=120)
    statuses: list[int] = [0] * n
    errors: list[str] = []

    def attempt(k: int) -> None:
        try:
            with TestClient(app) as c:
                page = c.get("/admin/login")
                token = csrf_from(page.text)
                barrier.wait()
                # A 503 (the database busy past its timeout on a loaded machine) says "try again"
                # and checked nothing; the browser's user would retry, and so does this one.
                for _try in range(50):
                    statuses[k] = c.post("/admin/login", data={
                        "username": "alice", "password": "wrong password!", "csrf_token": token},
                        follow_redirects=False).status_code
                    if statuses[k] != 503:
                        break
                    time.sleep(0.2)
        except Exception as exc:  # noqa: BLE001 - reported below
            errors.append(f"{k}: {type(exc).__name__}: {exc}"[:300])
            barrier.abort()

    threads = [threading.Thread(target=attempt, args=(k,)) for k in range(n)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=300)
    app.state.engine.dispose()
    assert not errors, errors
    checked = statuses.count(401) + 1  # the failure that locks answers 429 too
    assert sorted(set(statuses)) == [401, 429], statuses
    assert checked == settings.login_max_failures, statuses
    with session_factory() as session:
        admin = session.scalar(select(AdminUser))
        assert admin.failed_logins == settings.login_max_failures
        assert admin.locked_until is not None


def test_api_tokens_expire_and_read_only_ones_only_get(client, session_factory) -> None:  # noqa: ANN001
    from app.db import utcnow

    make_admin(session_factory)
    with session_factory() as session:
        admin = session.scalar(select(AdminUser))
        expiring, expiring_token = auth.create_api_token(session, admin, "a day",
                                                         expires_in_days=1)
        _read, read_token = auth.create_api_token(session, admin, "reader", scope="read")
        session.commit()
        expiring_id = expiring.id
    reader = {"Authorization": f"Bearer {read_token}"}
    assert client.get("/api/v1/experiments", headers=reader).status_code == 200
    refused = client.post("/api/v1/experiments", headers=reader,
                          json={"title": "t", "slug": "by-reader"})
    assert refused.status_code == 403 and "read-only" in refused.json()["detail"]
    day = {"Authorization": f"Bearer {expiring_token}"}
    assert client.get("/api/v1/experiments", headers=day).status_code == 200
    with session_factory() as session:
        session.get(ApiToken, expiring_id).expires_at = utcnow() - timedelta(seconds=1)
        session.commit()
    expired = client.get("/api/v1/experiments", headers=day)
    assert expired.status_code == 401 and "expired" in expired.json()["detail"]
    with session_factory() as session:
        admin = session.scalar(select(AdminUser))
        for bad in ({"expires_in_days": 0}, {"expires_in_days": 5000}, {"scope": "admin"}):
            try:
                auth.create_api_token(session, admin, "bad", **bad)
            except auth.AuthError as exc:
                assert str(exc).split()[0] in ("expires_in_days", "scope")
            else:
                raise AssertionError(f"{bad} was accepted")
