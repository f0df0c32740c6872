"""A precompute request: everything that determines one stimulus set, validated with an error that
names the parameter. The CLI, the dashboard's form, study files and sweeps all come through here;
it lives in the core, beside the manifest, because the web tier validates requests without MuJoCo
before it queues them for `simulation.pipeline`."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from simulation.core.vocabulary import (
    BODIES,
    CLIP_LIMIT_RULES,
    CONTROLS,
    INJECTIONS,
    NOISE_TYPES,
    RUNNER_LIMIT_RULES,
    RUNNERS,
    STYLES,
    VIDEO_FPS,
    VIEWS,
)

STAGES = ("limit search", "motion", "rendering", "encoding")


Progress = Callable[[str, float, float], None]
"""progress(stage, done, total): called from the parent process as work advances."""


class PrecomputeError(ValueError):
    """A request the precompute cannot carry out; the message names the parameter."""


@dataclass(frozen=True)
class SetRequest:
    """Everything that determines one stimulus set (workers, Dask and quiet are not in here)."""
    mocap: Path | None = None
    runner: str | None = None
    body: str | None = None
    noise: str = "in_phase_sine"
    injection: str | None = None
    seed: int = 1
    levels: int = 10
    duration_s: float = 10.0
    fps: int = VIDEO_FPS
    width: int = 640
    height: int = 480
    limit: str | float | None = None
    view: str | None = None
    title: str = ""
    catch: bool = False  # add the catch clip (`simulation.pipeline.catch`) beside the levels
    # Pad every video and poster to one size, so download sizes do not rank the levels.
    pad_to_same_size: bool = False
    style: str | None = None  # how the body is drawn (vocabulary.STYLES; default render.toml's)
    control: str | None = None  # a biological-motion control (vocabulary.CONTROLS) or none

    def validated(self) -> SetRequest:
        """The request with defaults filled in, or PrecomputeError naming the bad parameter."""
        if (self.mocap is None) == (self.runner is None):
            raise PrecomputeError(
                "give exactly one source: --mocap CLIP.bvh or --runner male|female")
        if self.runner is not None and self.runner not in RUNNERS:
            raise PrecomputeError(
                f"runner: unknown runner {self.runner!r}; known: {', '.join(RUNNERS)}")
        if self.body is not None and self.body not in BODIES:
            raise PrecomputeError(f"body: must be male, female or clip, got {self.body!r}")
        if self.runner is not None and self.body not in (None, self.runner):
            raise PrecomputeError("body: a simulated runner is rendered on its own body")
        if self.mocap is not None and not Path(self.mocap).is_file():
            raise PrecomputeError(f"mocap: no such clip file {str(self.mocap)!r}")
        if self.noise not in NOISE_TYPES:
            raise PrecomputeError(
                f"noise: unknown noise type {self.noise!r}; known: {', '.join(NOISE_TYPES)}")
        injection = self.injection or ("kinematic" if self.mocap is not None else "sensor")
        if injection not in INJECTIONS:
            raise PrecomputeError(
                f"injection: must be one of {', '.join(INJECTIONS)}, got {injection!r}")
        if self.mocap is not None and injection != "kinematic":
            raise PrecomputeError("injection: a clip has no servos; only kinematic applies")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise PrecomputeError(f"seed: must be an integer >= 0, got {self.seed!r}")
        if isinstance(self.levels, bool) or not isinstance(self.levels, int) or self.levels < 2:
            raise PrecomputeError(f"levels: need at least 2, got {self.levels!r}")
        if not isinstance(self.fps, int) or isinstance(self.fps, bool) or self.fps <= 0:
            raise PrecomputeError(f"fps: must be a positive integer, got {self.fps!r}")
        if not (isinstance(self.duration_s, int | float) and not isinstance(self.duration_s, bool)
                and math.isfinite(self.duration_s) and self.duration_s > 0):
            raise PrecomputeError(f"duration: must be > 0 s, got {self.duration_s!r}")
        if round(self.duration_s * self.fps) < 2:
            raise PrecomputeError("duration: must hold at least 2 frames at this fps")
        for name in ("width", "height"):
            value = getattr(self, name)
            if not isinstance(value, int) or value <= 0 or value % 2:
                raise PrecomputeError(
                    f"size: {name} must be a positive even number (yuv420p), got {value!r}")
        limit = self.limit
        if limit is None:
            limit = "auto" if self.runner is not None else "kinematic"
        if limit == "auto":
            if self.runner is None:
                raise PrecomputeError(
                    "limit: 'auto' is for simulated runners; a clip takes kinematic, "
                    "paper-ratio or RAD")
        elif limit in CLIP_LIMIT_RULES:
            if self.runner is not None and limit not in RUNNER_LIMIT_RULES:
                raise PrecomputeError(
                    f"limit: {limit!r} is for clips; a simulated runner takes auto, "
                    "paper-ratio or RAD")
        else:
            try:
                limit = float(limit)
            except (TypeError, ValueError):
                raise PrecomputeError(
                    "limit: expected auto or paper-ratio (runners), kinematic or paper-ratio "
                    f"(clips), or radians, got {limit!r}") from None
            if not (math.isfinite(limit) and limit > 0):
                raise PrecomputeError(f"limit: must be > 0 rad peak-to-peak, got {limit!r}")

        if not isinstance(self.catch, bool):
            raise PrecomputeError(f"catch: must be true or false, got {self.catch!r}")
        if not isinstance(self.pad_to_same_size, bool):
            raise PrecomputeError(
                f"pad_to_same_size: must be true or false, got {self.pad_to_same_size!r}")
        if self.view is not None and self.view not in VIEWS:
            raise PrecomputeError(f"view: must be one of {', '.join(VIEWS)}, got {self.view!r}")
        if self.style is not None and self.style not in STYLES:
            raise PrecomputeError(
                f"style: must be one of {', '.join(STYLES)}, got {self.style!r}")
        if self.control is not None and self.control not in CONTROLS:
            raise PrecomputeError(
                f"control: must be one of {', '.join(CONTROLS)}, got {self.control!r}")
        return replace(self, injection=injection, limit=limit,
                       mocap=None if self.mocap is None else Path(self.mocap),
                       body=self.body or ("clip" if self.mocap is not None else self.runner))

    @property
    def n_frames(self) -> int:
        return int(round(self.duration_s * self.fps))
