"""A study's publication files beside trials.csv (whose rows are `app.analysis.trials`): the
order tables with the row each pseudonymous participant took, the CSV cell format, a Frictionless
data package that describes the bundle's tables, and the rows as JSON."""

from __future__ import annotations

import json
from collections import defaultdict
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.analysis.trials import trial_rows
from app.models import Experiment, Participant, ParticipantOrder


def order_tables(session: Session, experiment: Experiment) -> dict[str, Any]:
    """The study's order tables and the row each (pseudonymous) participant took per block."""
    plan = experiment.study or {}
    numbers = {p: n for n, p in enumerate(session.scalars(
        select(Participant.id).where(Participant.experiment_id == experiment.id,
                                     Participant.is_preview.is_(False))
        .order_by(Participant.id)), start=1)}
    taken: dict[str, dict[str, Any]] = defaultdict(dict)
    for order in session.scalars(select(ParticipantOrder)
                                 .where(ParticipantOrder.experiment_id == experiment.id)
                                 .order_by(ParticipantOrder.participant_id)):
        if order.participant_id in numbers:
            taken[order.block][f"P{numbers[order.participant_id]:04d}"] = {
                "row": order.row, "slots": order.sequence}
    return {
        "blocks": [{"name": b["name"], "order": b["order"], "trials": b["trials"],
                    "rows": b["rows"], "participants": taken.get(b["name"], {})}
                   for b in plan.get("blocks", [])],
        "catch": plan.get("catch", []),
    }


def csv_cell(value: Any) -> Any:
    if isinstance(value, bool):
        return "true" if value else "false"
    return value


def datapackage(slug: str, tables: dict[str, tuple[tuple[str, str, str], ...]]) -> dict[str, Any]:
    """A Frictionless data package descriptor of the bundle's CSV tables."""
    return {
        "name": slug,
        "profile": "tabular-data-package",
        "resources": [
            {
                "name": path.rsplit(".", 1)[0].replace("_", "-"),
                "path": path,
                "profile": "tabular-data-resource",
                "format": "csv",
                "mediatype": "text/csv",
                "encoding": "utf-8",
                "schema": {"fields": [{"name": n, "type": t, "description": d}
                                      for n, t, d in fields]},
            }
            for path, fields in tables.items()
        ],
    }


def trials_json(session: Session, experiment: Experiment) -> str:
    return json.dumps(list(trial_rows(session, experiment)), indent=2)
