"""Sweeps: one TOML file names a whole study's stimuli, the product of sources (runners and clips),
noise types, injections and seeds, each one stimulus set.

```toml
runners = ["male", "female"]                        # and/or
clips = ["../shared/mocap/cmu-09/09_01.bvh"]        # relative to this file
noise = ["in_phase_sine", "white"]
injections = ["sensor", "torque"]                   # runners only; clips are always kinematic
seeds = [1, 2, 3]
levels = 10
duration_s = 10
fps = 30
size = "640x480"
limit = "auto"                                      # or radians; clips: radians or absent
body = "clip"                                       # clips: render on "clip", "male" or "female"
view = "side"
```
"""

from __future__ import annotations

import itertools
import tomllib
from pathlib import Path
from typing import Any

from simulation.core.request import PrecomputeError, SetRequest

_LISTS = ("runners", "clips", "noise", "injections", "seeds")
_SCALARS = ("levels", "duration_s", "fps", "size", "limit", "body", "view", "pad_to_same_size",
            "style", "control")


class SweepError(PrecomputeError):
    """A sweep file that cannot be used; the message names the file and key."""


def parse_size(text: str) -> tuple[int, int]:
    """`640x480` -> (640, 480), both even and positive (yuv420p)."""
    try:
        width_s, height_s = str(text).lower().split("x")
        width, height = int(width_s), int(height_s)
    except ValueError:
        raise PrecomputeError(f"size: expected WIDTHxHEIGHT (640x480), got {text!r}") from None
    if width <= 0 or height <= 0 or width % 2 or height % 2:
        raise PrecomputeError(f"size: width and height must be positive and even, got {text!r}")
    return width, height


def _as_list(path: Path, table: dict[str, Any], key: str, default: list[Any]) -> list[Any]:
    value = table.get(key, default)
    if not isinstance(value, list):
        value = [value]
    if len(set(map(str, value))) != len(value):
        raise SweepError(f"{path}: {key} lists a value twice")
    return value


def load_sweep(path: Path) -> list[SetRequest]:
    """The requests of a sweep file, validated, in a stable order (source, noise, injection,
    seed); SweepError naming the file and key on bad input."""
    path = Path(path)
    try:
        table = tomllib.loads(path.read_text())
    except OSError as exc:
        raise SweepError(f"sweep: cannot read {path} ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"sweep: {path} is not valid TOML ({exc})") from None
    unknown = sorted(set(table) - set(_LISTS) - set(_SCALARS))
    if unknown:
        raise SweepError(f"{path}: unknown key(s) {', '.join(unknown)}; known: "
                         f"{', '.join(_LISTS + _SCALARS)}")
    runners = _as_list(path, table, "runners", [])
    clips = [(path.parent / str(c)).resolve() for c in _as_list(path, table, "clips", [])]
    if not runners and not clips:
        raise SweepError(f"{path}: give runners or clips (or both)")
    noises = _as_list(path, table, "noise", ["in_phase_sine"])
    injections = _as_list(path, table, "injections", ["sensor"])
    seeds = _as_list(path, table, "seeds", [1])
    width, height = parse_size(table.get("size", "640x480"))
    common: dict[str, Any] = {
        "levels": table.get("levels", 10),
        "duration_s": float(table.get("duration_s", 10.0)),
        "fps": table.get("fps", 30),
        "width": width,
        "height": height,
        "view": table.get("view"),
        "pad_to_same_size": table.get("pad_to_same_size", False),
        "style": table.get("style"),
        "control": table.get("control"),
    }
    limit = table.get("limit")
    requests: list[SetRequest] = []
    sources: list[dict[str, Any]] = [{"runner": r} for r in runners]
    sources += [{"mocap": c, "body": table.get("body")} for c in clips]
    for source, noise, seed in itertools.product(sources, noises, seeds):
        kinds = injections if "runner" in source else ["kinematic"]
        for injection in kinds:
            request = SetRequest(
                **source, noise=noise, injection=injection, seed=seed,
                limit=limit if "runner" in source or limit != "auto" else None, **common)
            try:
                requests.append(request.validated())
            except PrecomputeError as exc:
                raise SweepError(f"{path}: {exc}") from None
    return requests
