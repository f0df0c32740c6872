"""SIGKILL the server while choices and events arrive; restart it; every acknowledged choice is
stored exactly once, every retried request completes, no event is stored twice."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import httpx
from sqlalchemy import func, select

from app.config import Settings
from app.db import make_engine, make_sessionmaker
from app.models import Choice, ViewEvent
from tests.support.participants import client_id, enroll, event_batch
from tests.support.server import ServerProcess, setup_open_study, setup_open_study_file

N_PARTICIPANTS = 24
N_LEVELS = 4


FAILED_TRIES = {"n": 0}


def _post_until_done(client: httpx.Client, url: str, body: dict, stop_at: float) -> httpx.Response:
    """A browser's retry loop: the same body (same client ids) until the server answers."""
    while True:
        try:
            response = client.post(url, json=body, timeout=5.0)
            if response.status_code < 500:
                return response
        except httpx.HTTPError:
            FAILED_TRIES["n"] += 1
        if time.monotonic() > stop_at:
            raise AssertionError(f"{url}: no answer before the deadline")
        time.sleep(0.05)


def test_kill_and_restart_loses_and_duplicates_nothing(settings: Settings, tmp_path: Path) -> None:
    setup_open_study(settings, tmp_path / "sets", slug="crash", n_levels=N_LEVELS)
    FAILED_TRIES["n"] = 0
    server = ServerProcess(settings)
    server.start()
    tokens = []
    for i in range(N_PARTICIPANTS):
        with httpx.Client() as http:  # one browser (cookie jar) per participant
            tokens.append(enroll(http, server.url, "crash", f"pid{i:04d}"))

    acknowledged: dict[str, int] = {}
    sent_event_ids: dict[str, set[str]] = {t: set() for t in tokens}
    lock = threading.Lock()
    deadline = time.monotonic() + 90

    def participant(index: int, token: str) -> None:
        base = f"{server.url}/api/v1/participants/{token}"
        with httpx.Client() as http:
            for round_ in range(3):
                batch = event_batch(5, position=(index + round_) % N_LEVELS)
                with lock:
                    sent_event_ids[token].update(e["id"] for e in batch["events"])
                response = _post_until_done(http, f"{base}/events", batch, deadline)
                assert response.status_code == 200, response.text
                # A retry of an already stored batch must report duplicates, not store again.
                again = _post_until_done(http, f"{base}/events", batch, deadline)
                assert again.json()["stored"] == 0
                time.sleep(0.02 * (index % 5))
            choice = {"id": client_id(), "position": index % N_LEVELS, "comment": f"c{index}"}
            response = _post_until_done(http, f"{base}/choice", choice, deadline)
            assert response.status_code in (200, 201), response.text
            with lock:
                acknowledged[token] = response.json()["position"]
            # A retry after the acknowledgement is answered as the same stored choice.
            retry = _post_until_done(http, f"{base}/choice", choice, deadline)
            assert retry.status_code == 200 and retry.json()["position"] == index % N_LEVELS

    threads = [threading.Thread(target=participant, args=(i, t)) for i, t in enumerate(tokens)]
    for thread in threads:
        thread.start()
    # Kill once some choices are in, while the rest are still arriving.
    while len(acknowledged) < N_PARTICIPANTS // 4 and time.monotonic() < deadline:
        time.sleep(0.01)
    server.kill()
    time.sleep(0.5)
    server.start()
    for thread in threads:
        thread.join(timeout=120)
    server.stop()
    assert len(acknowledged) == N_PARTICIPANTS
    assert FAILED_TRIES["n"] > 0, "the kill interrupted no request: the test proved nothing"

    engine = make_engine(settings)
    with make_sessionmaker(engine)() as session:
        choices = session.execute(select(Choice.participant_id, Choice.position)).all()
        assert len(choices) == N_PARTICIPANTS
        assert len({pid for pid, _ in choices}) == N_PARTICIPANTS
        stored_ids = set(session.scalars(select(ViewEvent.client_event_id)))
        n_events = session.scalar(select(func.count()).select_from(ViewEvent))
    engine.dispose()
    all_sent = set().union(*sent_event_ids.values())
    assert all_sent <= stored_ids  # every acknowledged batch is stored
    assert n_events == len(stored_ids)  # and nothing twice
    assert sorted(p for _, p in choices) == sorted(acknowledged.values())


def test_kill_mid_study_loses_no_acknowledged_choice(settings: Settings, tmp_path: Path) -> None:
    """Participants answer a 4-trial study trial by trial while the server is killed and
    restarted: every acknowledged answer is stored once, on its own trial."""
    setup_open_study_file(settings, tmp_path / "sets", slug="crash-study")
    FAILED_TRIES["n"] = 0
    server = ServerProcess(settings)
    server.start()
    tokens = []
    for i in range(12):
        with httpx.Client() as http:
            tokens.append(enroll(http, server.url, "crash-study", f"spid{i:04d}"))
    acknowledged: dict[tuple[str, int], int] = {}
    lock = threading.Lock()
    deadline = time.monotonic() + 90

    def participant(index: int, token: str) -> None:
        base = f"{server.url}/api/v1/participants/{token}"
        with httpx.Client() as http:
            for trial in range(4):
                position = (index + trial) % 4
                choice = {"id": client_id(), "position": position, "trial_index": trial}
                response = _post_until_done(http, f"{base}/choice", choice, deadline)
                assert response.status_code in (200, 201), response.text
                assert response.json()["trial_index"] == trial
                with lock:
                    acknowledged[(token, trial)] = position
                time.sleep(0.01 * (index % 3))

    threads = [threading.Thread(target=participant, args=(i, t)) for i, t in enumerate(tokens)]
    for thread in threads:
        thread.start()
    while len(acknowledged) < 12 and time.monotonic() < deadline:
        time.sleep(0.005)
    server.kill()
    time.sleep(0.5)
    server.start()
    for thread in threads:
        thread.join(timeout=120)
    server.stop()
    assert len(acknowledged) == 12 * 4

    engine = make_engine(settings)
    with make_sessionmaker(engine)() as session:
        from app.models import Participant, Trial

        rows = session.execute(
            select(Participant.token, Trial.index, Choice.position)
            .join(Trial, Trial.id == Choice.trial_id)
            .join(Participant, Participant.id == Choice.participant_id)
        ).all()
        completed = session.scalar(select(func.count()).select_from(Participant)
                                   .where(Participant.status == "completed"))
    engine.dispose()
    assert len(rows) == 12 * 4, "one answer per trial, none twice"
    assert {(tok, idx): pos for tok, idx, pos in rows} == acknowledged
    assert completed == 12
