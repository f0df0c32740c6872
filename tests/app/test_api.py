"""The researcher API: bearer tokens, experiments, versions, sets, choices/events as JSON and CSV
with filters, the analysis (same numbers as the dashboard), compare, pooled, bundle, codebook."""

from __future__ import annotations

import csv
import io
import json
import zipfile

import numpy as np
import pytest
from scipy import stats as sps
from sqlalchemy import select

from app import auth
from app.analysis import stats
from app.models import AdminUser
from tests.app.test_admin_support import (
    add_choices,
    fast_argon2,  # noqa: F401 - autouse fixture
    make_admin,
    make_experiment,
)


@pytest.fixture
def api(client, session_factory):  # noqa: ANN001, ANN201
    make_admin(session_factory)
    with session_factory() as session:
        admin = session.scalar(select(AdminUser))
        _row, token = auth.create_api_token(session, admin, "tests")
        session.commit()
    client.headers["Authorization"] = f"Bearer {token}"
    return client


LEVELS_A = [0, 1, 1, 2, 2, 2, 3, 3, 3, 3, 4, 4, 5, 6, 9]
LEVELS_B = [3, 4, 5, 5, 5, 6, 6, 7, 8]


@pytest.fixture
def study(api, make_stimulus_set, session_factory):  # noqa: ANN001, ANN201
    sid = make_stimulus_set(n_levels=10, maximum_rad=0.65)
    make_experiment(session_factory, "study", [sid], exclusion_rules={"exclude_rate_changed": True})
    add_choices(
        session_factory,
        "study",
        LEVELS_A,
        comment="=HYPERLINK(1)",
        events=[("play", 0, {}), ("ended", 0, {})],
    )
    bad = add_choices(session_factory, "study", [9], events=[("ratechange", 0, {"rate": 2.0})])
    make_experiment(session_factory, "other", [sid])
    add_choices(session_factory, "other", LEVELS_B)
    return {"set_id": sid, "excluded": bad}


def test_experiments_and_sets(api, study) -> None:  # noqa: ANN001
    listed = api.get("/api/v1/experiments").json()
    assert {e["slug"] for e in listed} == {"study", "other"}
    one = api.get("/api/v1/experiments/study").json()
    assert one["versions"][0]["version"] == 1
    assert one["exclusion_rules"]["exclude_rate_changed"] is True
    conds = api.get("/api/v1/experiments/study/conditions").json()
    assert conds[0]["stimulus_set_id"] == study["set_id"]
    s = api.get(f"/api/v1/stimulus-sets/{study['set_id']}").json()
    assert s["manifest"]["set_id"] == study["set_id"]
    assert len(api.get("/api/v1/stimulus-sets").json()) == 1
    assert api.get("/api/v1/experiments/nope").status_code == 404
    assert api.get("/api/v1/stimulus-sets/0000000000000000").status_code == 404


def test_create_open_version_through_api(api, make_stimulus_set) -> None:  # noqa: ANN001
    sid = make_stimulus_set()
    body = {"title": "API study", "slug": "api-study", "consent_text": "yes"}
    r = api.post("/api/v1/experiments", json=body)
    assert r.status_code == 201, r.text
    assert api.post("/api/v1/experiments", json=body).status_code == 422
    bad = api.post("/api/v1/experiments", json={**body, "slug": "x", "design": "dance"})
    assert bad.status_code == 422 and "design" in bad.text
    assert (
        api.post("/api/v1/experiments/api-study/status", json={"status": "open"}).status_code == 422
    )  # no condition yet
    r = api.post("/api/v1/experiments/api-study/conditions", json={"stimulus_set_id": sid})
    assert r.status_code == 201
    assert (
        api.post("/api/v1/experiments/api-study/status", json={"status": "open"}).json()["status"]
        == "open"
    )
    r = api.put("/api/v1/experiments/api-study", json={**body, "consent_text": "yes v2"})
    assert r.status_code == 200
    assert [v["version"] for v in r.json()["versions"]] == [1, 2]
    assert (
        api.put("/api/v1/experiments/api-study", json={**body, "slug": "renamed"}).status_code
        == 422
    )


def test_choices_json_csv_filters(api, study) -> None:  # noqa: ANN001
    rows = api.get("/api/v1/experiments/study/choices").json()
    assert len(rows) == len(LEVELS_A) + 1
    assert sorted(r["level"] for r in rows if not r["excluded"]) == sorted(LEVELS_A)
    ex = [r for r in rows if r["excluded"]]
    assert [r["participant_id"] for r in ex] == study["excluded"]
    assert ex[0]["exclusion_reasons"] == "playback rate changed (1 times)"
    r0 = next(r for r in rows if r["level"] == 9 and not r["excluded"])
    assert r0["amplitude_rad_p2p"] == pytest.approx(0.65)
    assert r0["fraction_of_maximum"] == pytest.approx(1.0)
    assert r0["n_plays"] == 1 and r0["n_videos_ended"] == 1
    only_in = api.get("/api/v1/experiments/study/choices?excluded=false").json()
    assert len(only_in) == len(LEVELS_A)
    only_ex = api.get("/api/v1/experiments/study/choices?excluded=true").json()
    assert len(only_ex) == 1
    csv_text = api.get("/api/v1/experiments/study/choices?format=csv").text
    table = list(csv.DictReader(io.StringIO(csv_text)))
    assert len(table) == len(rows)
    assert table[0]["comment"].startswith("'=")  # no spreadsheet formula injection
    assert api.get("/api/v1/experiments/study/choices?format=xml").status_code == 422
    assert api.get("/api/v1/experiments/study/choices?since=yesterday").status_code == 422
    r = api.get(
        "/api/v1/experiments/study/choices?since=2030-01-02T00:00:00Z&until=2030-01-01T00:00:00Z"
    )
    assert r.status_code == 422 and "since" in r.text
    assert api.get("/api/v1/experiments/study/choices?since=2999-01-01T00:00:00Z").json() == []
    events = api.get("/api/v1/experiments/study/events?format=csv").text
    assert events.count("\n") == 1 + 2 * len(LEVELS_A) + 1
    assert "ratechange" in events


def test_analysis_matches_scipy_and_dashboard(api, study) -> None:  # noqa: ANN001
    rep = api.get("/api/v1/experiments/study/analysis").json()
    row = rep["conditions"][0]
    raw = np.asarray(LEVELS_A, dtype=float)  # the excluded participant is not in it
    assert row["n"] == raw.size
    assert row["mean"] == pytest.approx(raw.mean())
    assert row["sd"] == pytest.approx(raw.std(ddof=1))
    lo, hi = sps.t.interval(0.95, raw.size - 1, loc=raw.mean(), scale=sps.sem(raw))
    assert row["ci_t"] == pytest.approx([lo, hi])
    assert row["modes"] == [3]
    assert row["amplitude"]["mean"]["rad_p2p"] == pytest.approx(raw.mean() / 9 * 0.65)
    assert rep["exclusions"]["n_excluded"] == 1
    assert rep["funnel"]["chose"] == raw.size + 1
    again = api.get("/api/v1/experiments/study/analysis").json()
    assert again["conditions"][0]["ci_bootstrap"] == row["ci_bootstrap"]  # seeded
    assert api.get("/api/v1/experiments/study/analysis?half_width=0").status_code == 422
    for tiny in ("1e-10", "1e-300", "0.009"):  # below the planner's stated minimum: 422, never 500
        r = api.get(f"/api/v1/experiments/study/analysis?half_width={tiny}")
        assert r.status_code == 422 and "half_width" in r.text, tiny
    assert api.get("/api/v1/experiments/study/analysis?half_width=0.01").status_code == 200
    planned = api.get("/api/v1/experiments/study/analysis?half_width=0.5").json()
    assert planned["planner"]["requested"]["n"] == stats.sample_size_for_half_width(
        raw.std(ddof=1), 0.5
    )


def test_compare_and_pooled(api, study) -> None:  # noqa: ANN001
    r = api.get("/api/v1/analysis/compare?a=study&b=other").json()
    ref = sps.ttest_ind(LEVELS_A, LEVELS_B)
    assert r["tests"]["student"]["p"] == pytest.approx(ref.pvalue)
    welch = sps.ttest_ind(LEVELS_A, LEVELS_B, equal_var=False)
    assert r["tests"]["welch"]["p"] == pytest.approx(welch.pvalue)
    mw = sps.mannwhitneyu(LEVELS_A, LEVELS_B, method="asymptotic")
    assert r["tests"]["mann_whitney"]["p"] == pytest.approx(mw.pvalue)
    # The same choices get the same bootstrap interval on every page: the experiment's own
    # analysis and the comparison.
    own = api.get("/api/v1/experiments/study/analysis").json()["conditions"][0]
    assert r["a"]["ci_bootstrap"] == own["ci_bootstrap"] and r["a"]["n"] == own["n"]
    pooled = api.get("/api/v1/analysis/pooled?select=study&select=other").json()["pooled"]
    both = np.asarray(LEVELS_A + LEVELS_B, dtype=float)
    assert pooled["n"] == both.size and pooled["mean"] == pytest.approx(both.mean())
    assert api.get("/api/v1/analysis/compare?a=study&b=nope").status_code == 422
    assert api.get("/api/v1/analysis/compare?a=study:x&b=other").status_code == 422
    assert api.get("/api/v1/analysis/compare?a=study").status_code == 422


def _panel_pids(api) -> list[str]:  # noqa: ANN001
    rows = api.get("/api/v1/experiments/study/choices").json()
    pids = [r["prolific_pid"] for r in rows if r["prolific_pid"]]
    assert pids, "the researcher export keeps the panel ids"
    return pids


def test_bundle_and_codebook(api, study) -> None:  # noqa: ANN001
    r = api.get("/api/v1/experiments/study/bundle")
    assert r.status_code == 200 and r.headers["content-type"] == "application/zip"
    zf = zipfile.ZipFile(io.BytesIO(r.content))
    names = set(zf.namelist())
    assert {
        "choices.csv",
        "events.csv",
        "experiment.json",
        "analysis.json",
        "codebook.md",
        "codebook.json",
        "VERSION.json",
        f"manifests/{study['set_id']}.json",
    } <= names
    version = json.loads(zf.read("VERSION.json"))
    assert version["stridelab"]
    header = zf.read("choices.csv").decode().splitlines()[0].split(",")
    book = api.get("/api/v1/codebook").json()
    panel_ids = {"prolific_pid", "study_id", "session_id"}
    # Every column documented, in order; the bundle is pseudonymous (no panel ids).
    assert header == [c for c in book["choices"] if c not in panel_ids]
    assert not any(pid in zf.read("choices.csv").decode() for pid in _panel_pids(api))
    analysis = json.loads(zf.read("analysis.json"))
    assert analysis["conditions"][0]["n"] == len(LEVELS_A)


def test_data_request_through_api(api, study, session_factory) -> None:  # noqa: ANN001
    rows = api.get("/api/v1/experiments/study/choices").json()
    pid = rows[0]["prolific_pid"]
    r = api.post("/api/v1/data-requests", json={"prolific_pid": pid})
    assert r.json() == {"deleted_participants": 1}
    assert len(api.get("/api/v1/experiments/study/choices").json()) == len(rows) - 1
    assert api.post("/api/v1/data-requests", json={"prolific_pid": ""}).status_code == 422


def test_openapi_documents_the_api(api) -> None:  # noqa: ANN001
    schema = api.get("/openapi.json").json()
    assert "/api/v1/experiments/{slug}/choices" in schema["paths"]
    assert "/api/v1/experiments/{slug}/analysis" in schema["paths"]
    assert not any(p.startswith("/admin") for p in schema["paths"])


def test_hostile_input_is_4xx_never_500(api, study) -> None:  # noqa: ANN001
    big = 2**40
    for url in (
        "/api/v1/experiments/a%00b",
        "/api/v1/stimulus-sets/a%00b",
        f"/api/v1/experiments/study/choices?condition={big}",
        "/api/v1/analysis/compare?a=study%00&b=other",
        "/api/v1/analysis/pooled?select=%00",
        f"/api/v1/experiments/study/analysis?bootstrap_seed={big}",
    ):
        r = api.get(url)
        assert r.status_code in (200, 404, 422), url
    body = {"title": "T", "slug": "nul", "consent_text": "a\x00"}
    assert api.post("/api/v1/experiments", json=body).status_code == 422
    assert api.post("/api/v1/data-requests", json={"prolific_pid": "P\x00"}).status_code == 422
    assert (
        api.post(
            "/api/v1/experiments/study/conditions",
            json={"stimulus_set_id": study["set_id"], "label": "\x00"},
        ).status_code
        == 422
    )
    assert (
        api.post(
            "/api/v1/experiments",
            content=b"{not json",
            headers={"content-type": "application/json"},
        ).status_code
        == 422
    )
