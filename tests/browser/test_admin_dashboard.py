"""A researcher in Chromium: log in, open an experiment's results (Table 2 and the histogram,
screenshot), and see a participant's `<script>` comment shown as text, never run. The pages'
CSP (no inline scripts or styles) must hold: any violation is a console error."""

from __future__ import annotations

import pytest

from app.analysis import stats
from tests.app.test_admin_support import (
    PASSWORD,
    add_choices,
    fast_argon2,  # noqa: F401 - autouse fixture
    make_admin,
    make_experiment,
)
from tests.browser.a11y import assert_accessible

pytestmark = pytest.mark.browser

LEVELS = [0, 1, 2, 2, 3, 3, 3, 4, 4, 5, 7, 9]
XSS = '<script>window.__pwned = 1</script><img src=x onerror="window.__pwned = 2">'


def test_login_results_histogram_and_escaped_comment(
    live_server,
    open_page,
    screenshot,
    make_stimulus_set,
    session_factory,  # noqa: ANN001
) -> None:
    make_admin(session_factory, "alice", PASSWORD)
    make_experiment(session_factory, "male-1", [make_stimulus_set(n_levels=10)])
    add_choices(session_factory, "male-1", LEVELS)
    add_choices(session_factory, "male-1", [4], comment=XSS)
    base = live_server.url
    rec = open_page()
    page = rec.page

    page.goto(f"{base}/admin/experiments/male-1/results")
    page.wait_for_url(f"{base}/admin/login*")
    page.fill("input[name=username]", "alice")
    page.fill("input[name=password]", PASSWORD)
    page.click("button[type=submit]")
    page.wait_for_url(f"{base}/admin/experiments/male-1/results")

    table = page.locator("#table2")
    s = stats.describe(stats.counts_from_choices(LEVELS + [4], 10))
    row = table.locator("tbody tr").first
    assert row.locator("td").nth(0).inner_text() == str(s.n)
    assert row.locator("td").nth(1).inner_text() == f"{s.mean:.2f}"
    assert row.locator("td").nth(5).inner_text() == f"[{s.ci_low:.3f}, {s.ci_high:.3f}]"
    bars = page.locator("svg.histogram rect.bar")
    assert bars.count() == 10
    box = page.locator("svg.histogram").first.bounding_box()
    assert box and box["width"] > 200 and box["height"] > 80  # the stylesheet sized it
    # The mode's bar is the tallest and styled as such.
    assert page.locator("svg.histogram rect.bar.mode").count() == len(s.modes)
    screenshot(page, "results")
    assert_accessible(page, "results page")
    for path in ("/admin", "/admin/experiments/male-1", "/admin/experiments/male-1/edit",
                 "/admin/sets", "/admin/experiments/male-1/participants"):
        page.goto(f"{base}{path}")
        assert_accessible(page, path)

    page.goto(f"{base}/admin/experiments/male-1/participants")
    comment = page.locator("td.comment", has_text="window.__pwned")
    assert comment.count() == 1
    assert comment.inner_text() == XSS  # shown as text
    assert page.evaluate("window.__pwned === undefined")
    screenshot(page, "participants")

    # The slug's pattern compiles as the browser compiles it (the v flag, where an unescaped
    # "-" in a class is an error and the pattern would be silently ignored), and it checks.
    page.goto(f"{base}/admin/experiments/new")
    slug = page.locator("input[name=slug]")
    assert page.evaluate("p => { try { new RegExp(p, 'v'); return true } catch (e) "
                         "{ return false } }", slug.get_attribute("pattern"))
    slug.fill("a-good-slug")
    assert slug.evaluate("el => el.validity.valid")
    slug.fill("Not A Slug")
    assert slug.evaluate("el => el.validity.patternMismatch")

    # The precompute form offers only what fits the chosen source.
    page.goto(f"{base}/admin/sets")
    enabled = ("sel => Array.from(document.querySelector(sel).options)"
               ".filter(o => !o.disabled).map(o => o.value)")
    assert page.evaluate(enabled, "#job-injection") == ["sensor", "torque"]
    assert page.evaluate(enabled, "#job-limit") == ["auto", "paper-ratio", "number"]
    assert page.is_hidden("#job-limit-rad")
    page.select_option("#job-source", "clip:09_01")
    assert page.evaluate(enabled, "#job-injection") == ["kinematic"]
    assert page.input_value("#job-injection") == "kinematic"
    assert page.evaluate(enabled, "#job-limit") == ["kinematic", "paper-ratio", "number"]
    page.select_option("#job-limit", "number")
    assert page.is_visible("#job-limit-rad")
    screenshot(page, "precompute-form")

    assert rec.console_errors == []
    assert rec.foreign_requests(base) == []
