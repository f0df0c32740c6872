"""Counterbalanced trial orders: Latin squares and Williams designs hold their balance over any
multiple of their rows; a repeat trial is its own slot."""

from __future__ import annotations

import numpy as np
import pytest

from app.experiments.orders import (
    OrderError,
    carryover_counts,
    design,
    latin_square,
    random_order,
    williams,
)


def _assign(rows: list[list[int]], n_participants: int) -> list[list[int]]:
    """Rows taken least-filled first, as participants arrive (ties: the lowest row)."""
    filled = [0] * len(rows)
    out = []
    for _ in range(n_participants):
        k = min(range(len(rows)), key=lambda r: (filled[r], r))
        filled[k] += 1
        out.append(rows[k])
    return out


def _assert_balanced(sequences: list[list[int]], k: int) -> None:
    n = len(sequences)
    for pos in range(k):
        column = [s[pos] for s in sequences]
        assert {column.count(slot) for slot in range(k)} == {n // k}, f"position {pos}"
    pairs = carryover_counts(sequences)
    assert len(pairs) == k * (k - 1), "every ordered pair of different slots occurs"
    assert len(set(pairs.values())) == 1, f"ordered pairs unequally often: {pairs}"
    assert all(a != b for a, b in pairs)


def test_williams_over_48_participants_is_exactly_balanced():
    # 4 main trial slots: sine, white, clip and sine again (a repeat is its own slot).
    rows = williams(4)
    assert len(rows) == 4
    _assert_balanced(_assign(rows, 48), 4)


def test_an_odd_block_takes_the_two_square_williams_design_over_a_multiple_of_10():
    rows = williams(5)
    assert len(rows) == 10
    for n in (10, 20, 50):
        _assert_balanced(_assign(rows, n), 5)
    # One square alone is not balanced for carry-over when k is odd: some pairs never meet.
    assert len(carryover_counts(rows[:5])) < 5 * 4


@pytest.mark.parametrize("k", [2, 3, 4, 6, 7, 8])
def test_williams_rows_are_permutations_and_balanced(k):
    rows = williams(k)
    assert all(sorted(r) == list(range(k)) for r in rows)
    _assert_balanced(rows, k)


@pytest.mark.parametrize("k", [1, 2, 5, 8])
def test_latin_square_puts_every_slot_in_every_position_once(k):
    rows = latin_square(k)
    assert len(rows) == k and all(sorted(r) == list(range(k)) for r in rows)
    for pos in range(k):
        assert sorted(r[pos] for r in rows) == list(range(k))


def test_random_orders_are_seeded_permutations():
    a = random_order(6, np.random.default_rng(3))
    assert a == random_order(6, np.random.default_rng(3))
    assert sorted(a) == list(range(6))
    assert design("random", 6) == []
    assert design("fixed", 3) == [[0, 1, 2]]


@pytest.mark.parametrize("bad", [0, -1, 1.5, True])
def test_bad_sizes_and_orders_are_clear_errors(bad):
    with pytest.raises(OrderError, match="trials"):
        williams(bad)
    with pytest.raises(OrderError, match="order: one of"):
        design("balanced", 3)
