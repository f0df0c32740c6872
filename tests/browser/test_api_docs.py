"""/docs in Chromium: the vendored Swagger UI 5 reads the OpenAPI 3.1 document FastAPI writes and
shows the operations, under the pages' CSP (a violation is a console error), loading nothing
from outside the server."""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.browser


def test_the_api_docs_show_the_operations(live_server, open_page, screenshot) -> None:  # noqa: ANN001
    rec = open_page()
    page = rec.page
    base = live_server.url
    assert page.request.get(f"{base}/openapi.json").json()["openapi"].startswith("3.1")
    page.goto(f"{base}/docs")
    page.wait_for_selector(".opblock", timeout=20_000)
    operations = page.locator(".opblock").count()
    assert operations > 20, operations
    assert page.locator(".opblock-summary-path", has_text="/api/v1/experiments/{slug}/psychophysics"
                        ).count() == 1
    assert page.locator(".version-stamp, .info .title").first.is_visible()
    assert "Unable to render this definition" not in page.content()
    screenshot(page, "api-docs")
    assert rec.console_errors == [], rec.console_errors
    assert rec.foreign_requests(base) == []
