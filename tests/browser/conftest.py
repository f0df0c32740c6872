"""Playwright driving Debian's Chromium (`/usr/bin/chromium`), headless.

With CI=true a missing browser is a failure, never a skip (`make test` installs it when it runs
as root). Every page records its console errors (a CSP violation is one) and every request, so a
test can assert that nothing came from the internet. Screenshots go under `test-artifacts/`.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

CHROMIUM = Path(os.environ.get("STRIDELAB_CHROMIUM", "/usr/bin/chromium"))
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]
REPO_ROOT = Path(__file__).resolve().parent.parent.parent
ARTIFACTS = REPO_ROOT / "test-artifacts"
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")
PHONE = {
    "viewport": {"width": 390, "height": 844},
    "device_scale_factor": 3,
    "is_mobile": True,
    "has_touch": True,
}
DESKTOP = {"viewport": {"width": 1280, "height": 900}}


@pytest.fixture(scope="session")
def browser() -> Iterator[object]:
    if not CHROMIUM.is_file():
        message = f"Chromium not found at {CHROMIUM} (apt-get install -y chromium)"
        if IN_CI:
            pytest.fail(message)
        pytest.skip(message)
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as exc:  # pragma: no cover - the dev extra installs it
        if IN_CI:
            pytest.fail(f"playwright is not installed: {exc}")
        pytest.skip(f"playwright is not installed: {exc}")
    with sync_playwright() as playwright:
        launched = playwright.chromium.launch(
            executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS
        )
        yield launched
        launched.close()


@dataclass
class PageRecord:
    """What a page did that the test may check afterwards."""

    page: object
    console_errors: list[str] = field(default_factory=list)
    requests: list[str] = field(default_factory=list)
    failed_responses: list[str] = field(default_factory=list)

    def console_message(self, msg) -> None:  # noqa: ANN001
        if msg.type != "error":
            return
        where = (msg.location or {}).get("url", "")
        self.console_errors.append(f"{msg.text} ({where})")

    def foreign_requests(self, origin: str) -> list[str]:
        return [
            url
            for url in self.requests
            if not (url.startswith(origin + "/") or url.startswith(("blob:", "data:")))
        ]


def _artifact_name(nodeid: str, name: str) -> str:
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", nodeid.split("::")[-1])
    return f"{stem}-{name}.png"


@pytest.fixture
def open_page(browser, request: pytest.FixtureRequest) -> Iterator[Callable[..., PageRecord]]:  # noqa: ANN001
    """`open_page(phone=False)`: a fresh browser context (its own cookies and storage, so its own
    'browser' to stridelab) and page; closed after the test."""
    contexts = []

    def make(*, phone: bool = False, viewport: dict[str, int] | None = None) -> PageRecord:
        options = dict(PHONE if phone else DESKTOP)
        if viewport is not None:
            options["viewport"] = viewport
        context = browser.new_context(**options)
        context.set_default_timeout(15_000)
        contexts.append(context)
        page = context.new_page()
        record = PageRecord(page)
        page.on("console", lambda msg: record.console_message(msg))
        page.on("pageerror", lambda exc: record.console_errors.append(str(exc)))
        page.on("request", lambda req: record.requests.append(req.url))
        page.on(
            "response",
            lambda res: (
                record.failed_responses.append(f"{res.status} {res.url}")
                if res.status >= 400
                else None
            ),
        )
        return record

    yield make
    for context in contexts:
        context.close()


@pytest.fixture
def screenshot(request: pytest.FixtureRequest) -> Callable[[object, str], Path]:
    """`screenshot(page, name)` saves a full-page PNG under test-artifacts/ and returns its path."""
    ARTIFACTS.mkdir(exist_ok=True)

    def take(page, name: str) -> Path:  # noqa: ANN001
        path = ARTIFACTS / _artifact_name(request.node.nodeid, name)
        page.screenshot(path=str(path), full_page=True)
        return path

    return take
