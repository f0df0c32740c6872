"""Who may take part and which condition they get: the arrival's identity and tokens, the
experiment's texts, balanced assignment, repeat participation and exclusions, and enrolment (the
participant, their condition and their trial). Functions take a session and flush; the request's
session dependency commits once.

Assignment is atomic per experiment: `enroll` first takes a write lock on the experiment's row (a
no-op UPDATE: a row lock on PostgreSQL, the database write lock on SQLite, where the UPDATE is the
transaction's first statement so the busy timeout applies), and only then counts and inserts. Two
arrivals can therefore never both see the same counts.
"""

from __future__ import annotations

import base64
import hashlib
import re
import secrets
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime, timedelta
from fractions import Fraction
from typing import Any

import numpy as np
from sqlalchemy import func, or_, select, update
from sqlalchemy.orm import Session

from app.db import dialect_insert, utcnow
from app.i18n import N_
from app.models import (
    Arrival,
    Condition,
    Experiment,
    ExperimentVersion,
    Participant,
    Stimulus,
    Trial,
    TrialStimulus,
)
from app.participation.errors import (
    AlreadyParticipatedError,
    ConsentChangedError,
    ExperimentClosedError,
    ExperimentNotFoundError,
    InProgressElsewhereError,
    InvalidInputError,
    NotEligibleError,
    StudyFullError,
    UnsupportedDesignError,
)
from app.participation.language import translated
from app.participation.sequence import enroll_sequence, study_taken

TOKEN_BYTES = 32  # 256 bits; the brief asks for at least 128
TOKEN_PATTERN = re.compile(r"^[A-Za-z0-9_-]{22,64}$")
# Prolific ids are 24 hex digits; other panels use similar opaque ids. Anything outside this set
# is refused rather than stored, so ids can be matched and exported safely.
EXTERNAL_ID_PATTERN = re.compile(r"^[A-Za-z0-9_.:@-]{1,64}$")
SUPPORTED_DESIGNS = ("pick_one",)
# Wider than the admin's slug rule on purpose: this only keeps junk away from the database.
SLUG_PATTERN = re.compile(r"^[A-Za-z0-9_-]{1,80}$")


@dataclass(frozen=True)
class Identity:
    """Who is arriving, as far as the URL, the browser cookie and the request tell."""

    prolific_pid: str | None = None
    study_id: str | None = None
    session_id: str | None = None
    external_pid: str | None = None
    browser_key: str | None = None
    user_agent: str = ""
    is_preview: bool = False


def clean_external_id(value: str | None, name: str) -> str | None:
    """An id from the URL: None when absent or blank; InvalidInputError naming the parameter
    when it is not a plain id of at most 64 characters."""
    if value is None or value.strip() == "":
        return None
    value = value.strip()
    if not EXTERNAL_ID_PATTERN.match(value):
        raise InvalidInputError(
            f"URL parameter {name} must be 1 to 64 letters, digits or the characters _ . : @ -"
        )
    return value


def _secret_token() -> str:
    return secrets.token_urlsafe(TOKEN_BYTES)


_token_source: list[Callable[[], str]] = [_secret_token]


def new_token() -> str:
    """A participant's token: secret, except inside `seeded_tokens`."""
    return _token_source[-1]()


@contextmanager
def seeded_tokens(seed: int) -> Iterator[None]:
    """Tokens from a Generator seeded by `seed` while the block runs (in this process).

    Only for the pilot's HTTP run: a participant's shown order and trials are seeded by their
    token, so a pilot whose tokens were secret could not be repeated. Never for a live server,
    whose tokens must not be guessable."""
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(0x70,))))

    def draw() -> str:
        return base64.urlsafe_b64encode(rng.bytes(TOKEN_BYTES)).rstrip(b"=").decode("ascii")

    _token_source.append(draw)
    try:
        yield
    finally:
        _token_source.remove(draw)


def token_looks_valid(token: str) -> bool:
    return bool(TOKEN_PATTERN.match(token))


# ----------------------------------------------------------------------------------------------
# Experiments and their texts


@dataclass(frozen=True)
class ConsentTexts:
    version: int
    consent_text: str
    instructions_text: str


def experiment_by_slug(session: Session, slug: str, *, preview: bool = False) -> Experiment:
    """The experiment participants join at /e/{slug}: open ones only, drafts too for previews."""
    # Only a plausible slug reaches the database (PostgreSQL refuses NUL characters outright).
    if not SLUG_PATTERN.match(slug):
        raise ExperimentNotFoundError(N_("There is no study at this address."))
    experiment = session.scalar(select(Experiment).where(Experiment.slug == slug))
    if experiment is None or (experiment.status == "draft" and not preview):
        raise ExperimentNotFoundError(N_("There is no study at this address."))
    if experiment.status == "closed" and not preview:
        raise ExperimentClosedError(N_("This study is closed. Thank you for your interest."))
    return experiment


def consent_texts(session: Session, experiment: Experiment,
                  language: str | None = None) -> ConsentTexts:
    """The texts of the experiment's current version: the frozen ExperimentVersion row when the
    experiment was opened (what every participant of that version saw), else the live texts;
    in `language` when the version has texts in it (`participation.language`)."""
    frozen = session.scalar(
        select(ExperimentVersion).where(
            ExperimentVersion.experiment_id == experiment.id,
            ExperimentVersion.version == experiment.current_version,
        )
    )
    if frozen is not None:
        texts = ConsentTexts(frozen.version, frozen.consent_text, frozen.instructions_text)
        translations = (frozen.snapshot or {}).get("translations")
    else:
        texts = ConsentTexts(
            experiment.current_version, experiment.consent_text, experiment.instructions_text
        )
        translations = experiment.translations
    if language is None or language == experiment.language:
        return texts
    return ConsentTexts(
        texts.version,
        translated(translations, language, "consent_text", texts.consent_text),
        translated(translations, language, "instructions_text", texts.instructions_text),
    )


# ----------------------------------------------------------------------------------------------
# Balanced assignment


@dataclass(frozen=True)
class ConditionLoad:
    condition_id: int
    taken: int  # completed + active (assigned within the timeout, not completed)
    target_n: int


def choose_condition(loads: Sequence[ConditionLoad], *, allow_full: bool = False) -> int | None:
    """The condition with the lowest taken / target among those not full; ties go to the lowest id.
    None when every condition is full (or none has a positive target). `allow_full` (previews,
    which never count) also considers full conditions."""
    best: tuple[Fraction, int] | None = None
    for load in loads:
        if load.target_n <= 0 or (load.taken >= load.target_n and not allow_full):
            continue
        key = (Fraction(load.taken, load.target_n), load.condition_id)
        if best is None or key < best:
            best = key
    return None if best is None else best[1]


def condition_loads(session: Session, experiment: Experiment, now: datetime) -> list[ConditionLoad]:
    """Completed plus active participants per active condition; previews never count."""
    active_since = now - timedelta(minutes=experiment.assignment_timeout_min)
    taken = (
        select(Participant.condition_id, func.count(Participant.id))
        .where(
            Participant.experiment_id == experiment.id,
            Participant.is_preview.is_(False),
            Participant.condition_id.is_not(None),
            or_(
                Participant.status == "completed",
                Participant.assigned_at >= active_since,
            ),
        )
        .group_by(Participant.condition_id)
    )
    counts = {cid: n for cid, n in session.execute(taken)}
    conditions = session.scalars(
        select(Condition)
        .where(Condition.experiment_id == experiment.id, Condition.active.is_(True))
        .order_by(Condition.id)
    )
    return [ConditionLoad(c.id, counts.get(c.id, 0), c.target_n) for c in conditions]


NOT_READY = N_("This study has no videos to show yet. Please try again later.")
FULL = N_("This study is full. Thank you for your interest.")


def _study_full(session: Session, experiment: Experiment, now: datetime) -> bool:
    target = int((experiment.study or {}).get("target_participants", 0))
    return study_taken(session, experiment, now) >= target


def check_room(session: Session, experiment: Experiment, now: datetime | None = None) -> None:
    """StudyFullError unless a new participant could be assigned now."""
    if experiment.study is not None:
        if _study_full(session, experiment, now or utcnow()):
            raise StudyFullError(FULL)
        return
    loads = condition_loads(session, experiment, now or utcnow())
    if not loads:
        raise StudyFullError(NOT_READY)
    if choose_condition(loads) is None:
        raise StudyFullError(FULL)


def is_full(session: Session, experiment: Experiment, now: datetime | None = None) -> bool:
    if experiment.study is not None:
        return _study_full(session, experiment, now or utcnow())
    return choose_condition(condition_loads(session, experiment, now or utcnow())) is None


def _lock_experiment(session: Session, experiment_id: int) -> None:
    session.execute(
        update(Experiment)
        .where(Experiment.id == experiment_id)
        .values(current_version=Experiment.current_version)
        .execution_options(synchronize_session=False)
    )


# ----------------------------------------------------------------------------------------------
# Repeat participation


def _identity_clauses(identity: Identity) -> list[Any]:
    clauses: list[Any] = []
    if identity.prolific_pid:
        # Prolific's IDs are case-insensitive (the unique index is on lower(prolific_pid)).
        clauses.append(func.lower(Participant.prolific_pid) == identity.prolific_pid.lower())
    if identity.external_pid:
        clauses.append(Participant.external_pid == identity.external_pid)
    if identity.browser_key:
        clauses.append(Participant.browser_key == identity.browser_key)
    return clauses


def record_arrival(
    session: Session, experiment: Experiment, identity: Identity, now: datetime | None = None
) -> bool:
    """Record this browser's first view of the experiment's consent page, once per browser even
    for two requests racing; False for previews and requests without a browser key, which are
    not arrivals."""
    if identity.is_preview or not identity.browser_key:
        return False
    session.execute(
        dialect_insert(session)(Arrival)
        .values(experiment_id=experiment.id, browser_key=identity.browser_key,
                prolific_pid=identity.prolific_pid, arrived_at=now or utcnow())
        .on_conflict_do_nothing(index_elements=["experiment_id", "browser_key"])
    )  # fmt: skip
    return True


def _arrived_at(session: Session, experiment: Experiment, browser_key: str) -> datetime | None:
    return session.scalar(
        select(Arrival.arrived_at).where(
            Arrival.experiment_id == experiment.id, Arrival.browser_key == browser_key
        )
    )


def existing_participant(
    session: Session, experiment: Experiment, identity: Identity
) -> Participant | None:
    """The participant this arrival already is, to resume; AlreadyParticipatedError when this
    person or browser has completed the experiment, or the browser holds someone else's session."""
    if identity.is_preview:
        return None
    clauses = _identity_clauses(identity)
    if not clauses:
        return None
    matches = list(
        session.scalars(
            select(Participant)
            .where(
                Participant.experiment_id == experiment.id,
                Participant.is_preview.is_(False),
                or_(*clauses),
            )
            .order_by(Participant.id)
        )
    )
    if not matches:
        return None
    if any(m.status == "completed" for m in matches):
        raise AlreadyParticipatedError(
            N_("You have already taken part in this study. Thank you!"))
    arriving = _panel_id(identity.prolific_pid, identity.external_pid)
    elsewhere = False
    for match in matches:
        known = _panel_id(match.prolific_pid, match.external_pid)
        if not (arriving is None or known is None or known == arriving):
            continue
        if identity.browser_key and match.browser_key == identity.browser_key:
            return match
        # Another browser with the same panel id resumes only with the same Prolific session
        # (SESSION_ID is issued per attempt): knowing someone's PID is not enough.
        if (identity.prolific_pid and match.prolific_pid and identity.session_id
                and match.session_id == identity.session_id):  # fmt: skip
            return match
        elsewhere = True
    if elsewhere:
        raise InProgressElsewhereError(N_(
            "This study is already in progress in another browser. Please continue it there; "
            "if you cannot, contact the researcher through Prolific."
        ))
    # The browser holds an unfinished session of a different panel id: one browser, one person.
    raise AlreadyParticipatedError(
        N_("This browser has already been used to take part in this study."))


def _panel_id(prolific_pid: str | None, external_pid: str | None) -> str | None:
    """The id a panel gave this person, compared case-insensitively for Prolific's."""
    if prolific_pid:
        return "prolific:" + prolific_pid.lower()
    return ("pid:" + external_pid) if external_pid else None


def check_exclusions(session: Session, experiment: Experiment, identity: Identity) -> None:
    """NotEligibleError when this person or browser took part in an experiment listed in
    `exclude_experiments` (by slug): the paper used new subjects for every experiment."""
    slugs = [s for s in (experiment.exclude_experiments or []) if isinstance(s, str) and s]
    clauses = _identity_clauses(identity)
    if identity.is_preview or not slugs or not clauses:
        return
    earlier = session.scalar(
        select(func.count(Participant.id))
        .join(Experiment, Experiment.id == Participant.experiment_id)
        .where(
            Experiment.slug.in_(slugs),
            Experiment.id != experiment.id,
            Participant.is_preview.is_(False),
            or_(*clauses),
        )
    )
    if earlier:
        raise NotEligibleError(N_(
            "You are not eligible for this study because you took part in a related one. "
            "Thank you for your interest."
        ))


# ----------------------------------------------------------------------------------------------
# Enrolment


@dataclass(frozen=True)
class Enrolment:
    participant: Participant
    resumed: bool


def shown_order(n: int, display_order: str, token: str) -> list[int]:
    """Indices into the level-sorted stimuli, in the order shown. Shuffled orders come from a
    Generator seeded by the participant's token, so an order can be recomputed (it is also
    stored, in trial_stimuli)."""
    if display_order == "increasing":
        return list(range(n))
    if display_order == "shuffled":
        seed = int.from_bytes(hashlib.sha256(token.encode()).digest(), "big")
        rng = np.random.default_rng(np.random.SeedSequence(seed))
        return [int(i) for i in rng.permutation(n)]
    raise InvalidInputError(
        f"display_order must be 'increasing' or 'shuffled', not {display_order!r}"
    )


def enroll(
    session: Session,
    experiment: Experiment,
    identity: Identity,
    *,
    consent_version: int,
    now: datetime | None = None,
) -> Enrolment:
    """Consent given: resume the arrival's existing session, or create a participant assigned to
    the least-filled condition with its trial. Raises ConsentChangedError, AlreadyParticipatedError,
    NotEligibleError, StudyFullError or UnsupportedDesignError."""
    now = now or utcnow()
    if experiment.design not in SUPPORTED_DESIGNS:
        raise UnsupportedDesignError(
            f"This study uses the design {experiment.design!r}, which stridelab cannot run yet."
        )
    _lock_experiment(session, experiment.id)
    session.refresh(experiment)
    texts = consent_texts(session, experiment)
    if consent_version != texts.version:
        raise ConsentChangedError(
            N_("The consent text of this study has changed since you opened it; please read it "
               "again.")
        )
    found = existing_participant(session, experiment, identity)
    if found is not None:
        return Enrolment(found, resumed=True)
    check_exclusions(session, experiment, identity)

    if experiment.study is not None:
        if not identity.is_preview and _study_full(session, experiment, now):
            raise StudyFullError(FULL)
        condition, stimuli = None, []
    else:
        loads = condition_loads(session, experiment, now)
        condition_id = choose_condition(loads, allow_full=identity.is_preview)
        if condition_id is None:
            raise StudyFullError(FULL if loads else NOT_READY)
        condition = session.get_one(Condition, condition_id)
        stimuli = list(
            session.scalars(
                select(Stimulus)
                .where(Stimulus.set_id == condition.stimulus_set_id, Stimulus.is_catch.is_(False))
                .order_by(Stimulus.level)
            )
        )
        if not stimuli:
            raise StudyFullError(NOT_READY)

    token = new_token()
    # A POST without the GET before it (a resubmitted form, a cleared cookie) arrives here.
    arrived_at = now
    if record_arrival(session, experiment, identity, now):
        arrived_at = _arrived_at(session, experiment, str(identity.browser_key)) or now
    participant = Participant(
        token=token,
        experiment_id=experiment.id,
        experiment_version=texts.version,
        condition_id=None if condition is None else condition.id,
        status="assigned",
        is_preview=identity.is_preview,
        # A preview must never block its researcher's browser from the real study.
        prolific_pid=None if identity.is_preview else identity.prolific_pid,
        study_id=identity.study_id,
        session_id=identity.session_id,
        external_pid=None if identity.is_preview else identity.external_pid,
        browser_key=None if identity.is_preview else identity.browser_key,
        consent_version=texts.version,
        user_agent=identity.user_agent[:500],
        client_info={},
        arrived_at=arrived_at,
        consented_at=now,
        assigned_at=now,
    )
    session.add(participant)
    session.flush()
    if experiment.study is not None:
        limit_min = int(experiment.study.get("time_limit_min", experiment.assignment_timeout_min))
        participant.deadline_at = now + timedelta(minutes=limit_min)
        enroll_sequence(session, experiment, participant, now)
        return Enrolment(participant, resumed=False)
    trial = Trial(participant_id=participant.id, index=0, design=experiment.design, created_at=now)
    session.add(trial)
    session.flush()
    base = experiment.label_base
    for position, index in enumerate(shown_order(len(stimuli), experiment.display_order, token)):
        session.add(
            TrialStimulus(
                trial_id=trial.id,
                position=position,
                stimulus_id=stimuli[index].id,
                label=str(position + base),
            )
        )
    session.flush()
    return Enrolment(participant, resumed=False)
