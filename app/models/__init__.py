"""ORM models, one module per aggregate. Importing this package registers every table on Base."""

from app.models.admin import AdminUser, ApiToken, AuditLog
from app.models.experiment import Condition, Experiment, ExperimentVersion
from app.models.jobs import PrecomputeJob
from app.models.participant import (
    Arrival,
    Choice,
    DetectionRun,
    Participant,
    ParticipantOrder,
    Response,
    Trial,
    TrialStimulus,
    ViewEvent,
)
from app.models.stimulus import Stimulus, StimulusSet

__all__ = [
    "AdminUser",
    "Arrival",
    "ApiToken",
    "AuditLog",
    "Choice",
    "Condition",
    "DetectionRun",
    "Experiment",
    "ExperimentVersion",
    "Participant",
    "ParticipantOrder",
    "PrecomputeJob",
    "Response",
    "Stimulus",
    "StimulusSet",
    "Trial",
    "TrialStimulus",
    "ViewEvent",
]
