"""Schemathesis against the OpenAPI schema: every documented endpoint, the token-guarded ones
with a real API token and real ids, derandomized, a bounded number of examples: no 5xx, and
responses that match the schema."""

from __future__ import annotations

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
)

from app.auth import create_admin, create_api_token
from app.experiments import (
    ConditionInput,
    ExperimentInput,
    add_condition,
    create_experiment,
    open_experiment,
)

MAX_EXAMPLES = 30


@pytest.fixture
def fuzz_token(session_factory, make_stimulus_set) -> str:  # noqa: ANN001
    """An admin's API token, and data behind the ids the generated requests may hit."""
    set_id = make_stimulus_set(n_levels=3)
    with session_factory() as session:
        admin = create_admin(session, "fuzzer", "a-long-fuzz-password-1")
        experiment = create_experiment(
            session, admin,
            ExperimentInput(title="fuzz", slug="fuzz", consent_text="Consent."),
        )
        add_condition(session, admin, experiment, ConditionInput(stimulus_set_id=set_id))
        open_experiment(session, admin, experiment)
        _row, token = create_api_token(session, admin, "fuzz")
        session.commit()
    return token


@pytest.fixture
def fuzz_schema(app):  # noqa: ANN001, ANN201
    return schemathesis.openapi.from_asgi("/openapi.json", app)


schema = schemathesis.pytest.from_fixture("fuzz_schema")


@schema.parametrize()
@settings(
    max_examples=MAX_EXAMPLES,
    derandomize=True,
    deadline=None,
    suppress_health_check=list(HealthCheck),
)
def test_no_server_error_and_responses_match_schema(case, fuzz_token: str) -> None:  # noqa: ANN001
    case.call_and_validate(
        headers={"Authorization": f"Bearer {fuzz_token}"},
        checks=[not_a_server_error, response_schema_conformance, content_type_conformance],
    )
