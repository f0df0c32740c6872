"""What every researcher page shares: the Jinja2 templates with their filters, `render` (the
admin and the CSRF token in every page's context), the page's admin dependency, the redirect after
a form, and the bound on integer ids in paths."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from fastapi import Depends, Request
from fastapi.responses import HTMLResponse, RedirectResponse
from fastapi.templating import Jinja2Templates

from app import auth
from app.auth import require_admin
from app.models import AdminUser

# Integer ids in paths stay within the database's 32-bit integers (a larger one is a 422).
MAX_ID = 2**31 - 1

TEMPLATES = Jinja2Templates(directory=str(Path(__file__).resolve().parent.parent / "templates"))


def _fmt(value: Any, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


TEMPLATES.env.filters["fmt"] = _fmt


def render(
    request: Request, name: str, context: dict[str, Any], status_code: int = 200
) -> HTMLResponse:
    admin = getattr(request.state, "admin", None)
    ctx = {"admin": admin, "csrf_token": auth.session_csrf_token(request), **context}
    return TEMPLATES.TemplateResponse(request, name, ctx, status_code=status_code)


def page_admin(request: Request, admin: AdminUser = Depends(require_admin)) -> AdminUser:
    """The researcher, also kept on the request for `render`."""
    request.state.admin = admin
    return admin


def see_other(url: str) -> RedirectResponse:
    return RedirectResponse(url, status_code=303)
