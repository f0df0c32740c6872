"""The clips' cycle-to-cycle arm variability, the data of `data_driven` noise: every whole gait
cycle of every clip of a BVH folder (the shared CMU subject 09 by default; any folder can be the
source), resampled at PHASE_POINTS phases from right touchdown, and the model fitted on them
(`simulation.noise.data_driven`). The fit is cached per folder and its files' contents."""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path

import numpy as np

from simulation.core.dofs import ARM_NOISE_DOFS
from simulation.mocap.clips import ClipError, load_clips
from simulation.mocap.cycles import CycleError, cycle_windows
from simulation.noise.data_driven import DataModelError, DeviationModel, fit_deviation_model

REFERENCE_DOF = "shoulder_l_y"


def clip_cycles(folder: Path, dofs: tuple[str, ...] = ARM_NOISE_DOFS
                ) -> tuple[np.ndarray, list[str]]:
    """(C, P, J) every whole cycle of every clip in `folder` and the clip each came from."""
    cycles, names = [], []
    for clip in load_clips(folder):
        angles = np.stack([clip.motion.dof(d) for d in dofs], axis=1)
        try:
            windows = cycle_windows(angles, clip.motion.cycle_u)
        except CycleError:
            continue
        cycles.extend(windows)
        names.extend([clip.name] * len(windows))
    if len(cycles) < 3:
        raise DataModelError(f"{folder}: {len(cycles)} whole gait cycles in its clips; the model "
                             "needs 3 or more")
    return np.array(cycles), names


def folder_digest(folder: Path) -> str:
    """sha256 of the folder's clips (names and bytes): what a data-driven set learned from."""
    return _folder_digest(Path(folder))


def _folder_digest(folder: Path) -> str:
    digest = hashlib.sha256()
    for path in sorted(folder.glob("*.bvh")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


@lru_cache(maxsize=4)
def _model(folder: str, digest: str) -> DeviationModel:
    cycles, _names = clip_cycles(Path(folder))
    return fit_deviation_model(cycles, ARM_NOISE_DOFS, REFERENCE_DOF, source=digest)


def deviation_model(folder: Path) -> DeviationModel:
    """The data-driven model of the clips in `folder` (DataModelError or ClipError when the
    folder cannot supply one)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ClipError(f"{folder}: not a folder")
    return _model(str(folder.resolve()), _folder_digest(folder))
