"""The research tools' own error: a bad argument or missing input of a report, figure or
validation run. The CLI prints it without a traceback and exits with status 2, as for CliError."""

from __future__ import annotations


class ResearchError(Exception):
    """A user-facing error of a research tool; the message names the argument."""
