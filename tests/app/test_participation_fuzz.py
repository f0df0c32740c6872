"""Whatever a browser (or anyone holding a token) sends to the participant API, the answer is a
2xx or a clear 4xx with a message, never a 500."""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.app.test_participation_support import consent_form, make_experiment, token_of

scalars = (
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**80), max_value=2**80)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=30)
)
json_values = st.recursive(
    scalars,
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=10), children, max_size=4)
    ),
    max_leaves=12,
)
good_ids = st.from_regex(r"[A-Za-z0-9_-]{8,20}", fullmatch=True)
event_like = st.fixed_dictionaries(
    {},
    optional={
        "id": good_ids | st.text(max_size=70) | st.integers(),
        "type": st.sampled_from(["play", "pause", "seek", "ended", "visibilitychange", "nope"]),
        "position": st.none() | st.integers(min_value=-3, max_value=2**70) | json_values,
        "media_time_s": st.floats(allow_nan=False, allow_infinity=False) | json_values,
        "client_ts_ms": st.floats(allow_nan=False, allow_infinity=False) | json_values,
        "details": st.dictionaries(st.text(max_size=45), scalars, max_size=5) | json_values,
    },
)
batches = (
    st.fixed_dictionaries(
        {},
        optional={"events": st.lists(event_like, max_size=4) | json_values, "client": json_values},
    )
    | json_values
)
choices = (
    st.fixed_dictionaries(
        {},
        optional={
            "id": st.text(max_size=70) | st.integers(),
            "position": st.integers(min_value=-3, max_value=2**70) | json_values,
            "comment": st.text(max_size=50) | json_values,
            "client_ts_ms": st.floats(allow_nan=False, allow_infinity=False) | json_values,
        },
    )
    | json_values
)


def _token(client, make_stimulus_set, session_factory) -> str:  # noqa: ANN001
    made = make_experiment(session_factory, [make_stimulus_set()])
    response = client.post(f"/e/{made.slug}", data=consent_form(), follow_redirects=False)
    return token_of(response.headers["location"])


def _checked(response) -> None:  # noqa: ANN001
    assert response.status_code < 500, response.text
    if response.status_code >= 400:
        assert response.json()["detail"]


def test_arbitrary_event_batches_never_500(client, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    url = f"/api/v1/participants/{_token(client, make_stimulus_set, session_factory)}/events"

    @settings(
        max_examples=60,
        deadline=None,
        suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    )
    @given(body=batches)
    def check(body: object) -> None:
        _checked(client.post(url, json=body))

    check()


def test_arbitrary_choices_never_500(client, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    url = f"/api/v1/participants/{_token(client, make_stimulus_set, session_factory)}/choice"

    @settings(
        max_examples=60,
        deadline=None,
        suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    )
    @given(body=choices)
    def check(body: object) -> None:
        _checked(client.post(url, json=body))

    check()


def test_arbitrary_consent_forms_never_500(client, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    made = make_experiment(session_factory, [make_stimulus_set()])
    fields = st.sampled_from(
        ["consent_version", "agree", "PROLIFIC_PID", "STUDY_ID", "SESSION_ID", "pid", "preview"]
    )

    @settings(
        max_examples=60,
        deadline=None,
        suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    )
    @given(form=st.dictionaries(fields, st.text(max_size=80), max_size=7))
    def check(form: dict[str, str]) -> None:
        client.cookies.clear()
        response = client.post(f"/e/{made.slug}", data=form, follow_redirects=False)
        assert response.status_code < 500, response.text

    check()
