"""Selections for comparisons and pooled rows: `slug` (the experiment's conditions pooled) or
`slug:condition_id`. Exclusions are applied as everywhere else (report.load). The dashboard, the
API and `stridelab analyze` compare and pool through `compare` and `pool`; each surface shapes
the result (and names its parameter in errors) itself."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from app.analysis import report
from app.experiments import get_experiment

# The most selections one pooled row may take (the dashboard and the API).
MAX_POOLED = 50


class PoolError(report.AnalysisError):
    """A pool that cannot be made of these selections; the message does not name the parameter
    (each surface prefixes its own)."""


def selection_counts(session: Session, selector: str) -> tuple[np.ndarray, str]:
    """Counts per level and a label for the selection."""
    slug, _, cond = selector.strip().partition(":")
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


@dataclass(frozen=True)
class Comparison:
    """Two selections' counts, padded to the same number of levels."""

    label_a: str
    label_b: str
    counts_a: np.ndarray
    counts_b: np.ndarray

    def rows(self, bootstrap_seed: int) -> list[dict[str, Any]]:
        """Table 2 rows keyed "a" and "b"."""
        return [
            report.summary_row("a", self.label_a, self.counts_a, None, bootstrap_seed),
            report.summary_row("b", self.label_b, self.counts_b, None, bootstrap_seed),
        ]

    def tests(self) -> dict[str, Any]:
        return report.comparison_dict(self.counts_a, self.counts_b)


def compare(session: Session, a: str, b: str) -> Comparison:
    """AnalysisError naming the selection that cannot be made."""
    counts_a, label_a = selection_counts(session, a)
    counts_b, label_b = selection_counts(session, b)
    counts_a, counts_b = padded(counts_a, counts_b)
    return Comparison(label_a, label_b, counts_a, counts_b)


@dataclass(frozen=True)
class Pool:
    """Selections pooled into one row (the paper's "All"): each part's counts and label, and
    their sum."""

    parts: list[tuple[np.ndarray, str]]
    total: np.ndarray

    @property
    def joined_label(self) -> str:
        return " + ".join(label for _, label in self.parts)

    def part_rows(self, key_prefix: str, bootstrap_seed: int) -> list[dict[str, Any]]:
        """One Table 2 row per part, keyed `key_prefix` + its index."""
        return [
            report.summary_row(f"{key_prefix}{i}", label, counts, None, bootstrap_seed)
            for i, (counts, label) in enumerate(self.parts)
        ]

    def row(self, key: str, label: str, bootstrap_seed: int) -> dict[str, Any]:
        """The pooled Table 2 row."""
        return report.summary_row(key, label, self.total, None, bootstrap_seed)

    def distribution(self) -> dict[str, Any]:
        return report.distribution_checks(self.total)


def pool(
    session: Session, selectors: Sequence[str], *, max_selections: int | None = None
) -> Pool:
    """The selections pooled: PoolError when there are more than `max_selections` or their
    numbers of levels differ, AnalysisError naming a selection that cannot be made."""
    if max_selections is not None and len(selectors) > max_selections:
        raise PoolError(f"at most {max_selections} selections")
    parts = [selection_counts(session, s) for s in selectors]
    if len({c.size for c, _ in parts}) != 1:
        raise PoolError("pooled selections must have the same number of levels")
    return Pool(parts, np.sum([c for c, _ in parts], axis=0))
