"""Where the package's data live, and the one setting for the motion-capture folder.

The tuned parameters, the measured limits and the render settings are files beside the code;
the CMU clips are not part of the repository: they are read from `STRIDELAB_MOCAP_DIR`, by default
`../shared/mocap/cmu-09` next to the checkout."""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parents[1]
"""The `simulation` package folder: its code hash covers everything under it but `results/`."""
REPO_DIR = PACKAGE_DIR.parent
PARAMS_DIR = PACKAGE_DIR / "params"
RESULTS_DIR = PACKAGE_DIR / "results"
LIMITS_TOML = RESULTS_DIR / "limits.toml"
RENDER_TOML = PACKAGE_DIR / "render.toml"
DEFAULT_MOCAP_DIR = REPO_DIR.parent / "shared" / "mocap" / "cmu-09"
MOCAP_DIR_ENV = "STRIDELAB_MOCAP_DIR"


def mocap_dir() -> Path:
    """The folder of motion-capture clips: `$STRIDELAB_MOCAP_DIR`, else `../shared/mocap/cmu-09`."""
    value = os.environ.get(MOCAP_DIR_ENV, "").strip()
    return Path(value).expanduser() if value else DEFAULT_MOCAP_DIR


def params_path(runner: str) -> Path:
    """The tuned parameters file of a runner (`simulation/params/<runner>.toml`)."""
    return PARAMS_DIR / f"{runner}.toml"
