"""Comparison schedules over a set's N levels, per participant: the screens of the `ab`, `abc`
and `rate` tasks.

Pairs (`ab`):
- `all_pairs`: every unordered pair of levels once, N(N-1)/2 trials, in a shuffled order;
- `balanced_incomplete`: k pairs per participant, drawn so that within the participant every
  level appears equally often (2k appearances over N levels: the counts differ by at most one)
  and no pair repeats (k <= N(N-1)/2).

Triples (`abc`): `all_pairs` gives every triple, N(N-1)(N-2)/6 trials; `balanced_incomplete` k
distinct triples, each the three levels shown least often so far (ties at random), so the
counts again differ by at most one. A triple's shown order is rotated by the participant number,
so across participants every level takes every position equally often.

Ratings (`rate`): every level once, shuffled, in screens of `per_screen` videos.

Adjustment (`adjust`): one screen of every level in increasing order (position = level), one
shown at a time. Detection (`detect`): `trials_per_run` screens whose two levels are chosen when
the screen's turn comes, from the answers before it (`app.participation.detection`): here each
is the empty tuple.

In both, which level is shown on the left alternates across participants: participant number m
(in enrolment order) shows its pair {i, j} with the lower level on the left when (m + i + j) is
even, so any two consecutive participants who share a pair see it in both orders, and over the
participants every pair is shown in both orders equally often. All randomness comes from the
Generator the caller passes in (the participant's own, seeded from its token); the schedule is
stored with the participant's trials, so a reload never changes it.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

SCHEDULES = ("all_pairs", "balanced_incomplete")


class ScheduleError(ValueError):
    """A schedule that cannot be made; the message names the key."""


def n_pairs(n_levels: int) -> int:
    return n_levels * (n_levels - 1) // 2


def orient(pair: tuple[int, int], participant_number: int) -> tuple[int, int]:
    """(left, right) for this participant: the lower level left when m + i + j is even."""
    lo, hi = sorted(pair)
    return (lo, hi) if (participant_number + lo + hi) % 2 == 0 else (hi, lo)


def _balanced_pairs(n_levels: int, k: int, rng: np.random.Generator) -> list[tuple[int, int]]:
    """k distinct pairs in which every level appears r or r + 1 times (2k = r N + extra): the
    degree sequence is drawn (which levels get the extra one, at random), then realised as a
    simple graph by Havel and Hakimi's construction (repeatedly join the level with the most
    pairs still due to the levels with the next most; ties broken at random). A near-regular
    sequence with an even sum is always graphical, so this never fails."""
    base, extra = divmod(2 * k, n_levels)
    due = np.full(n_levels, base)
    due[rng.permutation(n_levels)[:extra]] += 1
    tiebreak = rng.random(n_levels)
    pairs: list[tuple[int, int]] = []
    while due.max() > 0:
        order = sorted(range(n_levels), key=lambda v: (-due[v], tiebreak[v]))
        v = order[0]
        partners = [u for u in order[1:] if due[u] > 0][: due[v]]
        if len(partners) < due[v]:
            raise ScheduleError(f"pairs_per_participant: {k} pairs of {n_levels} levels cannot "
                                "be balanced")  # unreachable for near-regular sequences
        for u in partners:
            pairs.append((min(u, v), max(u, v)))
            due[u] -= 1
        due[v] = 0
        tiebreak = rng.random(n_levels)
    return pairs


def pair_schedule(schedule: str, n_levels: int, *, participant_number: int,
                  rng: np.random.Generator, pairs_per_participant: int | None = None
                  ) -> list[tuple[int, int]]:
    """The participant's (left, right) level pairs, in trial order."""
    if n_levels < 2:
        raise ScheduleError(f"levels: a pair needs a set of at least 2 levels, got {n_levels}")
    if schedule == "all_pairs":
        pairs = list(combinations(range(n_levels), 2))
    elif schedule == "balanced_incomplete":
        k = pairs_per_participant
        if k is None or isinstance(k, bool) or not 1 <= k <= n_pairs(n_levels):
            raise ScheduleError(
                f"pairs_per_participant: from 1 to {n_pairs(n_levels)} (the distinct pairs of "
                f"{n_levels} levels), got {k!r}")
        pairs = _balanced_pairs(n_levels, k, rng)
    else:
        raise ScheduleError(f"schedule: one of {', '.join(SCHEDULES)}, got {schedule!r}")
    order = rng.permutation(len(pairs))
    return [orient(pairs[int(i)], participant_number) for i in order]


def level_counts(pairs: list[tuple[int, int]], n_levels: int) -> np.ndarray:
    counts = np.zeros(n_levels, dtype=int)
    for a, b in pairs:
        counts[a] += 1
        counts[b] += 1
    return counts


def n_triples(n_levels: int) -> int:
    return n_levels * (n_levels - 1) * (n_levels - 2) // 6


def _balanced_triples(n_levels: int, k: int, rng: np.random.Generator
                      ) -> list[tuple[int, int, int]]:
    counts = np.zeros(n_levels, dtype=int)
    used: set[tuple[int, int, int]] = set()
    out: list[tuple[int, int, int]] = []
    for _ in range(k):
        tiebreak = rng.random(n_levels)
        order = sorted(range(n_levels), key=lambda v: (counts[v], tiebreak[v]))
        # The least-shown three, or the least-shown unused triple by total count.
        best = None
        for triple in combinations(order, 3):
            key = tuple(sorted(triple))
            if key not in used:
                best = key
                break
        if best is None:  # unreachable: k <= n_triples
            raise ScheduleError(f"pairs_per_participant: {k} triples of {n_levels} levels")
        used.add(best)
        counts[list(best)] += 1
        out.append(best)  # type: ignore[arg-type]
    return out


def triple_schedule(schedule: str, n_levels: int, *, participant_number: int,
                    rng: np.random.Generator, triples_per_participant: int | None = None
                    ) -> list[tuple[int, int, int]]:
    """The participant's triples in shown order (left to right), in trial order."""
    if n_levels < 3:
        raise ScheduleError(f"levels: a triple needs a set of at least 3 levels, got {n_levels}")
    if schedule == "all_pairs":
        triples = list(combinations(range(n_levels), 3))
    elif schedule == "balanced_incomplete":
        k = triples_per_participant
        if k is None or isinstance(k, bool) or not 1 <= k <= n_triples(n_levels):
            raise ScheduleError(
                f"pairs_per_participant: from 1 to {n_triples(n_levels)} (the distinct triples "
                f"of {n_levels} levels), got {k!r}")
        triples = _balanced_triples(n_levels, k, rng)
    else:
        raise ScheduleError(f"schedule: one of {', '.join(SCHEDULES)}, got {schedule!r}")
    order = rng.permutation(len(triples))
    out = []
    for i in order:
        t = sorted(triples[int(i)])
        r = (participant_number + sum(t)) % 3
        rotated = t[r:] + t[:r]
        # Odd participants see the rotation mirrored, so each level also meets each neighbour
        # on both sides.
        out.append(tuple(rotated if participant_number % 2 == 0 else rotated[::-1]))
    return out  # type: ignore[return-value]


def rating_screens(n_levels: int, per_screen: int, rng: np.random.Generator
                   ) -> list[tuple[int, ...]]:
    """Every level once, in a shuffled order, cut into screens of `per_screen` videos."""
    if per_screen < 1:
        raise ScheduleError(f"per_screen: at least 1, got {per_screen}")
    order = [int(k) for k in rng.permutation(n_levels)]
    return [tuple(order[i:i + per_screen]) for i in range(0, n_levels, per_screen)]


PENDING: tuple[int, ...] = ()  # a detection screen whose levels are chosen when it comes


def screens(task: str, n_levels: int, *, schedule: str = "all_pairs",
            pairs_per_participant: int | None = None, per_screen: int = 1,
            participant_number: int = 0, rng: np.random.Generator,
            trials_per_run: int = 40) -> list[tuple[int, ...]]:
    """A comparison or rating block's screens for one named set: per screen the level indices
    (0..N-1) in the order shown. pick_one has a single screen of every level (its own display
    order applies)."""
    if task == "ab":
        return list(pair_schedule(schedule, n_levels, participant_number=participant_number,
                                  rng=rng, pairs_per_participant=pairs_per_participant))
    if task == "abc":
        return list(triple_schedule(schedule, n_levels, participant_number=participant_number,
                                    rng=rng, triples_per_participant=pairs_per_participant))
    if task == "rate":
        return rating_screens(n_levels, per_screen, rng)
    if task == "detect":
        return [PENDING] * trials_per_run
    return [tuple(range(n_levels))]


def screens_per_set(task: str, n_levels: int, schedule: str = "all_pairs",
                    pairs_per_participant: int | None = None, per_screen: int = 1,
                    trials_per_run: int = 40) -> int:
    """How many screens `screens` gives for one named set (the plan's trial count)."""
    if task in ("ab", "abc"):
        if schedule == "balanced_incomplete" and pairs_per_participant is not None:
            return pairs_per_participant
        return n_pairs(n_levels) if task == "ab" else n_triples(n_levels)
    if task == "rate":
        return -(-n_levels // max(per_screen, 1))
    if task == "detect":
        return trials_per_run
    return 1
