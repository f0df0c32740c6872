"""A participant's random draws: each from a Generator seeded by the participant's token and
what it is drawn for, so every draw can be recomputed (and is also stored)."""

from __future__ import annotations

import hashlib

import numpy as np


def token_rng(token: str, *purpose: object) -> np.random.Generator:
    """A Generator seeded from the participant's token and what it is drawn for, so every draw
    of a participant can be recomputed (and is also stored)."""
    digest = hashlib.sha256("\x1f".join([token, *map(str, purpose)]).encode()).digest()
    return np.random.default_rng(np.random.SeedSequence(int.from_bytes(digest, "big")))
