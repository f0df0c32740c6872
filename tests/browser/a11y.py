"""axe-core (vendored, static/vendor/axe-core) run in a page from the test: the page's own policy
allows no inline script, so the script is evaluated through the browser's protocol, as a console
would run it, and the page itself never loads it."""

from __future__ import annotations

from pathlib import Path

AXE_JS = Path(__file__).resolve().parent.parent.parent / "static/vendor/axe-core/axe.min.js"
BLOCKING = ("serious", "critical")
_RUN = """async () => {
  const result = await axe.run(document, {resultTypes: ["violations"]});
  return result.violations.map(v => ({
    id: v.id, impact: v.impact, help: v.help,
    nodes: v.nodes.slice(0, 5).map(n => n.target.join(" ") + " :: " + (n.failureSummary || ""))
  }));
}"""


def violations(page) -> list[dict]:  # noqa: ANN001
    """Every axe violation of the page as it is now (all impacts)."""
    if not page.evaluate("() => typeof window.axe !== 'undefined'"):
        page.evaluate(AXE_JS.read_text() + "\n;undefined")
    return page.evaluate(_RUN)


def assert_accessible(page, where: str) -> list[dict]:  # noqa: ANN001
    """No serious or critical violation; returns the lesser ones (for the test to report)."""
    found = violations(page)
    blocking = [v for v in found if v["impact"] in BLOCKING]
    assert not blocking, f"{where}: axe found " + "; ".join(
        f"{v['id']} ({v['impact']}): {v['help']} at {v['nodes']}" for v in blocking)
    return found
