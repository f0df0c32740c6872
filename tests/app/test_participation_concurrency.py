"""Assignment is atomic: 20 arrivals at the same instant, each its own browser, fill three
conditions exactly to their targets; choices racing for one trial store exactly one."""

from __future__ import annotations

import threading
from collections import Counter

from fastapi.testclient import TestClient
from sqlalchemy import func, select

from app.models import Choice, Participant, ViewEvent
from tests.app.test_participation_support import consent_form, make_experiment, token_of

N_ARRIVALS = 20


def _simultaneously(n: int, work) -> list:  # noqa: ANN001
    barrier = threading.Barrier(n)
    results: list = [None] * n

    def run(k: int) -> None:
        barrier.wait()
        try:
            results[k] = work(k)
        except Exception as exc:  # noqa: BLE001 - reported by the assertions below
            results[k] = exc

    threads = [threading.Thread(target=run, args=(k,)) for k in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    return results


def test_twenty_simultaneous_arrivals_fill_conditions_exactly(
    app,
    make_stimulus_set,
    session_factory,  # noqa: ANN001
) -> None:
    sets = [make_stimulus_set(seed=s) for s in (1, 2, 3)]
    made = make_experiment(session_factory, sets, targets=[7, 7, 6])

    def arrive(k: int) -> tuple[int, str]:
        # A client per thread: its own cookie jar, i.e. its own browser.
        client = TestClient(app)
        response = client.post(
            f"/e/{made.slug}",
            data=consent_form(PROLIFIC_PID=f"simultaneous{k:02d}"),
            follow_redirects=False,
        )
        return response.status_code, response.headers.get("location", response.text[:200])

    results = _simultaneously(N_ARRIVALS, arrive)
    assert all(r[0] == 303 for r in results), results
    tokens = {token_of(r[1]) for r in results}
    assert len(tokens) == N_ARRIVALS
    with session_factory() as session:
        counts = Counter(session.scalars(select(Participant.condition_id)))
    assert dict(counts) == dict(zip(made.condition_ids, [7, 7, 6], strict=True))
    late = TestClient(app).post(
        f"/e/{made.slug}", data=consent_form(PROLIFIC_PID="late"), follow_redirects=False
    )
    assert late.status_code == 409 and "full" in late.text


def test_simultaneous_arrivals_of_one_person_make_one_participant(
    app,
    make_stimulus_set,
    session_factory,  # noqa: ANN001
) -> None:
    made = make_experiment(session_factory, [make_stimulus_set()])

    def arrive(_k: int) -> str:
        # One Prolific attempt (the same SESSION_ID) from six fresh browsers at once.
        form = consent_form(PROLIFIC_PID="sameperson", SESSION_ID="attempt-1")
        response = TestClient(app).post(f"/e/{made.slug}", data=form, follow_redirects=False)
        assert response.status_code == 303, response.text
        return token_of(response.headers["location"])

    results = _simultaneously(6, arrive)
    assert all(isinstance(r, str) for r in results), results
    assert len(set(results)) == 1

    def take_over(k: int) -> int:
        # The same PID in another letter case from fresh browsers without that session: refused.
        form = consent_form(PROLIFIC_PID="SamePerson" if k % 2 else "SAMEPERSON")
        return TestClient(app).post(f"/e/{made.slug}", data=form,
                                    follow_redirects=False).status_code  # fmt: skip

    assert _simultaneously(6, take_over) == [409] * 6
    with session_factory() as session:
        assert session.scalar(select(func.count(Participant.id))) == 1


def test_racing_choices_store_exactly_one(app, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    made = make_experiment(session_factory, [make_stimulus_set(n_levels=3)])
    client = TestClient(app)
    token = token_of(
        client.post(f"/e/{made.slug}", data=consent_form(), follow_redirects=False).headers[
            "location"
        ]
    )

    def choose(k: int) -> int:
        return (
            TestClient(app)
            .post(
                f"/api/v1/participants/{token}/choice",
                json={"id": f"racing-choice-{k}", "position": k % 3},
            )
            .status_code
        )

    statuses = _simultaneously(8, choose)
    assert sorted(statuses) == [201] + [409] * 7, statuses
    with session_factory() as session:
        assert session.scalar(select(func.count(Choice.id))) == 1


def test_racing_copies_of_one_batch_store_each_event_once(
    app,
    make_stimulus_set,
    session_factory,  # noqa: ANN001
) -> None:
    """A fetch and a sendBeacon of the same batch can arrive together."""
    made = make_experiment(session_factory, [make_stimulus_set(n_levels=3)])
    token = token_of(
        TestClient(app)
        .post(f"/e/{made.slug}", data=consent_form(), follow_redirects=False)
        .headers["location"]
    )
    batch = {
        "events": [
            {"id": f"racing-event-{k:03d}", "type": "play", "position": k % 3} for k in range(30)
        ]
    }

    def send(_k: int) -> dict:
        response = TestClient(app).post(f"/api/v1/participants/{token}/events", json=batch)
        assert response.status_code == 200, response.text
        return response.json()

    results = _simultaneously(4, send)
    assert all(isinstance(r, dict) for r in results), results
    assert sum(r["stored"] for r in results) == 30  # the counts tell the truth, too
    with session_factory() as session:
        assert session.scalar(select(func.count(ViewEvent.id))) == 30
