"""The experiment service: experiments, their versions and conditions, opening and closing, the
dashboard's listings, and deleting a participant's data. `schemas` holds the inputs and the error;
`service` the operations (they take a session and flush; the caller commits)."""

from app.experiments.schemas import (
    ConditionInput,
    ExperimentInput,
    ExperimentServiceError,
    explain,
    service_error_fields,
)
from app.experiments.service import (
    add_condition,
    chosen_counts,
    close_experiment,
    condition_dicts,
    conditions_of,
    create_experiment,
    data_deletion_log,
    delete_participant_data,
    get_experiment,
    list_experiments,
    open_experiment,
    participant_counts,
    participant_rows,
    prolific_link,
    set_condition_active,
    sets_to_add,
    settings_of,
    snapshot,
    update_experiment,
    versions_of,
)

__all__ = [
    # inputs and errors
    "ConditionInput",
    "ExperimentInput",
    "ExperimentServiceError",
    "explain",
    "service_error_fields",
    # changes (each audited)
    "add_condition",
    "close_experiment",
    "create_experiment",
    "delete_participant_data",
    "open_experiment",
    "set_condition_active",
    "update_experiment",
    # reads
    "chosen_counts",
    "condition_dicts",
    "conditions_of",
    "data_deletion_log",
    "get_experiment",
    "list_experiments",
    "participant_counts",
    "participant_rows",
    "prolific_link",
    "sets_to_add",
    "settings_of",
    "snapshot",
    "versions_of",
]
