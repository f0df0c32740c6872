"""Where an adjustment trial's video continues when the participant switches level: at the same
gait phase, not the same clock time.

A clip set's levels share their gait path (the same frames of the clip, noise added to the arms),
so the same phase is the same frame index and the switch is seamless. A simulated runner's levels
drift apart in gait phase (noise changes the timing of every step), so the same frame index can
jump the legs by a large part of a stride; mapping the time to the same phase of the same cycle
keeps the legs where they were (docs/tasks.md gives the measured jumps of both rules). Each
level's trajectory file holds the gait phase coordinate per frame (`cycle_u`: whole cycles
counted from the first right touchdown); the page gets, per level, the video times at which it
passes each whole cycle, and maps a time by its cycle and fraction.
"""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path

import numpy as np

from app.stimuli.router import resolve_media


def cycle_times_s(times_s: np.ndarray, cycle_u: np.ndarray) -> list[float]:
    """The video times (s from the first frame) at which `cycle_u` passes each whole number,
    linearly interpolated between frames; empty when the coordinate does not increase."""
    t = np.asarray(times_s, dtype=float) - float(times_s[0])
    u = np.asarray(cycle_u, dtype=float)
    if u.size < 2 or np.any(np.diff(u) < 0) or u[-1] <= u[0]:
        return []
    # Frames before the first touchdown hold u at its first value: a knot there is not a
    # crossing, so knots start above it.
    first = math.floor(u[0]) + 1
    knots = np.arange(first, math.floor(u[-1]) + 1, dtype=float)
    keep = np.concatenate([[True], np.diff(u) > 0])
    return [round(float(x), 5) for x in np.interp(knots, u[keep], t[keep])]


@lru_cache(maxsize=512)
def _level_cycle_times(path: str, mtime_ns: int) -> tuple[float, ...]:
    with np.load(path, allow_pickle=False) as data:
        return tuple(cycle_times_s(data["times_s"], data["cycle_u"]))


def level_cycle_times(media_dir: Path, set_id: str, trajectory: str) -> list[float]:
    """A level's whole-cycle times from its trajectory file (cached; sets are immutable). A
    missing or unreadable file gives no times: the page then keeps the clock time."""
    path = resolve_media(media_dir, set_id, trajectory)
    if path is None:
        return []
    try:
        return list(_level_cycle_times(str(path), path.stat().st_mtime_ns))
    except (OSError, KeyError, ValueError):
        return []


def mapped_time_s(t_s: float, source: list[float], target: list[float]) -> float:
    """The time in the target level at the same cycle and fraction as `t_s` in the source (the
    page's rule, here for tests and measurements); outside the shared knots the offset from
    the nearest knot is kept, and without knots the time itself."""
    n = min(len(source), len(target))
    if n == 0:
        return t_s
    if t_s < source[0]:
        return target[0] - (source[0] - t_s)
    for c in range(n - 1):
        if source[c] <= t_s < source[c + 1]:
            f = (t_s - source[c]) / (source[c + 1] - source[c])
            return target[c] + f * (target[c + 1] - target[c])
    return target[n - 1] + (t_s - source[n - 1])


def switch_table(media_dir: Path, manifest: dict, offered: list) -> list[tuple[int, list[float]]]:
    """(position, whole-cycle times) of every shown level of an adjust trial, from the set's
    manifest (`levels[].trajectory`)."""
    trajectory = {int(lv["level"]): lv.get("trajectory") for lv in manifest.get("levels", [])}
    out = []
    for o in offered:
        rel = trajectory.get(int(o.level))
        out.append((o.position, level_cycle_times(media_dir, o.set_id, rel) if rel else []))
    return out
