"""The experiment's page settings from the dashboard's form: display size, device gate, the main
language, the browser's language and the texts per language (a new version once opened); the
gate's minimum window; readable default condition labels; the export's per-participant
language, display size and refresh rate."""

from __future__ import annotations

from sqlalchemy import select

from app.experiments import service as svc
from app.experiments.schemas import ConditionInput
from app.models import AdminUser, Condition, Experiment, ExperimentVersion, StimulusSet
from app.participation.gate import GateFacts, gate_minimum, refused_by_gate
from tests.app.test_admin_support import fast_argon2, login, make_admin, page_csrf  # noqa: F401
from tests.app.test_participation_support import consent_form, token_of


def _form(client, url: str, data: dict):  # noqa: ANN001, ANN202
    return client.post(url, data={**data, "csrf_token": page_csrf(client)},
                       follow_redirects=False)


def test_the_gate_minimum_and_its_reasons() -> None:
    assert gate_minimum(480, 360) == (1090, 600)
    assert gate_minimum(640, 480) == (1410, 720)
    ok = GateFacts(1280, 800, touch_only=False)
    desktop = "Mozilla/5.0 (X11; Linux x86_64) Chrome/120.0"
    assert refused_by_gate(480, 360, desktop, ok, need_facts=True) is None
    assert refused_by_gate(480, 360, desktop, None, need_facts=False) is None
    assert "JavaScript" in refused_by_gate(480, 360, desktop, None, need_facts=True).message
    small = refused_by_gate(480, 360, desktop, GateFacts(1089, 800, False), need_facts=True)
    assert small.values == {"w": 1090, "h": 600, "got_w": 1089, "got_h": 800}
    touch = refused_by_gate(480, 360, desktop, GateFacts(1280, 800, True), need_facts=True)
    assert "phone" in touch.message
    android = "Mozilla/5.0 (Linux; Android 14; Pixel 8) Chrome/120.0 Mobile Safari/537.36"
    assert "phone" in refused_by_gate(480, 360, android, ok, need_facts=True).message


def test_page_settings_from_the_form_and_in_a_new_version(client, session_factory,
                                                          make_stimulus_set) -> None:  # noqa: ANN001
    make_admin(session_factory)
    assert login(client).status_code == 303
    form = {"title": "Running", "slug": "pages-1", "consent_text": "I agree.",
            "display_width_px": "640", "display_height_px": "480", "device_gate": "on",
            "language": "en", "browser_language": "on", "title__de": "Laufen",
            "consent_text__de": "Ich stimme zu.", "instructions_text__de": ""}
    bad = _form(client, "/admin/experiments", {**form, "display_width_px": "5000"})
    assert bad.status_code == 422 and "display_width_px" in bad.text
    bad = _form(client, "/admin/experiments", {**form, "language": "tlh"})
    assert bad.status_code == 422 and "language" in bad.text
    bad = _form(client, "/admin/experiments", {**form, "title__en": "Again"})
    assert bad.status_code == 422 and "main language" in bad.text
    assert _form(client, "/admin/experiments", form).status_code == 303
    with session_factory() as session:
        e = session.scalar(select(Experiment).where(Experiment.slug == "pages-1"))
        assert (e.display_width_px, e.display_height_px, e.device_gate) == (640, 480, True)
        assert e.browser_language and e.translations == {"de": {
            "title": "Laufen", "consent_text": "Ich stimme zu.", "instructions_text": ""}}
    page = client.get("/admin/experiments/pages-1").text
    assert "640 × 480 CSS px" in page and "1410 × 720" in page and "texts also in de" in page
    edit = client.get("/admin/experiments/pages-1/edit").text
    assert 'value="Laufen"' in edit and 'name="device_gate" checked' in edit
    set_id = make_stimulus_set(n_levels=3)
    assert _form(client, "/admin/experiments/pages-1/conditions",
                 {"stimulus_set_id": set_id, "target_n": "5"}).status_code == 303
    assert _form(client, "/admin/experiments/pages-1/open", {}).status_code == 303
    assert _form(client, "/admin/experiments/pages-1/edit",
                 {**form, "slug": "pages-1", "consent_text__de": "Ich stimme zu (2)."}
                 ).status_code == 303
    with session_factory() as session:
        versions = list(session.scalars(select(ExperimentVersion).order_by(
            ExperimentVersion.version)))
        assert [v.snapshot["translations"]["de"]["consent_text"] for v in versions] == [
            "Ich stimme zu.", "Ich stimme zu (2)."]


def test_an_unlabelled_condition_takes_the_sets_title(session_factory, make_stimulus_set
                                                      ) -> None:  # noqa: ANN001
    from tests.app.test_admin_support import make_experiment

    a, b = make_stimulus_set(n_levels=3), make_stimulus_set(n_levels=3)
    with session_factory() as session:
        for sid in (a, b):
            session.get(StimulusSet, sid).title = "male, white noise"
        session.commit()
    make_experiment(session_factory, "labels", [])
    with session_factory() as session:
        experiment = session.scalar(select(Experiment).where(Experiment.slug == "labels"))
        admin = session.scalars(select(AdminUser)).first()
        for sid in (a, b):
            svc.add_condition(session, admin, experiment, ConditionInput(stimulus_set_id=sid))
        session.commit()
        labels = sorted(c.label for c in session.scalars(select(Condition)))
        taken = svc.default_condition_label(session.get(StimulusSet, a), set(labels))
    assert labels == ["male, white noise", "male, white noise (2)"]
    assert taken == "male, white noise (3)"


def test_the_export_says_language_display_size_and_refresh_rate(client, session_factory,
                                                                make_stimulus_set) -> None:  # noqa: ANN001
    from app.api.exports import Filters, choice_rows
    from tests.app.test_participation_support import make_experiment

    sid = make_stimulus_set(n_levels=3)
    make_experiment(session_factory, [sid], slug="facts", display_width_px=320,
                    display_height_px=240)
    client.get("/e/facts")
    token = token_of(client.post("/e/facts", data=consent_form(),
                                 follow_redirects=False).headers["location"])
    events = f"/api/v1/participants/{token}/events"
    assert client.post(events, json={"events": [{"id": "ev-refresh-1", "type": "page_load"}],
                                     "client": {"refresh_hz": 59.9, "window_w": 1280}}
                       ).status_code == 200
    # A later batch sent before the rate was measured does not erase it.
    assert client.post(events, json={"events": [{"id": "ev-refresh-2", "type": "page_load"}],
                                     "client": {"refresh_hz": None}}).status_code == 200
    with session_factory() as session:
        experiment = session.scalar(select(Experiment).where(Experiment.slug == "facts"))
        (row,) = list(choice_rows(session, experiment, Filters()))
    assert (row["language"], row["display_width_px"], row["display_height_px"],
            row["refresh_hz"]) == ("en", 320, 240, 59.9)
