"""Trial orders of a study block: fixed, seeded random, Latin square and Williams designs.

Pure functions over slot indices 0..K-1 (a block's main trial slots; a set named twice is two
slots). A design is a list of rows, each a permutation of the slots; participants take rows in
turn (the least-filled row first, see `app.experiments.assignment`), so balance holds over any
multiple of the number of rows.

- `latin_square(k)`: the cyclic square, k rows: every slot in every position once.
- `williams(k)`: balanced for first-order carry-over (Williams 1949): every slot in every
  position equally often, and every ordered pair of slots adjacent equally often. For even k the
  square has k rows; for odd k no single square exists and the design is the square with each row
  reversed added, 2k rows.
- `random_order(k, rng)`: a permutation from a Generator seeded per participant.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

import numpy as np

ORDERS = ("fixed", "random", "latin_square", "williams")


class OrderError(ValueError):
    """A design that cannot be built; the message names the parameter."""


def _check_k(k: int) -> int:
    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        raise OrderError(f"trials: a block needs at least one main trial, got {k!r}")
    return k


def fixed(k: int) -> list[list[int]]:
    """One row: the slots in the study file's order."""
    return [list(range(_check_k(k)))]


def latin_square(k: int) -> list[list[int]]:
    """The cyclic Latin square: row r is r, r+1, ..., wrapping at k."""
    _check_k(k)
    return [[(r + c) % k for c in range(k)] for r in range(k)]


def williams(k: int) -> list[list[int]]:
    """A Williams design: k rows for even k, 2k rows for odd k (each row and its reverse)."""
    _check_k(k)
    # The first row 0, 1, k-1, 2, k-2, ...: the differences between neighbours take every
    # nonzero value once, so shifting it by each r pairs every slot with every other once.
    first = [0] + [((c + 1) // 2 if c % 2 else k - c // 2) % k for c in range(1, k)]
    rows = [[(x + r) % k for x in first] for r in range(k)]
    if k % 2 and k > 1:
        rows += [list(reversed(row)) for row in rows]
    return rows


def random_order(k: int, rng: np.random.Generator) -> list[int]:
    """A uniformly random permutation of the slots from the participant's Generator."""
    return [int(x) for x in rng.permutation(_check_k(k))]


def design(order: str, k: int) -> list[list[int]]:
    """The rows of a counterbalanced order (`fixed`, `latin_square`, `williams`); `random` has
    no rows (each participant draws a permutation)."""
    if order == "fixed":
        return fixed(k)
    if order == "latin_square":
        return latin_square(k)
    if order == "williams":
        return williams(k)
    if order == "random":
        return []
    raise OrderError(f"order: one of {', '.join(ORDERS)}, got {order!r}")


def position_counts(rows: Sequence[Sequence[int]]) -> Counter[tuple[int, int]]:
    """How often each (slot, position) occurs over the given rows."""
    return Counter((slot, pos) for row in rows for pos, slot in enumerate(row))


def carryover_counts(rows: Sequence[Sequence[int]]) -> Counter[tuple[int, int]]:
    """How often each ordered pair (a, b) of slots occurs with b directly after a."""
    return Counter((a, b) for row in rows for a, b in zip(row, row[1:], strict=False))
