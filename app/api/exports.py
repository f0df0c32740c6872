"""Tidy exports: one row per participant (choices) and one row per view event, as CSV or JSON,
streamed from the database in chunks; the codebook; and the publication bundle (zip).

Exclusions come from app.analysis.queries.exclusions, the same function the dashboard and the
analysis API use. Preview participants are never exported.
"""

from __future__ import annotations

import csv
import io
import json
import platform
import zipfile
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

import numpy
import scipy
from fastapi import FastAPI
from fastapi.responses import Response, StreamingResponse
from sqlalchemy import case, distinct, func, select
from sqlalchemy.orm import Session

from app import __version__
from app.analysis import psychophysics, queries, report
from app.analysis import responses as responses_table
from app.analysis import trials as trials_table
from app.api import trial_export
from app.db import as_utc
from app.experiments import conditions_of, snapshot, versions_of
from app.experiments.exclusions import ExclusionRules
from app.models import (
    Choice,
    Condition,
    Experiment,
    ExperimentVersion,
    Participant,
    Stimulus,
    StimulusSet,
    ViewEvent,
)

CHUNK_ROWS = 1000

CHOICE_CODEBOOK: dict[str, str] = {
    "participant_id": "stridelab's id of the participation (one person, one experiment)",
    "experiment_slug": "the experiment",
    "experiment_version": "version of the experiment's texts and conditions the participant saw",
    "condition_id": "the condition (stimulus set) the participant was assigned to",
    "condition_label": "the researcher's label of the condition",
    "set_id": "stimulus set id (first 16 hex digits of the sha256 of its inputs; manifests/)",
    "prolific_pid": "Prolific participant id (PROLIFIC_PID), empty when not from Prolific",
    "study_id": "Prolific STUDY_ID",
    "session_id": "Prolific SESSION_ID",
    "status": "assigned (consented, trial offered) | completed (chose)",
    "arrived_at": "UTC time of this browser's first view of the consent page (ISO 8601)",
    "consented_at": "UTC time of consent",
    "assigned_at": "UTC time the condition was assigned",
    "chosen_at": "UTC time the choice was stored (server clock)",
    "time_to_choose_s": "seconds from assignment to the choice",
    "level": "level chosen as most natural: 0 (no noise) .. N-1 (the set's maximum)",
    "shown_label": "the label the participant saw next to the chosen video",
    "position": "screen position (0-based) of the chosen video",
    "n_levels": "N, the number of videos in the set",
    "amplitude_rad_p2p": "noise amplitude of the chosen level, rad peak-to-peak on the "
    "reference DOF",
    "amplitude_pct_p2p": "the same as % of the reference DOF's nominal peak-to-peak range",
    "fraction_of_maximum": "level / (N - 1)",
    "n_plays": "number of play events over all videos",
    "n_videos_ended": "number of distinct videos watched to their end",
    "excluded": "1 when an exclusion rule of the experiment excludes this participant, else 0",
    "exclusion_reasons": "the reasons, separated by '; '",
    "language": "the language of the pages the participant saw (en, de)",
    "display_width_px": "the width every video was shown at (CSS px), fixed by the experiment "
    "version the participant saw",
    "display_height_px": "the height every video was shown at (CSS px)",
    "refresh_hz": "the display's refresh rate the participant's browser measured (1/s; empty "
    "when it could not)",
    "comment": "the participant's free-text comment (CSV: a leading = + - @ is prefixed with ' "
    "so spreadsheets do not run it)",
}
CHOICE_COLUMNS = tuple(CHOICE_CODEBOOK)
# The publication bundle is pseudonymous: Prolific's ids stay in the database and the
# researcher-only exports (/participants, /choices, the dashboard's CSV).
PANEL_ID_COLUMNS = ("prolific_pid", "study_id", "session_id")
BUNDLE_CHOICE_COLUMNS = tuple(c for c in CHOICE_COLUMNS if c not in PANEL_ID_COLUMNS)

EVENT_CODEBOOK: dict[str, str] = {
    "event_id": "stridelab's id of the event",
    "participant_id": "see choices.participant_id",
    "trial_id": "the trial the event belongs to",
    "level": "level of the video the event is about (empty for page events)",
    "type": "page_load, video_loaded, play, pause, ended, seek, waiting, ratechange, "
    "visibilitychange, select, ...",
    "media_time_s": "the video's currentTime when the event fired (s)",
    "client_ts_ms": "the browser's clock (ms since the epoch)",
    "server_ts": "UTC time the server stored the event",
    "details": "JSON object: sizes, frame counts, rates, states as the browser reported them",
}
EVENT_COLUMNS = tuple(EVENT_CODEBOOK)


@dataclass(frozen=True)
class Filters:
    condition_id: int | None = None
    completed: bool | None = None
    excluded: bool | None = None
    since: datetime | None = None
    until: datetime | None = None


def iso(value: datetime | None) -> str | None:
    """A time as ISO 8601 in UTC (None stays None)."""
    return value.astimezone(UTC).isoformat() if value else None


def _participant_query(experiment: Experiment, filters: Filters, excluded_ids: set[int]):  # noqa: ANN202
    q = (
        select(Participant, Choice, Condition, StimulusSet, Stimulus)
        .outerjoin(Choice, Choice.participant_id == Participant.id)
        .outerjoin(Condition, Condition.id == Participant.condition_id)
        .outerjoin(StimulusSet, StimulusSet.id == Condition.stimulus_set_id)
        .outerjoin(Stimulus, Stimulus.id == Choice.stimulus_id)
        .where(Participant.experiment_id == experiment.id, Participant.is_preview.is_(False))
        .order_by(Participant.id)
    )
    if filters.condition_id is not None:
        q = q.where(Participant.condition_id == filters.condition_id)
    if filters.completed is True:
        q = q.where(Choice.id.is_not(None))
    elif filters.completed is False:
        q = q.where(Choice.id.is_(None))
    since, until = as_utc(filters.since), as_utc(filters.until)
    if since is not None:
        q = q.where(Participant.arrived_at >= since)
    if until is not None:
        q = q.where(Participant.arrived_at < until)
    if filters.excluded is True:
        q = q.where(Participant.id.in_(sorted(excluded_ids) or [-1]))
    elif filters.excluded is False and excluded_ids:
        q = q.where(Participant.id.not_in(sorted(excluded_ids)))
    return q


def _view_counts(session: Session, experiment_id: int) -> dict[int, tuple[int, int]]:
    """participant id -> (play events, distinct videos ended)."""
    rows = session.execute(
        select(
            ViewEvent.participant_id,
            func.sum(case((ViewEvent.type == "play", 1), else_=0)),
            func.count(
                distinct(case((ViewEvent.type == "ended", ViewEvent.stimulus_id), else_=None))
            ),
        )
        .join(Participant, Participant.id == ViewEvent.participant_id)
        .where(Participant.experiment_id == experiment_id, Participant.is_preview.is_(False))
        .group_by(ViewEvent.participant_id)
    ).all()
    return {int(pid): (int(plays or 0), int(n_end or 0)) for pid, plays, n_end in rows}


def _display_sizes(session: Session, experiment: Experiment
                   ) -> dict[int | None, tuple[int, int]]:
    """Experiment version -> its display size (CSS px); None: the current settings (versions
    frozen before the size was a setting showed the default 480 x 360)."""
    out: dict[int | None, tuple[int, int]] = {
        None: (experiment.display_width_px, experiment.display_height_px)}
    for version, snap in session.execute(
        select(ExperimentVersion.version, ExperimentVersion.snapshot)
        .where(ExperimentVersion.experiment_id == experiment.id)
    ):
        out[int(version)] = (int((snap or {}).get("display_width_px", 480)),
                             int((snap or {}).get("display_height_px", 360)))
    return out


def _refresh_hz(client_info: dict[str, Any] | None) -> float | None:
    value = (client_info or {}).get("refresh_hz")
    return float(value) if isinstance(value, int | float) and 0 < value < 1000 else None


def choice_rows(
    session: Session,
    experiment: Experiment,
    filters: Filters,
    session_for_rows: Session | None = None,
) -> Iterator[dict[str, Any]]:
    """One dict per participant (CHOICE_COLUMNS). Aggregates (exclusions, views) are read with
    `session`; the rows themselves are fetched in chunks with `session_for_rows` (default the
    same), so a streamed response can read them after the request's session has closed."""
    excluded = queries.exclusions(session, experiment)
    views = _view_counts(session, experiment.id)
    displays = _display_sizes(session, experiment)
    slug = experiment.slug
    rows_session = session_for_rows or session
    result = rows_session.execute(
        _participant_query(experiment, filters, set(excluded)).execution_options(
            yield_per=CHUNK_ROWS
        )
    )
    for p, c, cond, sset, stim in result:
        reasons = excluded.get(p.id, [])
        plays, n_ended = views.get(p.id, (0, 0))
        ttc = None
        if c is not None and p.assigned_at is not None:
            ttc = round((c.chosen_at - p.assigned_at).total_seconds(), 3)
        yield {
            "participant_id": p.id,
            "experiment_slug": slug,
            "experiment_version": p.experiment_version,
            "condition_id": p.condition_id,
            "condition_label": cond.label if cond else None,
            "set_id": cond.stimulus_set_id if cond else None,
            "prolific_pid": p.prolific_pid,
            "study_id": p.study_id,
            "session_id": p.session_id,
            "status": p.status,
            "arrived_at": iso(p.arrived_at),
            "consented_at": iso(p.consented_at),
            "assigned_at": iso(p.assigned_at),
            "chosen_at": iso(c.chosen_at) if c else None,
            "time_to_choose_s": ttc,
            "level": c.level if c else None,
            "shown_label": c.shown_label if c else None,
            "position": c.position if c else None,
            "n_levels": sset.n_levels if sset else None,
            "amplitude_rad_p2p": stim.amplitude_rad_p2p if stim else None,
            "amplitude_pct_p2p": stim.amplitude_pct_p2p if stim else None,
            "fraction_of_maximum": stim.fraction_of_maximum if stim else None,
            "n_plays": plays,
            "n_videos_ended": n_ended,
            "excluded": 1 if reasons else 0,
            "exclusion_reasons": "; ".join(reasons),
            "language": p.language or experiment.language,
            "display_width_px": displays.get(p.experiment_version, displays[None])[0],
            "display_height_px": displays.get(p.experiment_version, displays[None])[1],
            "refresh_hz": _refresh_hz(p.client_info),
            "comment": c.comment if c else None,
        }


def event_rows(session: Session, experiment: Experiment, filters: Filters) -> Iterator[dict]:
    q = (
        select(ViewEvent, Stimulus.level)
        .join(Participant, Participant.id == ViewEvent.participant_id)
        .outerjoin(Stimulus, Stimulus.id == ViewEvent.stimulus_id)
        .where(Participant.experiment_id == experiment.id, Participant.is_preview.is_(False))
        .order_by(ViewEvent.id)
    )
    if filters.condition_id is not None:
        q = q.where(Participant.condition_id == filters.condition_id)
    since, until = as_utc(filters.since), as_utc(filters.until)
    if since is not None:
        q = q.where(ViewEvent.server_ts >= since)
    if until is not None:
        q = q.where(ViewEvent.server_ts < until)
    for ev, level in session.execute(q.execution_options(yield_per=CHUNK_ROWS)):
        yield {
            "event_id": ev.id,
            "participant_id": ev.participant_id,
            "trial_id": ev.trial_id,
            "level": level,
            "type": ev.type,
            "media_time_s": ev.media_time_s,
            "client_ts_ms": ev.client_ts_ms,
            "server_ts": iso(ev.server_ts),
            "details": json.dumps(ev.details or {}, sort_keys=True),
        }


def _cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, str) and value[:1] in ("=", "+", "-", "@", "\t", "\r"):
        return "'" + value
    return value


def csv_stream(rows: Iterable[dict[str, Any]], columns: tuple[str, ...]) -> Iterator[str]:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for n, row in enumerate(rows, start=1):
        writer.writerow([_cell(row[c]) for c in columns])
        if n % CHUNK_ROWS == 0:
            yield buf.getvalue()
            buf.seek(0)
            buf.truncate()
    yield buf.getvalue()


def json_stream(rows: Iterable[dict[str, Any]]) -> Iterator[str]:
    yield "["
    first = True
    chunk: list[str] = []
    for row in rows:
        chunk.append(("" if first else ",") + json.dumps(row, ensure_ascii=False))
        first = False
        if len(chunk) >= CHUNK_ROWS:
            yield "".join(chunk)
            chunk = []
    yield "".join(chunk) + "]"


def _streamed(
    app: FastAPI,
    experiment_id: int,
    make_rows,
    fmt: str,  # noqa: ANN001
    columns: tuple[str, ...],
) -> Iterator[str]:
    """Rows read in a session of their own: the request's session is closed by the time a
    streamed body is sent."""
    factory = app.state.session_factory
    with factory() as session:
        experiment = session.get(Experiment, experiment_id)
        rows = make_rows(session, experiment)
        yield from (csv_stream(rows, columns) if fmt == "csv" else json_stream(rows))


def export_response(
    app: FastAPI,
    session: Session,
    experiment: Experiment,
    fmt: str,
    filters: Filters,
    kind: str = "choices",
) -> Response:
    """A streamed CSV/JSON download, or the zip bundle (fmt "zip")."""
    slug = experiment.slug
    if fmt == "zip":
        data = bundle_bytes(session, experiment)
        return Response(
            data,
            media_type="application/zip",
            headers={"Content-Disposition": f'attachment; filename="{slug}-bundle.zip"'},
        )
    if kind == "events":

        def make(s: Session, e: Experiment) -> Iterator[dict]:
            return event_rows(s, e, filters)

        columns = EVENT_COLUMNS
    elif kind == "responses":

        def make(s: Session, e: Experiment) -> Iterator[dict]:
            # As in the bundle's responses.csv: booleans as true/false (Frictionless).
            rows = responses_table.response_rows(s, e)
            if fmt != "csv":
                return rows
            return ({k: trial_export.csv_cell(v) for k, v in r.items()} for r in rows)

        columns = responses_table.RESPONSE_COLUMNS
    elif kind in PSYCHOPHYSICS_TABLES:
        fields, rows_of = PSYCHOPHYSICS_TABLES[kind]

        def make(s: Session, e: Experiment) -> Iterator[dict]:
            rows = rows_of(s, e)
            if fmt != "csv":
                return iter(rows)
            return ({k: trial_export.csv_cell(v) for k, v in r.items()} for r in rows)

        columns = tuple(name for name, _type, _meaning in fields)
    else:

        def make(s: Session, e: Experiment) -> Iterator[dict]:
            return choice_rows(s, e, filters)

        columns = CHOICE_COLUMNS
    media = "text/csv; charset=utf-8" if fmt == "csv" else "application/json"
    return StreamingResponse(
        _streamed(app, experiment.id, make, fmt, columns),
        media_type=media,
        headers={"Content-Disposition": f'attachment; filename="{slug}-{kind}.{fmt}"'},
    )


# A study's adjustment and detection tables: export kind -> (fields, rows).
PSYCHOPHYSICS_TABLES = {
    "adjustments": (psychophysics.ADJUST_FIELDS, psychophysics.adjust_rows),
    "detections": (psychophysics.DETECT_FIELDS, psychophysics.detect_rows),
}


def codebook() -> dict[str, Any]:
    return {
        "choices": CHOICE_CODEBOOK,
        "events": EVENT_CODEBOOK,
        "trials": {name: meaning for name, _type, meaning in trials_table.TRIAL_FIELDS},
        "responses": {name: meaning for name, _type, meaning in responses_table.RESPONSE_FIELDS},
        **{kind: {name: meaning for name, _type, meaning in fields}
           for kind, (fields, _rows) in PSYCHOPHYSICS_TABLES.items()},
        "notes": [
            "One row per participant in choices; preview participants are never exported.",
            "The publication bundle (zip) is pseudonymous: its choices.csv leaves out "
            "prolific_pid, study_id and session_id, which the researcher-only exports keep.",
            "A study's bundle adds trials.csv (one row per trial, participants under "
            "pseudonymous ids), responses.csv (one row per pick, ranking or rating of its "
            "comparison and rating trials, with the stimuli offered), study.toml (its file as "
            "it ran), orders.json (its order tables and each participant's rows) and "
            "datapackage.json (Frictionless); a study with adjust or detect blocks also "
            "adjustments.csv (one row per adjustment trial: start and final level) and "
            "detections.csv (one row per 2AFC detection trial).",
            "Times are UTC, ISO 8601. Levels are 0-based; shown_label is what was on screen.",
            "Exclusions: the experiment's stated rules (experiment.json), applied exactly as in "
            "the dashboard and the analysis API.",
        ],
    }


def codebook_markdown() -> str:
    lines = ["# stridelab export codebook", ""]
    trials = {name: meaning for name, _type, meaning in trials_table.TRIAL_FIELDS}
    answers = {name: meaning for name, _type, meaning in responses_table.RESPONSE_FIELDS}
    tables = [("choices.csv", CHOICE_CODEBOOK), ("events.csv", EVENT_CODEBOOK),
              ("trials.csv (studies)", trials), ("responses.csv (studies)", answers)]
    tables += [(f"{kind}.csv (studies)", {name: meaning for name, _type, meaning in fields})
               for kind, (fields, _rows) in PSYCHOPHYSICS_TABLES.items()]
    for table, book in tables:
        lines += [f"## {table}", "", "| column | meaning |", "|---|---|"]
        lines += [f"| `{k}` | {v.replace('|', '/')} |" for k, v in book.items()]
        lines.append("")
    lines += ["## Notes", ""] + [f"- {n}" for n in codebook()["notes"]]
    return "\n".join(lines) + "\n"


def experiment_document(session: Session, experiment: Experiment) -> dict[str, Any]:
    """The experiment with every version's frozen snapshot, for the bundle and the API."""
    return {
        "slug": experiment.slug,
        "title": experiment.title,
        "status": experiment.status,
        "current_version": experiment.current_version,
        "created_at": iso(experiment.created_at),
        "opened_at": iso(experiment.opened_at),
        "closed_at": iso(experiment.closed_at),
        "exclusion_rules": ExclusionRules.model_validate(
            experiment.exclusion_rules or {}
        ).model_dump(),
        "current": snapshot(session, experiment),
        "versions": [
            {
                "version": v.version,
                "created_at": iso(v.created_at),
                "consent_text": v.consent_text,
                "instructions_text": v.instructions_text,
                "snapshot": v.snapshot,
            }
            for v in versions_of(session, experiment)
        ],
    }


def _write_study_files(zf: zipfile.ZipFile, session: Session, experiment: Experiment) -> None:
    """A study's long-format trials, its file as it ran, its order tables and the data package
    that describes the trials table."""
    rows = (
        {k: trial_export.csv_cell(v) for k, v in row.items()}
        for row in trials_table.trial_rows(session, experiment)
    )
    zf.writestr("trials.csv", "".join(csv_stream(rows, trials_table.TRIAL_COLUMNS)))
    answers = (
        {k: trial_export.csv_cell(v) for k, v in row.items()}
        for row in responses_table.response_rows(session, experiment)
    )
    zf.writestr("responses.csv", "".join(csv_stream(answers, responses_table.RESPONSE_COLUMNS)))
    described = {"trials.csv": trials_table.TRIAL_FIELDS,
                 "responses.csv": responses_table.RESPONSE_FIELDS}
    for kind, (fields, rows_of) in PSYCHOPHYSICS_TABLES.items():
        rows = rows_of(session, experiment)
        if rows:
            zf.writestr(f"{kind}.csv", "".join(csv_stream(
                ({k: trial_export.csv_cell(v) for k, v in r.items()} for r in rows),
                tuple(name for name, _type, _meaning in fields))))
            described[f"{kind}.csv"] = fields
    zf.writestr("study.toml", experiment.study_text or "")
    zf.writestr("orders.json", json.dumps(trial_export.order_tables(session, experiment),
                                          indent=2))
    zf.writestr("datapackage.json", json.dumps(trial_export.datapackage(
        experiment.slug, described), indent=2))


def bundle_bytes(session: Session, experiment: Experiment, settings: Any = None) -> bytes:
    """The publication bundle: choices, events, the sets' manifests, the experiment with its
    versions, the analysis as shown in the dashboard, the codebook, and the versions."""
    buf = io.BytesIO()
    filters = Filters()
    set_ids = sorted({c.stimulus_set_id for c in conditions_of(session, experiment)})
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(
            "choices.csv",
            "".join(csv_stream(choice_rows(session, experiment, filters),
                               BUNDLE_CHOICE_COLUMNS)),
        )
        zf.writestr(
            "events.csv",
            "".join(csv_stream(event_rows(session, experiment, filters), EVENT_COLUMNS)),
        )
        for sid in set_ids:
            sset = session.get(StimulusSet, sid)
            zf.writestr(
                f"manifests/{sid}.json", json.dumps(sset.manifest, indent=2, sort_keys=True)
            )
        zf.writestr(
            "experiment.json", json.dumps(experiment_document(session, experiment), indent=2)
        )
        zf.writestr(
            "analysis.json", json.dumps(report.experiment_report(session, experiment), indent=2)
        )
        if experiment.study is not None:
            _write_study_files(zf, session, experiment)
        zf.writestr("codebook.md", codebook_markdown())
        zf.writestr("codebook.json", json.dumps(codebook(), indent=2))
        zf.writestr(
            "VERSION.json",
            json.dumps(
                {
                    "stridelab": __version__,
                    "exported_at": datetime.now(UTC).isoformat(),
                    "python": platform.python_version(),
                    "numpy": numpy.__version__,
                    "scipy": scipy.__version__,
                },
                indent=2,
            ),
        )
    return buf.getvalue()
