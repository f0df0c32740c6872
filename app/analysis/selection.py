"""Selections for comparisons and pooled rows: `slug` (the experiment's conditions pooled) or
`slug:condition_id`. Exclusions are applied as everywhere else (report.load)."""

from __future__ import annotations

import numpy as np
from sqlalchemy.orm import Session

from app.analysis import report


def selection_counts(session: Session, selector: str) -> tuple[np.ndarray, str]:
    """Counts per level and a label for the selection."""
    slug, _, cond = selector.strip().partition(":")
    from app.admin.experiments import get_experiment

    experiment = get_experiment(session, slug.strip())
    if experiment is None:
        raise report.AnalysisError(f"selection: no experiment {slug!r}")
    data = report.load(session, experiment)
    parts = [(c, data.counts[c.id]) for c in data.conditions]
    if cond:
        try:
            cid = int(cond)
        except ValueError:
            raise report.AnalysisError(f"selection: {cond!r} is not a condition id") from None
        parts = [(c, n) for c, n in parts if c.id == cid]
        if not parts:
            raise report.AnalysisError(f"selection: no condition {cid} in {slug!r}")
        return parts[0][1], f"{experiment.slug}: {parts[0][0].label}"
    if not parts:
        raise report.AnalysisError(f"selection: {slug!r} has no conditions")
    total, _ = report.pooled_counts(parts)
    return total, experiment.slug


def padded(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    width = max(a.size, b.size)
    return np.pad(a, (0, width - a.size)), np.pad(b, (0, width - b.size))
