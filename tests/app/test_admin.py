"""Admin pages: experiments (create, edit, versions, conditions, open and close, preview), results,
participants, data deletion by Prolific PID, stimulus-set pages; bad input is a 4xx."""

from __future__ import annotations

import pytest
from sqlalchemy import func, select

from app.analysis import stats
from app.models import AuditLog, Choice, Condition, ExperimentVersion, Participant, ViewEvent
from tests.app.test_admin_support import (
    add_choices,
    fast_argon2,  # noqa: F401 - autouse fixture
    login,
    make_admin,
    make_experiment,
    page_csrf,
)


@pytest.fixture
def admin_client(client, session_factory):  # noqa: ANN001, ANN201
    make_admin(session_factory)
    assert login(client).status_code == 303
    return client


def _form(client, url: str, data: dict, csrf_page: str = "/admin"):  # noqa: ANN001, ANN202
    return client.post(
        url, data={**data, "csrf_token": page_csrf(client, csrf_page)}, follow_redirects=False
    )


def test_create_edit_open_version(admin_client, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    c = admin_client
    bad = _form(c, "/admin/experiments", {"title": "T", "slug": "Bad Slug!"})
    assert bad.status_code == 422 and "slug" in bad.text and "lower-case" in bad.text
    bad = _form(
        c, "/admin/experiments", {"title": "T", "slug": "ok", "redirect_url": "http://x.example"}
    )
    assert bad.status_code == 422 and "https://" in bad.text
    bad = _form(
        c, "/admin/experiments", {"title": "T", "slug": "ok", "assignment_timeout_min": "soon"}
    )
    assert bad.status_code == 422 and "assignment_timeout_min" in bad.text
    ok = _form(
        c,
        "/admin/experiments",
        {
            "title": "Male runner",
            "slug": "male-1",
            "consent_text": "I agree v1",
            "completion_code": "C0DE",
            "require_all_ended": "on",
        },
    )
    assert ok.status_code == 303 and ok.headers["location"] == "/admin/experiments/male-1"
    dup = _form(c, "/admin/experiments", {"title": "Again", "slug": "male-1"})
    assert dup.status_code == 422 and "already exists" in dup.text

    # Opening needs a condition.
    r = _form(c, "/admin/experiments/male-1/open", {})
    assert r.status_code == 303 and "error=" in r.headers["location"]
    page = c.get(r.headers["location"])
    assert "add at least one stimulus set" in page.text

    set_id = make_stimulus_set()
    r = _form(
        c,
        "/admin/experiments/male-1/conditions",
        {"stimulus_set_id": set_id, "label": "seed 1", "target_n": "10"},
    )
    assert r.status_code == 303 and "error" not in r.headers["location"]
    r = _form(c, "/admin/experiments/male-1/conditions", {"stimulus_set_id": "nothex"})
    assert "error=" in r.headers["location"]

    page = c.get("/admin/experiments/male-1")
    assert "PROLIFIC_PID={{%PROLIFIC_PID%}}&amp;STUDY_ID={{%STUDY_ID%}}" in page.text
    assert "every offered video watched to its end" in page.text
    # Before opening, edits stay in version 1.
    edit = {
        "title": "Male runner",
        "consent_text": "I agree v1b",
        "completion_code": "C0DE",
        "require_all_ended": "on",
    }
    assert _form(c, "/admin/experiments/male-1/edit", edit).status_code == 303
    assert _form(c, "/admin/experiments/male-1/open", {}).headers["location"] == (
        "/admin/experiments/male-1"
    )
    # After opening, a change makes version 2 and version 1 is kept as it was.
    edit["consent_text"] = "I agree v2"
    assert _form(c, "/admin/experiments/male-1/edit", edit).status_code == 303
    with session_factory() as session:
        versions = list(
            session.scalars(select(ExperimentVersion).order_by(ExperimentVersion.version))
        )
    assert [v.version for v in versions] == [1, 2]
    assert versions[0].consent_text == "I agree v1b"
    assert versions[1].consent_text == "I agree v2"
    assert versions[0].snapshot["conditions"][0]["stimulus_set_id"] == set_id
    # An edit that changes nothing makes no version.
    assert _form(c, "/admin/experiments/male-1/edit", edit).status_code == 303
    with session_factory() as session:
        assert session.scalar(select(func.count()).select_from(ExperimentVersion)) == 2
    assert _form(c, "/admin/experiments/male-1/close", {}).status_code == 303
    assert "closed" in c.get("/admin/experiments/male-1").text
    preview = c.get("/admin/experiments/male-1/preview", follow_redirects=False)
    assert preview.headers["location"] == "/e/male-1?preview=1"


def test_bad_input_is_4xx(admin_client) -> None:  # noqa: ANN001
    c = admin_client
    assert c.get("/admin/experiments/nope").status_code == 404
    assert c.get("/admin/experiments/nope/results").status_code == 404
    assert c.get("/admin/sets/0123456789abcdef").status_code == 404
    assert c.get("/admin/jobs/999.json").status_code == 404
    assert c.get("/admin/jobs/abc.json").status_code == 422
    assert _form(c, "/admin/experiments/nope/open", {}).status_code == 404
    assert _form(c, "/admin/tokens/99/revoke", {}).status_code == 404
    assert _form(c, "/admin/tokens", {"name": ""}).status_code == 422
    assert _form(c, "/admin/data-requests", {"prolific_pid": " "}).status_code == 422
    assert c.get("/admin/compare?a=nope&b=other").status_code == 422
    assert c.get("/admin/experiments/nope/export.xml").status_code == 404


PAPER_EXP1 = [0] * 4 + [1] * 3 + [2] * 5 + [3] * 6 + [4] * 4 + [5] * 2 + [6] * 3 + [7] * 2 + [9]


def test_results_page_table2_histogram_exclusions(
    admin_client,
    make_stimulus_set,  # noqa: ANN001
    session_factory,
) -> None:
    set_a = make_stimulus_set(n_levels=10)
    set_b = make_stimulus_set(n_levels=10)
    make_experiment(
        session_factory, "exp", [set_a, set_b], exclusion_rules={"require_all_ended": True}
    )
    all_ended = [("play", k, {}) for k in range(10)] + [("ended", k, {}) for k in range(10)]
    add_choices(session_factory, "exp", PAPER_EXP1, condition_index=0, events=all_ended)
    add_choices(session_factory, "exp", [4, 5, 5, 6], condition_index=1, events=all_ended)
    # Preview participants and excluded participants are not counted.
    add_choices(
        session_factory, "exp", [9, 9, 9], condition_index=0, preview=True, events=all_ended
    )
    excluded = add_choices(
        session_factory, "exp", [8, 8], condition_index=0, events=[("ended", 0, {})]
    )
    page = admin_client.get("/admin/experiments/exp/results")
    assert page.status_code == 200
    # Plays per video name each condition by its label, not its id.
    plays = page.text.split("Plays per video", 1)[1].split("</table>", 1)[0]
    with session_factory() as session:
        labels = [c.label for c in session.scalars(select(Condition))]
    assert labels and all(labels) and all(f"<td>{lb}</td>" in plays for lb in labels), plays[:300]
    assert "<td>condition " not in plays
    s = stats.describe(stats.counts_from_choices(PAPER_EXP1, 10))
    assert f"<td>{s.n}</td>" in page.text
    assert f"{s.mean:.2f}" in page.text and f"{s.sd:.2f}" in page.text
    assert f"[{s.ci_low:.3f}, {s.ci_high:.3f}]" in page.text
    pooled = stats.describe(stats.counts_from_choices(PAPER_EXP1 + [4, 5, 5, 6], 10))
    assert f"{pooled.mean:.2f}" in page.text
    assert page.text.count('<svg xmlns="http://www.w3.org/2000/svg" class="histogram"') == 3
    assert "watched 1 of 10 videos to the end" in page.text
    for pid in excluded:
        assert f"<td>{pid}</td>" in page.text
    assert "Student" in page.text and "Mann" in page.text
    # The funnel counts real participants only (not the 3 previews).
    assert f"<td>{len(PAPER_EXP1) + 4 + 2}</td>" in page.text
    planned = admin_client.get("/admin/experiments/exp/results?half_width=0.5")
    n_needed = stats.sample_size_for_half_width(pooled.sd, 0.5)
    assert f"<td>±0.5</td><td>{n_needed}</td>" in planned.text
    assert admin_client.get("/admin/experiments/exp/results?half_width=-1").status_code == 422
    assert admin_client.get("/admin/experiments/exp/results?half_width=x").status_code == 422


def test_comment_is_escaped(admin_client, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    make_experiment(session_factory, "xss", [make_stimulus_set()])
    add_choices(session_factory, "xss", [1], comment="<script>alert(1)</script>")
    page = admin_client.get("/admin/experiments/xss/participants")
    assert "<script>alert(1)</script>" not in page.text
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in page.text


def test_compare_page(admin_client, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    sid = make_stimulus_set(n_levels=10)
    make_experiment(session_factory, "one", [sid])
    make_experiment(session_factory, "two", [sid])
    a = PAPER_EXP1
    b = [1, 4, 5, 5, 6, 2, 7, 3, 5, 2]
    add_choices(session_factory, "one", a)
    add_choices(session_factory, "two", b)
    page = admin_client.get("/admin/compare?a=one&b=two")
    assert page.status_code == 200
    ref = stats.t_test(
        stats.counts_from_choices(a, 10), stats.counts_from_choices(b, 10), equal_var=True
    )
    assert f"p = {ref.p:.3f}" in page.text


def test_delete_by_prolific_pid(admin_client, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    make_experiment(session_factory, "del", [make_stimulus_set()])
    ids = add_choices(session_factory, "del", [0, 1], events=[("play", 0, {})])
    with session_factory() as session:
        pid = session.get(Participant, ids[0]).prolific_pid
    r = _form(admin_client, "/admin/data-requests", {"prolific_pid": pid})
    assert r.status_code == 303 and r.headers["location"].endswith("done=1")
    with session_factory() as session:
        assert session.get(Participant, ids[0]) is None
        assert session.get(Participant, ids[1]) is not None
        assert session.scalar(select(func.count()).select_from(Choice)) == 1
        assert session.scalar(select(func.count()).select_from(ViewEvent)) == 1
        log = session.scalar(select(AuditLog).where(AuditLog.action == "participant_data_deleted"))
        assert log.details["participants"] == 1
        assert pid not in str(log.details)


def test_set_page_shows_levels_and_videos(admin_client, make_stimulus_set) -> None:  # noqa: ANN001
    sid = make_stimulus_set(n_levels=3)
    page = admin_client.get(f"/admin/sets/{sid}")
    assert page.status_code == 200
    assert page.text.count(f'<video class="stimulus" src="/media/{sid}/') == 3
    assert "Scale table" in page.text
    # Each check is explained in a sentence.
    for check in ("Fell", "RMS arm deviation", "Speed", "Foot skate", "Penetration"):
        assert f"<dt>{check}</dt><dd>" in page.text
    assert "at the same gait phase" in page.text
    assert admin_client.get(f"/media/{sid}/level-00.mp4").status_code == 200
    assert sid in admin_client.get("/admin/sets").text


def test_every_page_renders(admin_client, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    sid = make_stimulus_set()
    make_experiment(session_factory, "pages", [sid])
    add_choices(session_factory, "pages", [0, 1, 2])
    # No choices, one choice, all choices equal, no conditions: pages render, no 500.
    make_experiment(session_factory, "empty", [sid])
    make_experiment(session_factory, "one", [sid])
    add_choices(session_factory, "one", [2])
    make_experiment(session_factory, "same", [sid])
    add_choices(session_factory, "same", [1, 1, 1, 1, 1])
    make_experiment(session_factory, "bare", [])
    for slug in ("empty", "one", "same", "bare"):
        assert admin_client.get(f"/admin/experiments/{slug}/results").status_code == 200, slug
        assert admin_client.get(f"/admin/compare?a={slug}&b=pages").status_code in (200, 422)
    reserved = _form(admin_client, "/admin/experiments", {"title": "T", "slug": "new"})
    assert reserved.status_code == 422 and "reserved" in reserved.text
    for url in (
        "/admin",
        "/admin/experiments/new",
        "/admin/experiments/pages",
        "/admin/experiments/pages/edit",
        "/admin/experiments/pages/results",
        "/admin/experiments/pages/participants",
        "/admin/compare",
        "/admin/sets",
        "/admin/tokens",
        "/admin/data-requests",
    ):
        r = admin_client.get(url)
        assert r.status_code == 200, url
        assert "<script>" not in r.text and " style=" not in r.text, url  # CSP: no inline
    csv = admin_client.get("/admin/experiments/pages/export.csv")
    assert csv.status_code == 200 and csv.text.count("\n") == 4
    z = admin_client.get("/admin/experiments/pages/export.zip")
    assert z.status_code == 200 and z.content[:2] == b"PK"


def test_precompute_job_start_progress_cancel(admin_client, session_factory, monkeypatch) -> None:  # noqa: ANN001
    from app import jobs
    from app.models import PrecomputeJob

    started = []
    monkeypatch.setattr(jobs, "start_detached_worker", lambda settings: started.append(1))
    c = admin_client
    page = c.get("/admin/sets")
    # The form's defaults are a valid set (a runner with sensor noise and its stability limit),
    # every clip of the mocap folder is offered, and each option says which source it fits.
    assert 'value="runner:male" selected' in page.text and 'value="clip:09_01"' in page.text
    assert 'value="kinematic" data-for="clip"' in page.text
    assert 'value="auto" data-for="runner" selected' in page.text
    defaults = {"source": "runner:male", "noise": "in_phase_sine", "injection": "sensor",
                "limit": "auto", "levels": "10", "seed": "1", "duration_s": "10", "fps": "30",
                "size": "640x480"}
    for change, field in (({"levels": "many"}, "levels"), ({"source": "clip:nope"}, "source"),
                          ({"source": "clip:09_01"}, "injection"),
                          ({"source": "clip:09_01", "injection": "kinematic"}, "limit"),
                          ({"limit": "number", "limit_rad": "lots"}, "limit_rad"),
                          ({"size": "big"}, "size"), ({"levels": "1"}, "levels"),
                          ({"pad_to_same_size": "maybe"}, "pad_to_same_size"),
                          ({"style": "cartoon"}, "style")):
        bad = _form(c, "/admin/jobs", {**defaults, **change}, "/admin/sets")
        assert bad.status_code == 422, (change, bad.text[:200])
        # The errors are on the form, which keeps what was typed.
        assert 'id="job-errors"' in bad.text and f"{field}:" in bad.text, change
        assert 'id="precompute-form"' in bad.text
    kept = _form(c, "/admin/jobs", {**defaults, "levels": "many", "title": "keep me"},
                 "/admin/sets")
    assert 'value="keep me"' in kept.text and 'value="many"' in kept.text
    assert started == []
    ok = _form(
        c,
        "/admin/jobs",
        {**defaults, "levels": "3", "limit": "number", "limit_rad": "0.5", "seed": "2",
         "title": "three levels"},
        "/admin/sets",
    )
    assert ok.status_code == 303, ok.text
    assert started == [1]
    clip = _form(c, "/admin/jobs", {**defaults, "source": "clip:09_01", "injection": "kinematic",
                                    "limit": "paper-ratio", "pad_to_same_size": "yes",
                                    "style": "point_light", "view": "fixed",
                                    "control": "mirrored"},
                 "/admin/sets")
    assert clip.status_code == 303, clip.text
    with session_factory() as session:
        job, clip_job = session.scalars(select(PrecomputeJob).order_by(PrecomputeJob.id))
        assert job.args == {
            "runner": "male", "noise": "in_phase_sine", "injection": "sensor", "levels": 3,
            "limit": 0.5, "seed": 2, "duration_s": 10.0, "fps": 30, "width": 640,
            "height": 480, "title": "three levels",
        }
        assert clip_job.args["mocap"].endswith("09_01.bvh")
        assert clip_job.args["limit"] == "paper-ratio"
        assert clip_job.args["pad_to_same_size"] is True and "pad_to_same_size" not in job.args
        assert (clip_job.args["style"], clip_job.args["view"], clip_job.args["control"]) == (
            "point_light", "fixed", "mirrored") and "style" not in job.args
        job_id = job.id
    status = c.get(f"/admin/jobs/{job_id}.json").json()
    assert status["state"] == "queued" and status["fraction"] == 0.0
    page = c.get("/admin/sets")
    assert f'data-job="{job_id}" data-state="queued"' in page.text
    assert _form(c, f"/admin/jobs/{job_id}/cancel", {}, "/admin/sets").status_code == 303
    assert c.get(f"/admin/jobs/{job_id}.json").json()["state"] == "cancelled"
    assert _form(c, "/admin/jobs/999/cancel", {}, "/admin/sets").status_code == 404


def test_pooled_rows_the_papers_all(admin_client, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    sid = make_stimulus_set(n_levels=10)
    groups = {"e1": [1, 2, 3, 3, 4], "e2": [2, 5, 5, 6], "e3": [0, 3, 2, 2]}
    for slug, levels in groups.items():
        make_experiment(session_factory, slug, [sid])
        add_choices(session_factory, slug, levels)
    page = admin_client.get("/admin/compare?pool=e1,e2,e3")
    assert page.status_code == 200
    every = [x for v in groups.values() for x in v]
    s = stats.describe(stats.counts_from_choices(every, 10))
    assert f"[{s.ci_low:.3f}, {s.ci_high:.3f}]" in page.text
    assert "All: e1 + e2 + e3" in page.text
    assert admin_client.get("/admin/compare?pool=e1,nope").status_code == 422


def test_hostile_input_is_4xx_never_500(admin_client, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    """NUL characters (PostgreSQL cannot store them), ids beyond 32 bits, odd selectors."""
    c = admin_client
    sid = make_stimulus_set()
    make_experiment(session_factory, "h", [sid])
    big = str(2**40)
    for url in (
        "/admin/experiments/a%00b",
        "/admin/experiments/a%00b/results",
        "/admin/sets/a%00b",
        f"/admin/jobs/{big}.json",
        "/admin/compare?a=h%00&b=h",
        "/admin/compare?pool=h,%00",
        "/admin/experiments/h/results?half_width=1e400",
        "/admin/experiments/h/results?half_width=1e-10",
        "/admin/experiments/h/results?half_width=1e-300",
    ):
        assert c.get(url).status_code in (404, 422), url
    posts = [
        ("/admin/experiments", {"title": "T\x00", "slug": "nul"}),
        ("/admin/experiments/h/edit", {"title": "T", "consent_text": "a\x00b"}),
        ("/admin/experiments/h/conditions", {"stimulus_set_id": sid[:15] + "\x00"}),
        (f"/admin/experiments/h/conditions/{big}/deactivate", {}),
        (f"/admin/tokens/{big}/revoke", {}),
        ("/admin/tokens", {"name": "x\x00"}),
        ("/admin/data-requests", {"prolific_pid": "P\x00"}),
        ("/admin/jobs", {"runner": "male", "title": "a\x00"}),
        (f"/admin/jobs/{big}/cancel", {}),
    ]
    for url, data in posts:
        r = _form(c, url, data)
        assert r.status_code in (303, 404, 422), (url, r.status_code)
        if r.status_code == 303:
            assert "error=" in r.headers["location"], url
    login_page = c.get("/admin/login")
    from tests.app.test_admin_support import csrf_from

    r = c.post(
        "/admin/login",
        data={"username": "a\x00", "password": "x", "csrf_token": csrf_from(login_page.text)},
    )
    assert r.status_code == 401


def test_rules_changed_after_data_are_flagged(
    admin_client, make_stimulus_set, session_factory
) -> None:  # noqa: ANN001
    sid = make_stimulus_set()
    make_experiment(session_factory, "late", [sid])
    assert _form(admin_client, "/admin/experiments/late/open", {}).status_code == 303
    add_choices(session_factory, "late", [0, 1])  # seen under version 1, no rules
    edit = {"title": "Experiment late", "consent_text": "I agree.", "require_all_ended": "on"}
    assert _form(admin_client, "/admin/experiments/late/edit", edit).status_code == 303
    page = admin_client.get("/admin/experiments/late/results")
    assert "the rules were changed after data arrived" in page.text
    assert "differ from those of version 1," in page.text


def test_set_page_draws_the_survival_curve(
    admin_client, make_stimulus_set, session_factory  # noqa: ANN001
) -> None:
    """A set whose manifest carries the limit search's curve gets it as inline SVG (no script, no
    style attribute under the CSP); a set whose maximum was given says why it has none."""
    from app.models import StimulusSet
    from simulation.core.manifest import StabilityInfo

    given = make_stimulus_set(tag="given")
    searched = make_stimulus_set(tag="searched", maximum_rad=0.5)
    stability = StabilityInfo(
        limit_rad_p2p=0.55, limit_pct_p2p=50.0, seeds=list(range(10)),
        criterion="at least 9 of 10 seeds survive 10 s", criterion_fraction=0.9,
        curve_amplitudes_rad=[0.0, 0.3, 0.55, 0.6, 0.9],
        curve_survivors=[10, 10, 9, 7, 2],
    )
    with session_factory() as session:
        row = session.get(StimulusSet, searched)
        row.manifest = {**row.manifest, "stability": stability.model_dump(mode="json"),
                        "maximum": {**row.manifest["maximum"], "how": "stability limit"}}
        session.commit()

    page = admin_client.get(f"/admin/sets/{searched}").text
    svg = page[page.index('<svg xmlns="http://www.w3.org/2000/svg" class="survival"'):]
    svg = svg[: svg.index("</svg>")]
    assert svg.count('<circle class="point"') == 5
    assert "7 of 10 survived" in svg and "0.600 rad" in svg
    assert '<line class="criterion"' in svg and "criterion: 0.9 of the seeds" in svg
    assert '<line class="limit"' in svg and "limit: 0.550 rad p2p" in svg
    assert "% of the nominal range" in svg
    assert "style=" not in page and "<script" not in svg
    assert "no survival curve" not in page

    page = admin_client.get(f"/admin/sets/{given}").text
    assert 'class="survival"' not in page
    assert "no survival curve: the maximum was given" in page


@pytest.mark.parametrize("order", ["increasing", "shuffled"])
def test_the_results_note_says_what_the_labels_are(admin_client, make_stimulus_set,
                                                   session_factory, order) -> None:  # noqa: ANN001
    make_experiment(session_factory, f"labels-{order}", [make_stimulus_set()],
                    display_order=order)
    page = admin_client.get(f"/admin/experiments/labels-{order}/results")
    assert page.status_code == 200
    assert ("shown label = level" in page.text) == (order == "increasing")
    assert ("not its level" in page.text) == (order == "shuffled")
