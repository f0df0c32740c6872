"""Helpers for the participation tests (no tests here): experiments built straight as rows."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.models import Condition, Experiment

TOKEN_IN_URL = re.compile(r"/p/([A-Za-z0-9_-]+)")


@dataclass(frozen=True)
class Made:
    experiment_id: int
    slug: str
    condition_ids: list[int]


def make_experiment(
    session_factory: sessionmaker[Session],
    set_ids: list[str],
    *,
    slug: str = "running",
    targets: list[int] | None = None,
    **fields: Any,
) -> Made:
    """An open `pick_one` experiment with one condition per set (target 10 unless given)."""
    targets = targets or [10] * len(set_ids)
    fields.setdefault("status", "open")
    fields.setdefault("consent_text", "You will watch short videos.\n\nYou may stop at any time.")
    fields.setdefault("instructions_text", "Pick the most natural run.")
    fields.setdefault("completion_code", "C0DE42")
    with session_factory() as session:
        experiment = Experiment(slug=slug, title=f"Study {slug}", **fields)
        session.add(experiment)
        session.flush()
        ids = []
        for set_id, target in zip(set_ids, targets, strict=True):
            condition = Condition(
                experiment_id=experiment.id, stimulus_set_id=set_id, target_n=target
            )
            session.add(condition)
            session.flush()
            ids.append(condition.id)
        session.commit()
        return Made(experiment.id, slug, ids)


def token_of(location: str) -> str:
    match = TOKEN_IN_URL.search(location)
    assert match, location
    return match.group(1)


def consent_form(version: int = 1, **extra: str) -> dict[str, str]:
    return {"consent_version": str(version), "agree": "yes", **extra}
