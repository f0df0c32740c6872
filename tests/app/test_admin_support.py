"""Helpers shared by the researcher-side tests (no tests here): accounts, login, CSRF scraping,
and participants with choices written straight through the ORM (the participant flow has its own
tests; here we need many choices fast)."""

from __future__ import annotations

import re
import secrets
from collections.abc import Sequence
from datetime import timedelta

import pytest
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from app import auth
from app import experiments as svc
from app.db import utcnow
from app.models import (
    AdminUser,
    Arrival,
    Choice,
    Condition,
    Experiment,
    Participant,
    Stimulus,
    Trial,
    TrialStimulus,
    ViewEvent,
)

PASSWORD = "correct horse battery"


@pytest.fixture(autouse=True)
def fast_argon2(monkeypatch: pytest.MonkeyPatch) -> None:
    """argon2id with small costs in tests (the production parameters take ~0.1 s a hash, many
    times over in these tests); the hash is still argon2id and verified the same way."""
    from argon2 import PasswordHasher

    fast = PasswordHasher(time_cost=1, memory_cost=1024, parallelism=1)
    monkeypatch.setattr(auth, "_hasher", fast)
    monkeypatch.setattr(auth, "_DUMMY_HASH", fast.hash("not a password of anyone"))


CSRF_RE = re.compile(r'name="csrf_token" value="([^"]+)"')


def make_admin(
    factory: sessionmaker[Session], username: str = "alice", password: str = PASSWORD
) -> int:
    with factory() as session:
        admin = auth.create_admin(session, username, password)
        session.commit()
        return admin.id


def csrf_from(html: str) -> str:
    match = CSRF_RE.search(html)
    assert match, "page has no CSRF token"
    return match.group(1)


def login(client, username: str = "alice", password: str = PASSWORD):  # noqa: ANN001, ANN201
    page = client.get("/admin/login")
    assert page.status_code == 200
    return client.post(
        "/admin/login",
        data={
            "username": username,
            "password": password,
            "csrf_token": csrf_from(page.text),
            "next": "/admin",
        },
        follow_redirects=False,
    )


def page_csrf(client, url: str = "/admin") -> str:  # noqa: ANN001
    response = client.get(url)
    assert response.status_code == 200, response.text
    return csrf_from(response.text)


def make_experiment(
    factory: sessionmaker[Session], slug: str, set_ids: Sequence[str], **fields: object
) -> Experiment:
    with factory() as session:
        admin = session.scalars(select(AdminUser)).first()
        if admin is None:
            admin = auth.create_admin(session, "seed-" + secrets.token_hex(3), PASSWORD)
        data = svc.ExperimentInput(
            title=f"Experiment {slug}", slug=slug, consent_text="I agree.", **fields
        )  # type: ignore[arg-type]
        experiment = svc.create_experiment(session, admin, data)
        for sid in set_ids:
            svc.add_condition(
                session,
                admin,
                experiment,
                svc.ConditionInput(stimulus_set_id=sid, label=f"set {sid[:6]}"),
            )
        session.commit()
        return experiment


def add_choices(
    factory: sessionmaker[Session],
    slug: str,
    levels: Sequence[int],
    *,
    condition_index: int = 0,
    preview: bool = False,
    comment: str = "",
    events: Sequence[tuple[str, int | None, dict]] = (),
    pid_prefix: str = "P",
    choose_after_s: float = 30.0,
) -> list[int]:
    """One completed participant per level in `levels`, in the experiment's condition number
    `condition_index`; `events` (type, offered position or None, details) are added to each."""
    ids = []
    with factory() as session:
        experiment = session.scalar(select(Experiment).where(Experiment.slug == slug))
        conditions = list(
            session.scalars(
                select(Condition)
                .where(Condition.experiment_id == experiment.id)
                .order_by(Condition.id)
            )
        )
        condition = conditions[condition_index]
        stimuli = list(
            session.scalars(
                select(Stimulus)
                .where(Stimulus.set_id == condition.stimulus_set_id)
                .order_by(Stimulus.level)
            )
        )
        now = utcnow()
        for i, level in enumerate(levels):
            p = Participant(
                token=secrets.token_urlsafe(24),
                experiment_id=experiment.id,
                experiment_version=experiment.current_version,
                condition_id=condition.id,
                status="completed",
                is_preview=preview,
                prolific_pid=f"{pid_prefix}{secrets.token_hex(6)}",
                browser_key=None if preview else secrets.token_urlsafe(16),
                user_agent="test",
                arrived_at=now,
                consented_at=now,
                assigned_at=now,
                completed_at=now + timedelta(seconds=choose_after_s),
            )
            session.add(p)
            if not preview:  # enrolment records the consent page's view first
                session.add(Arrival(experiment_id=experiment.id, browser_key=p.browser_key,
                                    prolific_pid=p.prolific_pid, arrived_at=now))  # fmt: skip
            session.flush()
            trial = Trial(participant_id=p.id, index=0, design="pick_one")
            session.add(trial)
            session.flush()
            for pos, st in enumerate(stimuli):
                session.add(
                    TrialStimulus(
                        trial_id=trial.id, position=pos, stimulus_id=st.id, label=str(pos)
                    )
                )
            for k, (etype, pos, details) in enumerate(events):
                session.add(
                    ViewEvent(
                        participant_id=p.id,
                        trial_id=trial.id,
                        stimulus_id=stimuli[pos].id if pos is not None else None,
                        client_event_id=f"ev-{i}-{k}-{secrets.token_hex(4)}",
                        type=etype,
                        media_time_s=0.0,
                        details=details,
                    )
                )
            session.add(
                Choice(
                    trial_id=trial.id,
                    participant_id=p.id,
                    stimulus_id=stimuli[level].id,
                    level=level,
                    position=level,
                    shown_label=str(level),
                    comment=comment,
                    client_choice_id=secrets.token_hex(8),
                    chosen_at=now + timedelta(seconds=choose_after_s + i),
                )
            )
            ids.append(p.id)
        session.commit()
    return ids
