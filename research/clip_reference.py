"""The CMU clips' mean gait cycle, written to `simulation/params/clip_cycle.toml`: the servo
reference of the runners' arms and swing legs (`simulation.runner.reference`) and the target
their validation measures against (`research.likeness`).

Each clip's cycle comes from `simulation.mocap.cycles` (phase 0 at right-foot touchdown by the
kinematic contact rule); the file holds, per joint, the mean over the clips of their cycles at
PHASE_POINTS phases, the SD across clips, and each foot's mean touchdown and toe-off phases.

    python -m research.clip_reference [--check]   # --check: compare with the committed file
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import tomli_w

from research.errors import ResearchError
from simulation.core.dofs import DOF_NAMES, SIDES
from simulation.core.paths import mocap_dir
from simulation.mocap.clips import Clip, load_clips
from simulation.mocap.contacts import foot_contacts, runs
from simulation.mocap.cycles import PHASE_POINTS, cycle_curves
from simulation.runner.reference import REFERENCE_JOINTS, REFERENCE_TOML


@dataclass(frozen=True)
class ClipCycles:
    """The clips' cycles: per clip (rows) a (PHASE_POINTS, J) mean cycle and (J,) range."""
    names: tuple[str, ...]
    sha256: tuple[str, ...]
    mean_rad: np.ndarray  # (clips, n, J)
    range_rad: np.ndarray  # (clips, J)
    touchdown_phase: dict[str, float]
    toe_off_phase: dict[str, float]

    @property
    def band_mean_rad(self) -> np.ndarray:
        return self.mean_rad.mean(axis=0)

    @property
    def band_sd_rad(self) -> np.ndarray:
        return self.mean_rad.std(axis=0, ddof=1)


def _circular_mean(phases: Sequence[float]) -> float:
    angles = 2 * np.pi * np.asarray(phases)
    return float((np.angle(np.mean(np.exp(1j * angles))) / (2 * np.pi)) % 1.0)


def clip_cycles(clips: Sequence[Clip], joints: Sequence[str] = REFERENCE_JOINTS) -> ClipCycles:
    idx = [DOF_NAMES.index(j) for j in joints]
    means, ranges = [], []
    events: dict[str, dict[str, list[float]]] = {"td": {s: [] for s in SIDES},
                                                  "to": {s: [] for s in SIDES}}  # fmt: skip
    for clip in clips:
        u = clip.motion.cycle_u
        curves = cycle_curves(clip.motion.angles_rad[:, idx], u, tuple(joints))
        means.append(curves.mean_rad)
        ranges.append(curves.range_rad)
        rate = 1.0 / float(np.mean(np.diff(clip.motion.times_s)))
        contacts = foot_contacts(clip.points_fk(), rate)
        for s in SIDES:
            n = contacts[s].shape[0]
            for a, b in runs(contacts[s]):
                if a > 0:
                    events["td"][s].append(float(u[a] % 1.0))
                if b < n:
                    events["to"][s].append(float(u[b - 1] % 1.0))
    return ClipCycles(
        names=tuple(c.name for c in clips),
        sha256=tuple(c.sha256 for c in clips),
        mean_rad=np.array(means),
        range_rad=np.array(ranges),
        touchdown_phase={s: _circular_mean(v) for s, v in events["td"].items()},
        toe_off_phase={s: _circular_mean(v) for s, v in events["to"].items()},
    )


def reference_document(cycles: ClipCycles) -> dict:
    mean, sd = cycles.band_mean_rad, cycles.band_sd_rad
    return {
        "meta": {
            "source": "CMU motion capture subject 09 running clips (mocap.cs.cmu.edu)",
            "clips": list(cycles.names),
            "clip_sha256": list(cycles.sha256),
            "phase_points": PHASE_POINTS,
            "phase_zero": "right-foot touchdown (simulation.mocap.cycles, kinematic rule)",
            "units": "rad; mean and SD across the clips of each clip's mean cycle",
        },
        "phase": {
            "touchdown": {s: round(v, 6) for s, v in cycles.touchdown_phase.items()},
            "toe_off": {s: round(v, 6) for s, v in cycles.toe_off_phase.items()},
        },
        "joints": {
            j: {"mean_rad": [round(float(x), 6) for x in mean[:, k]],
                "sd_rad": [round(float(x), 6) for x in sd[:, k]],
                "range_rad": round(float(cycles.range_rad[:, k].mean()), 6)}
            for k, j in enumerate(REFERENCE_JOINTS)
        },
    }  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m research.clip_reference",
                                     description=__doc__.splitlines()[0])  # fmt: skip
    parser.add_argument("--check", action="store_true",
                        help="exit 1 when the committed file differs from the clips")  # fmt: skip
    args = parser.parse_args(argv)
    folder = mocap_dir()
    try:
        clips = load_clips(folder)
    except ValueError as exc:
        raise ResearchError(f"clips: {exc}") from None
    text = tomli_w.dumps(reference_document(clip_cycles(clips)))
    if args.check:
        same = REFERENCE_TOML.is_file() and REFERENCE_TOML.read_text() == text
        print(f"{REFERENCE_TOML}: {'up to date' if same else 'differs from the clips'}")
        return 0 if same else 1
    REFERENCE_TOML.write_text(text)
    print(f"wrote {REFERENCE_TOML} from {len(clips)} clips in {folder}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
