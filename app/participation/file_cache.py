"""The files a participant's trial shows, by (token, trial index) -> position, kept in memory.

A trial's page fetches every video and poster of the trial by position, and the mapping never
changes once the participant is enrolled (the trial's stimuli are stored at enrolment), so the
state request that describes a trial primes this cache and the file requests are answered
without a database round trip. Bounded (least recently used out) and aged (an entry lives an
hour), per server process; a miss falls back to the database. It holds stimulus file names
only, nothing about the participant; after a participant's data are deleted, their token can
still fetch the stimulus videos it was shown until its entries age out.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from dataclasses import dataclass

MAX_TRIALS = 50_000
TTL_S = 3600.0


@dataclass(frozen=True)
class OfferedFile:
    set_id: str
    video: str
    poster: str


class TrialFiles:
    def __init__(self, max_trials: int = MAX_TRIALS, ttl_s: float = TTL_S) -> None:
        self._entries: OrderedDict[tuple[str, int], tuple[float, dict[int, OfferedFile]]] = (
            OrderedDict())
        self._lock = threading.Lock()  # filled from the thread pool, read on the event loop
        self.max_trials = max_trials
        self.ttl_s = ttl_s

    def get(self, token: str, index: int) -> dict[int, OfferedFile] | None:
        with self._lock:
            hit = self._entries.get((token, index))
            if hit is None:
                return None
            stamp, files = hit
            if time.monotonic() - stamp > self.ttl_s:
                del self._entries[(token, index)]
                return None
            self._entries.move_to_end((token, index))
            return files

    def put(self, token: str, index: int, files: dict[int, OfferedFile]) -> None:
        with self._lock:
            self._entries[(token, index)] = (time.monotonic(), dict(files))
            self._entries.move_to_end((token, index))
            while len(self._entries) > self.max_trials:
                self._entries.popitem(last=False)

    def __len__(self) -> int:
        return len(self._entries)
