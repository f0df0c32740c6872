"""The code version that goes into every set id: a sha256 over the simulation package's sources,
model parameters and render settings, plus the versions of the libraries that shape the output."""

from __future__ import annotations

import hashlib
import platform
from importlib import metadata
from pathlib import Path

from simulation.core.paths import PACKAGE_DIR

# Inputs of the motion and the pictures: the code, tuned parameters and any TOML the package reads.
# results/ is left out: its measured limits enter a set id through the set's own maximum.
_PATTERNS = ("**/*.py", "params/**/*", "*.toml")
_LIBRARIES = ("stridelab", "mujoco", "numpy", "scipy", "av", "pillow", "matplotlib")


def code_files(root: Path = PACKAGE_DIR) -> list[Path]:
    """The files the code hash covers, sorted by their path relative to `root`."""
    found: set[Path] = set()
    for pattern in _PATTERNS:
        for path in root.glob(pattern):
            if path.is_file() and "__pycache__" not in path.parts:
                found.add(path)
    return sorted(found, key=lambda p: p.relative_to(root).as_posix())


def code_sha256(root: Path = PACKAGE_DIR) -> str:
    """sha256 over (relative path, content) of every code file, so a rename changes it too."""
    digest = hashlib.sha256()
    for path in code_files(root):
        rel = path.relative_to(root).as_posix().encode()
        data = path.read_bytes()
        digest.update(len(rel).to_bytes(8, "big") + rel)
        digest.update(len(data).to_bytes(8, "big") + data)
    return digest.hexdigest()


def library_versions() -> dict[str, str]:
    """Versions of Python and the libraries whose behaviour reaches the stimuli (for the manifest
    and the set id); FFmpeg's libavcodec is reported through PyAV."""
    versions = {"python": platform.python_version()}
    for name in _LIBRARIES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "absent"
    try:
        import av

        versions["libavcodec"] = ".".join(str(v) for v in av.library_versions["libavcodec"])
    except (ImportError, KeyError, AttributeError):
        versions["libavcodec"] = "unknown"
    return versions
