"""The participant side's refusals: each carries the HTTP status it maps to and a message fit to
show the participant."""

from __future__ import annotations


class ParticipationError(ValueError):
    """A participant-side refusal with a message fit to show the participant."""

    status_code = 422


class ExperimentNotFoundError(ParticipationError):
    status_code = 404


class ExperimentClosedError(ParticipationError):
    status_code = 410


class StudyFullError(ParticipationError):
    status_code = 409


class AlreadyParticipatedError(ParticipationError):
    status_code = 409


class InProgressElsewhereError(ParticipationError):
    """The panel id has an unfinished session in another browser, and this request brings no
    proof that it is that person's (the participant cookie, or the same Prolific SESSION_ID)."""

    status_code = 409


class NotEligibleError(ParticipationError):
    status_code = 403


class ConsentChangedError(ParticipationError):
    status_code = 409


class UnsupportedDesignError(ParticipationError):
    status_code = 409


class ParticipantNotFoundError(ParticipationError):
    status_code = 404


class ChoiceConflictError(ParticipationError):
    status_code = 409


class InvalidInputError(ParticipationError):
    status_code = 422


class TimeLimitError(ParticipationError):
    """A study's time limit has passed: nothing more is stored."""

    status_code = 410
