"""A study of 2 blocks x 4 main trials (a repeat trial, a Williams order, instructed catch
trials, a break) opened from its study file and run through the HTTP flow: progress, the break
page, the catch prompt, a resume at every trial index, one choice per trial, completion only after
the last; and 48 enrolments take the Williams rows least-filled, exactly balanced."""

from __future__ import annotations

import re
from collections import Counter

import tomli_w
from sqlalchemy import select

from app.auth import create_admin
from app.experiments.orders import carryover_counts
from app.experiments.studies import open_study
from app.experiments.study_file import parse_study
from app.models import Choice, Participant, ParticipantOrder, Trial
from app.participation.file_names import file_url
from tests.app.test_participation_support import consent_form, token_of


def _study(set_ids: list[str], **changes) -> dict:
    doc = {
        "slug": "two-blocks",
        "title": "Which runner looks most natural?",
        "texts": {"consent": "You will watch short videos.", "instructions": "Pick one.",
                  "break": "Have a rest.", "end": "Thanks."},
        "recruitment": {"target_participants": 48, "completion_code": "STUDY1",
                        "time_limit_min": 30},
        "sets": [{"name": n, "set": s} for n, s in zip(("a", "b", "c"), set_ids, strict=True)],
        "blocks": [
            {"name": "first", "trials": ["a", "b", "c", "a"], "order": "williams",
             "display_order": "shuffled", "break_after": True},
            {"name": "second", "trials": ["b", "c", "a", "b"], "order": "williams"},
        ],
        "catch": [{"kind": "instructed", "every": 4}],
    }
    doc.update(changes)
    return doc


def _open(session_factory, set_ids: list[str], **changes) -> str:
    study = parse_study(tomli_w.dumps(_study(set_ids, **changes)))
    with session_factory() as session:
        admin = create_admin(session, "lead", "a-long-enough-password")
        experiment = open_study(session, admin, study, {"a": set_ids[0], "b": set_ids[1],
                                                        "c": set_ids[2]})
        session.commit()
        return experiment.slug


def _enroll(client, slug: str, pid: str) -> str:
    client.cookies.clear()
    page = client.get(f"/e/{slug}", params={"PROLIFIC_PID": pid})
    assert page.status_code == 200, page.text
    response = client.post(f"/e/{slug}", data=consent_form(PROLIFIC_PID=pid),
                           follow_redirects=False)
    assert response.status_code == 303, response.text
    return token_of(response.headers["location"])


def test_a_two_block_study_runs_trial_by_trial(client, session_factory, make_stimulus_set):
    set_ids = [make_stimulus_set(n_levels=4) for _ in range(3)]
    slug = _open(session_factory, set_ids)
    token = _enroll(client, slug, "p1")
    api = f"/api/v1/participants/{token}"
    state = client.get(api).json()
    assert (state["trial_index"], state["trial_count"]) == (0, 10)  # 8 main + 2 catch
    seen_break = False
    for index in range(10):
        # A reload at every trial index resumes at exactly that trial.
        page = client.get(f"/p/{token}", follow_redirects=False)
        if index == 5 and not seen_break:
            assert page.status_code == 200 and "A short break" in page.text
            assert "You have answered 5 of 10 trials." in page.text
            assert client.get(f"/p/{token}").text.count("A short break") == 1  # still the break
            cont = client.post(f"/p/{token}/continue", data={"block": "first"},
                               follow_redirects=False)
            assert cont.status_code == 303
            seen_break = True
            page = client.get(f"/p/{token}", follow_redirects=False)
        assert page.status_code == 200, page.text
        assert f"Trial {index + 1} of 10" in page.text
        state = client.get(api).json()
        assert state["trial_index"] == index and state["status"] == "assigned"
        assert all(f"/files/{index}-" in s["video_url"] for s in state["stimuli"])
        assert client.get(state["stimuli"][0]["video_url"]).status_code == 200
        position = 0
        if state["kind"] == "catch":
            label = state["catch_label"]
            assert f"please pick video {label}" in page.text
            position = next(s["position"] for s in state["stimuli"] if s["label"] == label)
        events = {"events": [{"id": f"event-{index:04d}", "type": "play", "position": position}],
                  "trial_index": index}
        assert client.post(f"{api}/events", json=events).json()["stored"] == 1
        body = {"id": f"choice-{index:04d}", "position": position, "trial_index": index}
        answer = client.post(f"{api}/choice", json=body)
        assert answer.status_code == 201, answer.text
        last = index == 9
        assert answer.json()["next_url"] == (f"/p/{token}/done" if last else f"/p/{token}")
        # A retry of the acknowledged choice is stored once; another answer to it is refused.
        assert client.post(f"{api}/choice", json=body).status_code == 200
        other = {"id": f"other-{index:04d}", "position": 1, "trial_index": index}
        assert client.post(f"{api}/choice", json=other).status_code == 409
        if not last:
            ahead = {"id": "ahead-0001", "position": 0, "trial_index": index + 2}
            assert client.post(f"{api}/choice", json=ahead).status_code == 422
    assert seen_break
    done = client.get(f"/p/{token}", follow_redirects=False)
    assert done.status_code == 303 and done.headers["location"] == f"/p/{token}/done"
    assert "STUDY1" in client.get(f"/p/{token}/done").text
    with session_factory() as session:
        participant = session.scalar(select(Participant).where(Participant.token == token))
        assert participant.status == "completed"
        trials = list(session.scalars(select(Trial).where(Trial.participant_id == participant.id)
                                      .order_by(Trial.index)))
        assert [t.kind for t in trials].count("catch") == 2
        assert [t.index for t in trials if t.kind == "catch"] == [4, 9]
        assert [t.block for t in trials] == ["first"] * 5 + ["second"] * 5
        main_first = [t.set_name for t in trials[:5] if t.kind == "main"]
        assert sorted(main_first) == ["a", "a", "b", "c"]  # the repeat is its own slot
        choices = session.scalars(select(Choice).where(Choice.participant_id == participant.id))
        assert len(list(choices)) == 10
        catch = [t for t in trials if t.kind == "catch"]
        assert all(t.catch_kind == "instructed" and t.catch_position is not None for t in catch)


def test_48_participants_take_the_williams_rows_exactly_balanced(client, session_factory,
                                                                  make_stimulus_set):
    set_ids = [make_stimulus_set(n_levels=3) for _ in range(3)]
    slug = _open(session_factory, set_ids)
    for i in range(48):
        _enroll(client, slug, f"p{i:02d}")
    with session_factory() as session:
        orders = list(session.scalars(select(ParticipantOrder).where(
            ParticipantOrder.block == "first")))
    assert Counter(o.row for o in orders) == {0: 12, 1: 12, 2: 12, 3: 12}
    sequences = [o.sequence for o in orders]
    for pos in range(4):
        assert Counter(s[pos] for s in sequences) == {0: 12, 1: 12, 2: 12, 3: 12}
    pairs = carryover_counts(sequences)
    assert len(pairs) == 12 and set(pairs.values()) == {12}


def test_a_study_refuses_answers_after_its_time_limit(client, session_factory, make_stimulus_set):
    from datetime import timedelta

    from app.db import utcnow

    set_ids = [make_stimulus_set(n_levels=3) for _ in range(3)]
    slug = _open(session_factory, set_ids)
    token = _enroll(client, slug, "late")
    with session_factory() as session:
        participant = session.scalar(select(Participant).where(Participant.token == token))
        participant.deadline_at = utcnow() - timedelta(minutes=1)
        session.commit()
    page = client.get(f"/p/{token}")
    assert page.status_code == 410 and "time for this study is up" in page.text.lower()
    answer = client.post(f"/api/v1/participants/{token}/choice",
                         json={"id": "late-0001", "position": 0, "trial_index": 0})
    assert answer.status_code == 410 and re.search("time .* run out", answer.json()["detail"])


def test_the_bundle_has_long_format_trials_that_frictionless_accepts(
        client, session_factory, make_stimulus_set, tmp_path):
    import csv
    import io
    import json
    import zipfile

    import frictionless

    from app.api.exports import bundle_bytes, codebook
    from app.experiments import get_experiment

    set_ids = [make_stimulus_set(n_levels=4) for _ in range(3)]
    slug = _open(session_factory, set_ids)
    tokens = [_enroll(client, slug, f"prolific-zz{i}") for i in range(3)]
    for token in tokens[:2]:  # two complete, one leaves after its first trial
        api = f"/api/v1/participants/{token}"
        for index in range(10):
            state = client.get(api).json()
            position = 1
            if state["kind"] == "catch":
                asked = next(s["position"] for s in state["stimuli"]
                             if s["label"] == state["catch_label"])
                # The first catch trial (index 4) is failed on purpose, the second passed.
                position = (asked + 1) % 4 if index == 4 else asked
            if index == 5:
                client.post(f"/p/{token}/continue", data={"block": "first"})
            body = {"id": f"bundle-{index:04d}", "position": position, "trial_index": index}
            assert client.post(f"{api}/choice", json=body).status_code == 201
    client.post(f"/api/v1/participants/{tokens[2]}/choice",
                json={"id": "leaver-0000", "position": 0, "trial_index": 0})
    with session_factory() as session:
        data = bundle_bytes(session, get_experiment(session, slug))
    folder = tmp_path / "bundle"
    zipfile.ZipFile(io.BytesIO(data)).extractall(folder)
    rows = list(csv.DictReader((folder / "trials.csv").open()))
    assert len(rows) == 3 * 10  # every trial of every participant, answered or not
    done = [r for r in rows if r["participant"] in ("P0001", "P0002")]
    main = [r for r in done if r["kind"] == "main"]
    assert len(main) == 2 * 8, "K main rows per completed participant"
    assert all(r["chosen_level"] != "" and r["amplitude_rad_p2p"] != "" for r in main)
    assert all(len(r["offered_levels"].split()) == 4 for r in rows)
    catch = [r for r in done if r["kind"] == "catch"]
    assert [r["catch_passed"] for r in catch] == ["false", "true", "false", "true"]
    leaver = [r for r in rows if r["participant"] == "P0003"]
    assert leaver[0]["chosen_level"] != "" and leaver[1]["chosen_level"] == ""
    assert not any("prolific-zz" in v for r in rows for v in r.values()), "no Prolific ids"
    assert (folder / "study.toml").read_text().startswith('slug = "two-blocks"')
    orders = json.loads((folder / "orders.json").read_text())
    assert orders["blocks"][0]["rows"] and len(orders["blocks"][0]["participants"]) == 3
    assert set(codebook()["trials"]) == set(rows[0])
    report = frictionless.validate(folder / "datapackage.json")
    assert report.valid, report.flatten(["type", "note"])


def test_study_files_through_the_api(client, session_factory, make_stimulus_set):
    from app import auth

    with session_factory() as session:
        admin = auth.create_admin(session, "api-lead", "a-long-enough-password")
        _row, token = auth.create_api_token(session, admin, "tests")
        session.commit()
    client.headers["Authorization"] = f"Bearer {token}"
    set_ids = [make_stimulus_set(n_levels=3) for _ in range(3)]
    text = tomli_w.dumps(_study(set_ids))
    toml = {"Content-Type": "application/toml"}
    checked = client.post("/api/v1/studies/check", content=text, headers=toml)
    assert checked.status_code == 200 and checked.json()["main_trials"] == 8
    assert "order table (4 rows" in checked.json()["plan"]
    bad = client.post("/api/v1/studies/check", content=text.replace("williams", "balanced", 1),
                      headers=toml)
    assert bad.status_code == 422 and bad.json()["detail"][0].startswith("blocks[0].order")
    assert client.post("/api/v1/studies/check", content=b"\xff\xfe", headers=toml
                       ).status_code == 422
    assert client.post("/api/v1/studies/check", content="", headers=toml).status_code == 422
    made = client.post("/api/v1/studies", content=text, headers=toml)
    assert made.status_code == 201, made.text
    assert made.json()["participant_url"].endswith("/e/two-blocks")
    again = client.post("/api/v1/studies", content=text, headers=toml)
    assert again.status_code == 422 and "exists" in again.json()["detail"]
    assert client.get("/api/v1/experiments/two-blocks/study.toml").text == text
    diff = client.post("/api/v1/experiments/two-blocks/study/diff",
                       content=text.replace("time_limit_min = 30", "time_limit_min = 40"),
                       headers=toml)
    assert diff.status_code == 200
    assert "-time_limit_min = 30" in diff.text and "+time_limit_min = 40" in diff.text
    requested = tomli_w.dumps(_study(set_ids, slug="by-request", sets=[
        {"name": "a", "request": {"runner": "male", "noise": "white", "seed": 1}},
        {"name": "b", "set": set_ids[1]}, {"name": "c", "set": set_ids[2]}]))
    refused = client.post("/api/v1/studies", content=requested, headers=toml)
    assert refused.status_code == 422 and refused.json()["detail"].startswith("sets[0].request")
    assert client.get("/api/v1/experiments/nope/study.toml").status_code == 404


def test_study_files_on_the_dashboard(client, session_factory, make_stimulus_set):
    from tests.app.test_admin_support import login, page_csrf

    with session_factory() as session:
        create_admin(session, "dash-lead", "a-long-enough-password")
        session.commit()
    login(client, "dash-lead", "a-long-enough-password")
    set_ids = [make_stimulus_set(n_levels=3) for _ in range(3)]
    text = tomli_w.dumps(_study(set_ids))

    def post(action: str, body: str):  # noqa: ANN202
        data = {"study_text": body, "action": action,
                "csrf_token": page_csrf(client, "/admin/studies/new")}
        return client.post("/admin/studies", data=data, follow_redirects=False)

    form = client.get("/admin/studies/new").text
    assert "<code>blocks[].order</code>" in form and "<code>catch[].every</code>" in form
    bad = post("check", text.replace("williams", "balanced", 1))
    assert bad.status_code == 422 and "blocks[0].order (line" in bad.text
    checked = post("check", text)
    assert checked.status_code == 200 and "trials per participant: 10" in checked.text
    opened = post("open", text)
    assert opened.status_code == 303
    assert opened.headers["location"] == "/admin/experiments/two-blocks"
    page = client.get("/admin/experiments/two-blocks")
    assert "download the study file" in page.text
    assert client.get("/admin/experiments/two-blocks/study.toml").text == text
    changed = post("check", text.replace("time_limit_min = 30", "time_limit_min = 45"))
    assert "+time_limit_min = 45" in changed.text and "-time_limit_min = 30" in changed.text
    assert client.get("/admin/experiments/two-blocks/results").status_code == 200


def test_generated_catch_trials_show_the_sets_catch_clip(client, settings, session_factory,
                                                         tmp_path):
    import json

    from app.api.exports import bundle_bytes
    from app.experiments import get_experiment
    from app.stimuli.service import import_set
    from simulation.core.paths import mocap_dir
    from simulation.core.request import SetRequest
    from simulation.pipeline.build import build_set

    request = SetRequest(mocap=mocap_dir() / "09_01.bvh", noise="in_phase_sine", seed=1,
                         levels=3, duration_s=1.0, width=160, height=120, limit=0.5, catch=True)
    folder = build_set(request.validated(), tmp_path / "sets", workers=1)
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["catch"]["video"] == "catch.mp4" and manifest["catch"]["why"]
    with session_factory() as session:
        sid = import_set(session, folder, settings.media_dir).set_id
        session.commit()
    slug = _open(session_factory, [sid, sid, sid], catch=[
        {"kind": "generated", "source": "a", "every": 4}], exclusions={"max_failed_catch": 0})
    token = _enroll(client, slug, "catcher")
    api = f"/api/v1/participants/{token}"
    for index in range(10):
        state = client.get(api).json()
        assert len(state["stimuli"]) == (4 if state["kind"] == "catch" else 3)
        assert state["catch_label"] is None  # a generated catch trial asks nothing special
        if index == 5:
            client.post(f"/p/{token}/continue", data={"block": "first"})
        position = 0
        body = {"id": f"gen-{index:04d}", "position": position, "trial_index": index}
        assert client.post(f"{api}/choice", json=body).status_code == 201
    with session_factory() as session:
        trials = list(session.scalars(select(Trial).order_by(Trial.index)))
        catch = [t for t in trials if t.kind == "catch"]
        assert [t.catch_kind for t in catch] == ["generated", "generated"]
        expected = ["false" if t.catch_position == 0 else "true" for t in catch]
        data = bundle_bytes(session, get_experiment(session, slug))
    import csv
    import io
    import zipfile

    rows = list(csv.DictReader(io.StringIO(zipfile.ZipFile(io.BytesIO(data)).read(
        "trials.csv").decode())))
    assert [r["catch_passed"] for r in rows if r["kind"] == "catch"] == expected
    assert {r["excluded"] for r in rows} == {"true" if "false" in expected else "false"}


def test_a_single_trial_experiment_exports_as_a_study_file_of_one_between_block(
        client, session_factory, make_stimulus_set):
    from app import auth
    from app.experiments import get_experiment
    from app.experiments.studies import study_file_of
    from tests.app.test_participation_support import make_experiment

    set_ids = [make_stimulus_set(n_levels=3) for _ in range(2)]
    make_experiment(session_factory, set_ids, slug="single", targets=[5, 7])
    with session_factory() as session:
        admin = auth.create_admin(session, "exporter", "a-long-enough-password")
        _row, token = auth.create_api_token(session, admin, "tests")
        session.commit()
        text = study_file_of(session, get_experiment(session, "single"))
    client.headers["Authorization"] = f"Bearer {token}"
    assert client.get("/api/v1/experiments/single/study.toml").text == text
    assert "targets were set-1: 5, set-2: 7" in text
    study = parse_study(text)
    assert study.blocks[0].between and study.blocks[0].trials == ("set-1", "set-2")
    assert study.recruitment["target_participants"] == 12
    reopened = parse_study(text.replace('slug = "single"', 'slug = "single-study"'))
    with session_factory() as session:
        admin = session.get(type(admin), admin.id)
        open_study(session, admin, reopened, {"set-1": set_ids[0], "set-2": set_ids[1]})
        session.commit()
    tokens = [_enroll(client, "single-study", f"between-{i}") for i in range(4)]
    with session_factory() as session:
        trials = list(session.scalars(select(Trial)))
        assert len(trials) == 4, "one trial per participant"
        assert Counter(t.set_name for t in trials) == {"set-1": 2, "set-2": 2}
    assert client.get(f"/api/v1/participants/{tokens[0]}").json()["trial_count"] == 1


def test_a_named_trials_files_from_the_cache_and_from_the_database(app, client, session_factory,
                                                                   make_stimulus_set):
    set_ids = [make_stimulus_set(n_levels=4) for _ in range(3)]
    slug = _open(session_factory, set_ids)
    token = _enroll(client, slug, "files1")
    api = f"/api/v1/participants/{token}"
    key = app.state.file_key
    # A file of a later trial before any state request: from the database (then cached).
    assert len(app.state.trial_files) == 0
    later = client.get(file_url(key, token, 3, 2, "video"), headers={"Range": "bytes=0-99"})
    assert later.status_code == 206 and len(later.content) == 100
    assert app.state.trial_files.get(token, 3) is not None
    state = client.get(api).json()  # primes trial 0
    cached = app.state.trial_files.get(token, 0)
    assert sorted(cached) == [s["position"] for s in state["stimuli"]]
    for s in state["stimuli"]:
        from_cache = client.get(s["video_url"])
        assert from_cache.status_code == 200
        assert from_cache.headers["cache-control"] == "private, max-age=86400"
        assert client.get(s["poster_url"]).status_code == 200
    # The same bytes as the uncached path.
    app.state.trial_files = type(app.state.trial_files)()
    url = file_url(key, token, 0, 1, "video")
    assert client.get(url).content == next(
        client.get(s["video_url"]).content for s in state["stimuli"] if s["position"] == 1)
    assert app.state.trial_files.get(token, 0) is not None
    missing = client.get(file_url(key, token, 0, 9, "video"))  # trial 0 shows 4 videos
    assert missing.status_code == 404 and "not one of" in missing.json()["detail"]
    beyond = client.get(file_url(key, token, 99, 0, "video"))
    assert beyond.status_code == 404 and "no trial 99" in beyond.json()["detail"]
    unknown = client.get(file_url(key, "not-a-real-token-000000000", 0, 0, "video"))
    assert unknown.status_code == 404 and "participant" in unknown.json()["detail"]
