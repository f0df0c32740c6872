"""The clips' mean gait cycle as a servo reference: `simulation/params/clip_cycle.toml`, written
by `research.clip_reference` from the CMU clips, read here without the clips themselves.

Phase 0 is right-foot touchdown; `value(joint, phase)` interpolates linearly and periodically
between the file's PHASE_POINTS samples (rad)."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from functools import lru_cache

from simulation.core.dofs import SIDES
from simulation.core.paths import PARAMS_DIR

REFERENCE_TOML = PARAMS_DIR / "clip_cycle.toml"
REFERENCE_JOINTS: tuple[str, ...] = tuple(
    f"{joint}_{s}_{axis}"
    for s in SIDES
    for joint, axis in (("hip", "y"), ("knee", "y"), ("shoulder", "x"), ("shoulder", "y"),
                        ("shoulder", "z"), ("elbow", "y"))
)  # fmt: skip


class ReferenceError(ValueError):
    """A missing or malformed reference file; the message names the file and the field."""


@dataclass(frozen=True)
class ReferenceCycle:
    curves_rad: dict[str, tuple[float, ...]]
    touchdown_phase: dict[str, float]
    toe_off_phase: dict[str, float]

    @property
    def points(self) -> int:
        return len(next(iter(self.curves_rad.values())))

    def value(self, joint: str, phase: float) -> float:
        """The joint's reference angle (rad) at gait phase `phase` (cycles; taken mod 1)."""
        curve = self.curves_rad[joint]
        n = len(curve)
        x = (phase % 1.0) * n
        k = int(x)
        f = x - k
        return curve[k % n] * (1.0 - f) + curve[(k + 1) % n] * f

    def mean(self, joint: str) -> float:
        curve = self.curves_rad[joint]
        return math.fsum(curve) / len(curve)


@lru_cache(maxsize=1)
def load_reference() -> ReferenceCycle:
    path = REFERENCE_TOML
    try:
        raw = tomllib.loads(path.read_text())
        joints = raw["joints"]
        curves = {j: tuple(float(v) for v in joints[j]["mean_rad"]) for j in REFERENCE_JOINTS}
        touchdown = {s: float(raw["phase"]["touchdown"][s]) for s in SIDES}
        toe_off = {s: float(raw["phase"]["toe_off"][s]) for s in SIDES}
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ReferenceError(f"{path}: {exc}") from None
    except (KeyError, TypeError, ValueError) as exc:
        raise ReferenceError(f"{path}: missing or malformed field {exc}") from None
    if len({len(c) for c in curves.values()}) != 1 or len(curves[REFERENCE_JOINTS[0]]) < 10:
        raise ReferenceError(f"{path}: every joint needs the same number (>= 10) of phase points")
    return ReferenceCycle(curves, touchdown, toe_off)
