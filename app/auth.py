"""Researcher authentication: argon2 passwords, signed session cookies, CSRF tokens, API tokens.

Sessions are stateless signed cookies (HMAC-SHA256 with the app's secret): the web tier stays
stateless (DESIGN.md, Scale). A session carries the admin id, its issue time, a random session id
and a fingerprint of the password hash, so a password change ends every session. Login always
issues a fresh session id (rotation: a cookie planted before login is never promoted). CSRF tokens
are an HMAC of the session id (or, before login, of a random pre-session nonce), so they need no
storage either. API tokens are random, shown once, stored as their sha256.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import secrets
import time
from dataclasses import dataclass
from datetime import timedelta
from urllib.parse import quote, urlsplit

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from fastapi import HTTPException, Request, Response
from sqlalchemy import select, update
from sqlalchemy.orm import Session

from app.config import Settings
from app.db import as_utc, utcnow
from app.deps import SESSION
from app.models import AdminUser, ApiToken, AuditLog

SESSION_COOKIE = "stridelab_admin"
PRE_COOKIE = "stridelab_pre"
SESSION_MAX_AGE_S = 12 * 3600
CSRF_FIELD = "csrf_token"
CSRF_HEADER = "x-csrf-token"
TOKEN_PREFIX = "slk_"
MIN_PASSWORD_LENGTH = 10
USERNAME_MAX = 80
LOCK_BASE_S = 30
LOCK_MAX_S = 15 * 60

_hasher = PasswordHasher()
# Verified against when the username is unknown, so timing does not reveal which names exist.
_DUMMY_HASH = _hasher.hash("not a password of anyone")


class AuthError(ValueError):
    """Bad account input (username, password); the message names the field."""


def hash_password(password: str) -> str:
    if len(password) < MIN_PASSWORD_LENGTH:
        raise AuthError(f"password must have at least {MIN_PASSWORD_LENGTH} characters")
    return _hasher.hash(password)


def verify_password(password_hash: str, password: str) -> bool:
    try:
        return _hasher.verify(password_hash, password)
    except (VerificationError, InvalidHashError):
        return False


def create_admin(session: Session, username: str, password: str) -> AdminUser:
    username = username.strip()
    if not username or len(username) > USERNAME_MAX or not username.isprintable():
        raise AuthError(f"username must be 1 to {USERNAME_MAX} printable characters")
    if session.scalar(select(AdminUser).where(AdminUser.username == username)) is not None:
        raise AuthError(f"username {username!r} already exists")
    admin = AdminUser(username=username, password_hash=hash_password(password), failed_logins=0)
    session.add(admin)
    session.flush()
    audit(session, admin.id, "admin_created", {"username": username})
    return admin


def audit(session: Session, admin_id: int | None, action: str, details: dict) -> None:
    session.add(AuditLog(admin_id=admin_id, action=action, details=details))


# --- signing -------------------------------------------------------------------------------


def _key(settings: Settings) -> bytes:
    return hashlib.sha256(("stridelab-admin:" + settings.resolved_secret_key()).encode()).digest()


def _sign(settings: Settings, payload: str) -> str:
    mac = hmac.new(_key(settings), payload.encode(), hashlib.sha256).digest()
    return base64.urlsafe_b64encode(mac).decode().rstrip("=")


def _b64(text: str) -> str:
    return base64.urlsafe_b64encode(text.encode()).decode().rstrip("=")


def _unb64(text: str) -> str:
    return base64.urlsafe_b64decode(text + "=" * (-len(text) % 4)).decode()


def _password_fingerprint(password_hash: str) -> str:
    return hashlib.sha256(password_hash.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class AdminSession:
    admin_id: int
    issued_at_s: int
    sid: str
    fingerprint: str
    generation: int = 0


def make_session_cookie(settings: Settings, admin: AdminUser, now_s: float | None = None) -> str:
    issued = int(now_s if now_s is not None else time.time())
    payload = _b64(
        f"{admin.id}|{issued}|{secrets.token_urlsafe(18)}|"
        f"{_password_fingerprint(admin.password_hash)}|{admin.session_generation or 0}"
    )
    return f"{payload}.{_sign(settings, payload)}"


def parse_session_cookie(
    settings: Settings, value: str | None, now_s: float | None = None
) -> AdminSession | None:
    if not value or value.count(".") != 1:
        return None
    payload, sig = value.split(".")
    if not hmac.compare_digest(sig, _sign(settings, payload)):
        return None
    try:
        uid, issued, sid, fp, generation = _unb64(payload).split("|")
        parsed = AdminSession(int(uid), int(issued), sid, fp, int(generation))
    except (ValueError, UnicodeDecodeError):
        return None
    now = now_s if now_s is not None else time.time()
    if not 0 <= now - parsed.issued_at_s <= SESSION_MAX_AGE_S:
        return None
    return parsed


def set_cookie(settings: Settings, response: Response, name: str, value: str, max_age: int) -> None:
    response.set_cookie(
        name,
        value,
        max_age=max_age,
        httponly=True,
        samesite="lax",
        secure=settings.secure_cookies,
        path="/",
    )


def csrf_token_for(settings: Settings, binding: str) -> str:
    return _sign(settings, "csrf|" + binding)


def _settings(request: Request) -> Settings:
    return request.app.state.settings


def current_session_optional(
    request: Request, session: Session
) -> tuple[AdminUser, AdminSession] | None:
    settings = _settings(request)
    parsed = parse_session_cookie(settings, request.cookies.get(SESSION_COOKIE))
    if parsed is None:
        return None
    admin = session.get(AdminUser, parsed.admin_id)
    if admin is None or _password_fingerprint(admin.password_hash) != parsed.fingerprint:
        return None
    if parsed.generation != (admin.session_generation or 0):
        return None  # ended by a logout or a password change
    return admin, parsed


def end_sessions(session: Session, admin: AdminUser, why: str) -> None:
    """End every session of the account (this browser's and any other, a stolen one too)."""
    session.execute(
        update(AdminUser)
        .where(AdminUser.id == admin.id)
        .values(session_generation=AdminUser.session_generation + 1)
        .execution_options(synchronize_session=False)
    )
    session.refresh(admin)
    audit(session, admin.id, "sessions_ended", {"why": why})


def set_password(session: Session, admin: AdminUser, new_password: str, *, why: str) -> None:
    """A new password for the account; every session of it ends."""
    admin.password_hash = hash_password(new_password)
    admin.failed_logins = 0
    admin.locked_until = None
    session.flush()
    end_sessions(session, admin, why)


def change_password(session: Session, admin: AdminUser, current: str, new: str, again: str
                    ) -> None:
    """The researcher's own change (dashboard): the current password, and the new one twice."""
    if not verify_password(admin.password_hash, current):
        raise AuthError("current_password: that is not your current password")
    if new != again:
        raise AuthError("new_password: the two new passwords differ")
    if new == current:
        raise AuthError("new_password: choose a password other than the current one")
    set_password(session, admin, new, why="password changed in the dashboard")


def current_admin_optional(request: Request, session: Session) -> AdminUser | None:
    """The logged-in researcher of this request, or None (participants, expired sessions)."""
    found = current_session_optional(request, session)
    if found is None:
        return None
    request.state.admin_session = found[1]
    return found[0]


def require_admin(request: Request, session: Session = SESSION) -> AdminUser:
    """Dependency for /admin pages: a logged-in researcher, else a redirect to the login page
    (GET) or 401 (anything else)."""
    admin = current_admin_optional(request, session)
    if admin is None:
        if request.method in ("GET", "HEAD"):
            target = request.url.path + (f"?{request.url.query}" if request.url.query else "")
            raise HTTPException(
                status_code=303,
                detail="login required",
                headers={"Location": f"/admin/login?next={quote(target, safe='')}"},
            )
        raise HTTPException(status_code=401, detail="login required")
    return admin


def session_csrf_token(request: Request) -> str:
    parsed: AdminSession | None = getattr(request.state, "admin_session", None)
    if parsed is None:
        return ""
    return csrf_token_for(_settings(request), "session|" + parsed.sid)


def _origin_of(url: str) -> str:
    parts = urlsplit(url)
    return f"{parts.scheme}://{parts.netloc}".lower() if parts.scheme and parts.netloc else ""


def check_origin(request: Request) -> None:
    """A state-changing admin request that says where it comes from (browsers send Origin on
    every POST) must come from this site: the configured base URL's origin or the request's own.
    Besides the CSRF token, this refuses a cross-site form post even if a token leaked."""
    origin = request.headers.get("origin")
    if origin is None:
        return
    allowed = {_origin_of(str(request.base_url)),
               _origin_of(request.app.state.settings.base_url)} - {""}
    if origin.strip().lower() not in allowed:
        raise HTTPException(status_code=403, detail=(
            f"origin: a request from {origin[:100]!r} is not from this site"))


async def require_csrf(request: Request) -> None:
    """Dependency for state-changing admin requests: the request comes from this site
    (`check_origin`) and the form field or X-CSRF-Token header carries this session's token.
    Runs after require_admin (which binds the session)."""
    check_origin(request)
    expected = session_csrf_token(request)
    sent = request.headers.get(CSRF_HEADER, "")
    if not sent:
        ctype = request.headers.get("content-type", "")
        if ctype.startswith(("application/x-www-form-urlencoded", "multipart/form-data")):
            form = await request.form()
            value = form.get(CSRF_FIELD, "")
            sent = value if isinstance(value, str) else ""
    if not expected or not sent or not hmac.compare_digest(expected, sent):
        raise HTTPException(
            status_code=403, detail="missing or invalid CSRF token; reload the page"
        )


def safe_next(target: str | None) -> str:
    """Only same-site admin paths are followed after login (no open redirect)."""
    if (
        target
        and target.startswith("/admin")
        and not target.startswith("//")
        and "\\" not in target
    ):
        return target
    return "/admin"


# --- login throttling ----------------------------------------------------------------------


@dataclass(frozen=True)
class LoginResult:
    admin: AdminUser | None
    locked_for_s: int = 0


def attempt_login(
    session: Session, settings: Settings, username: str, password: str
) -> LoginResult:
    """Check credentials. After `login_max_failures` failures in a row, the account is locked for
    30 s, doubling with each further failure up to 15 min; while locked, even the right password
    is refused, so guessing is slowed to a few tries per quarter hour."""
    username = username.strip()
    admin = None
    if username and len(username) <= USERNAME_MAX and username.isprintable():
        admin = session.scalar(select(AdminUser).where(AdminUser.username == username))
    now = utcnow()
    if admin is None:
        verify_password(_DUMMY_HASH, password)
        return LoginResult(None)
    # Attempts on one account take turns (a row lock on PostgreSQL, the write lock on SQLite,
    # held to the request's commit): each sees the failures and the lock of the ones before it,
    # so parallel guesses are checked no more often than sequential ones.
    session.execute(
        update(AdminUser)
        .where(AdminUser.id == admin.id)
        .values(failed_logins=AdminUser.failed_logins)
        .execution_options(synchronize_session=False)
    )
    session.refresh(admin)
    if admin.locked_until is not None and admin.locked_until > now:
        return LoginResult(None, int((admin.locked_until - now).total_seconds()) + 1)
    if verify_password(admin.password_hash, password):
        admin.failed_logins = 0
        admin.locked_until = None
        admin.last_login_at = now
        if _hasher.check_needs_rehash(admin.password_hash):
            admin.password_hash = _hasher.hash(password)
        audit(session, admin.id, "login", {})
        return LoginResult(admin)
    failures = session.execute(
        update(AdminUser)
        .where(AdminUser.id == admin.id)
        .values(failed_logins=AdminUser.failed_logins + 1)
        .returning(AdminUser.failed_logins)
        .execution_options(synchronize_session=False)
    ).scalar_one()
    session.refresh(admin)
    over = failures - settings.login_max_failures
    locked = 0
    if over >= 0:
        locked = min(LOCK_MAX_S, LOCK_BASE_S * 2 ** min(over, 20))
        admin.locked_until = now + timedelta(seconds=locked)
        audit(session, admin.id, "login_locked", {"failures": failures, "s": locked})
    return LoginResult(None, locked)


# --- API tokens ----------------------------------------------------------------------------


def _token_hash(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


TOKEN_SCOPES = ("full", "read")
TOKEN_MAX_DAYS = 3650


def create_api_token(session: Session, admin: AdminUser, name: str, *,
                     expires_in_days: int | None = None, scope: str = "full"
                     ) -> tuple[ApiToken, str]:
    """A new token; the plaintext is returned once and never stored. `expires_in_days`: it stops
    working then (None: until revoked); `scope` "read": GET requests only (exports, analysis)."""
    name = name.strip()
    if not name or len(name) > 120 or not name.isprintable():
        raise AuthError("name must be 1 to 120 printable characters")
    if scope not in TOKEN_SCOPES:
        raise AuthError(f"scope must be one of {', '.join(TOKEN_SCOPES)}")
    expires_at = None
    if expires_in_days is not None:
        if isinstance(expires_in_days, bool) or not 1 <= expires_in_days <= TOKEN_MAX_DAYS:
            raise AuthError(f"expires_in_days must be from 1 to {TOKEN_MAX_DAYS}")
        expires_at = utcnow() + timedelta(days=expires_in_days)
    plaintext = TOKEN_PREFIX + secrets.token_urlsafe(32)
    row = ApiToken(
        admin_id=admin.id, name=name, prefix=plaintext[:12], token_hash=_token_hash(plaintext),
        expires_at=expires_at, scope=scope,
    )
    session.add(row)
    session.flush()
    audit(session, admin.id, "api_token_created",
          {"token_id": row.id, "name": name, "scope": scope,
           "expires_at": expires_at.isoformat() if expires_at else None})
    return row, plaintext


def api_tokens_of(session: Session, admin: AdminUser) -> list[ApiToken]:
    """The researcher's API tokens, newest first (revoked ones too)."""
    return list(
        session.scalars(
            select(ApiToken).where(ApiToken.admin_id == admin.id).order_by(ApiToken.id.desc())
        )
    )


def revoke_api_token(session: Session, admin: AdminUser, token_id: int) -> bool:
    row = session.get(ApiToken, token_id)
    if row is None or row.admin_id != admin.id:
        return False
    if row.revoked_at is None:
        row.revoked_at = utcnow()
        audit(session, admin.id, "api_token_revoked", {"token_id": row.id})
    return True


def token_row(session: Session, plaintext: str) -> ApiToken | None:
    """The token's row when it is valid now (not revoked, not expired)."""
    row = session.scalar(select(ApiToken).where(ApiToken.token_hash == _token_hash(plaintext)))
    now = utcnow()
    if row is None or row.revoked_at is not None:
        return None
    if row.expires_at is not None and as_utc(row.expires_at) <= now:
        return None
    row.last_used_at = now
    return row


def admin_for_token(session: Session, plaintext: str) -> AdminUser | None:
    row = token_row(session, plaintext)
    return None if row is None else session.get(AdminUser, row.admin_id)


def require_api_user(request: Request, session: Session = SESSION) -> AdminUser:
    """Dependency for /api/v1 researcher endpoints: `Authorization: Bearer <token>`."""
    header = request.headers.get("authorization", "")
    scheme, _, value = header.partition(" ")
    if scheme.lower() != "bearer" or not value.strip():
        raise HTTPException(
            status_code=401,
            detail="an API token is required: Authorization: Bearer <token>",
            headers={"WWW-Authenticate": "Bearer"},
        )
    row = token_row(session, value.strip())
    admin = None if row is None else session.get(AdminUser, row.admin_id)
    if row is None or admin is None:
        raise HTTPException(
            status_code=401,
            detail="invalid, expired or revoked API token",
            headers={"WWW-Authenticate": "Bearer"},
        )
    if row.scope == "read" and request.method not in ("GET", "HEAD"):
        raise HTTPException(status_code=403, detail=(
            "this API token is read-only (exports and analysis): it may only GET"))
    return admin


def require_researcher(request: Request, session: Session = SESSION) -> AdminUser:
    """Dependency for researchers' files (/media): a dashboard session or an API token. A
    participant has neither, and sees their videos only under opaque names (participation's
    file_names)."""
    admin = current_admin_optional(request, session)
    if admin is not None:
        return admin
    if request.headers.get("authorization"):
        return require_api_user(request, session)
    raise HTTPException(
        status_code=401,
        detail=("the set files are for researchers: log in to the dashboard or send "
                "Authorization: Bearer <token>; participants get their videos from their own "
                "trial's URLs"),
        headers={"WWW-Authenticate": "Bearer"},
    )
