"""A set's figures: the noise DOFs over time for three levels, and the per-level checks in
detail."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from simulation.core.manifest import FileEntry, sha256_file
from simulation.core.motion import Motion
from simulation.noise.injection import NoiseSetup
from simulation.pipeline.levels import LevelResult
from simulation.pipeline.render import PENETRATION_TOLERANCE_M


def checks_detail(work: Path, results: list[LevelResult], checks: list[dict[str, float]]
                   ) -> FileEntry:
    """figures/checks.json: per level, what the manifest's checks summarise, plus the deepest
    penetration (cm) of every pair of bodies (or body and floor) beyond the tolerance."""
    detail = {
        "penetration_tolerance_cm": 100 * PENETRATION_TOLERANCE_M,
        "levels": [
            {"level": r.level, **checks[i], "foot_skate_cm": r.foot_skate_cm,
             "fell": r.fell, "penetration": r.penetration,
             "penetration_depth_cm": {k: round(100 * v, 2)
                                      for k, v in r.penetration_depth_m.items()}}
            for i, r in enumerate(results)
        ],
    }
    path = work / "figures" / "checks.json"
    path.write_text(json.dumps(detail, indent=2, sort_keys=True) + "\n")
    return FileEntry(path="figures/checks.json", sha256=sha256_file(path))


def arm_dofs_figure(work: Path, motions: list[Motion], noise: NoiseSetup, table: Any,
             amplitudes: list[float]) -> list[FileEntry]:
    """figures/arm_dofs.png: every noise DOF over time for level 0, the middle and the top level,
    so a researcher sees what the noise does to the movement."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = work / "figures"
    folder.mkdir()
    dofs = tuple(noise.spec.dofs)
    picks = sorted({0, len(motions) // 2, len(motions) - 1})
    cols = 4
    rows = math.ceil(len(dofs) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.4 * rows), sharex=True,
                             squeeze=False)
    for ax, dof in zip(axes.flat, dofs, strict=False):
        for k in picks:
            m = motions[k]
            ax.plot(m.times_s, m.dof(dof), lw=0.9,
                    label=f"level {k} ({amplitudes[k]:.3f} rad p2p)")
        ax.set_title(f"{dof} (scale {table.scale[dof]:.2f})", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes.flat[len(dofs):]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=6)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)", fontsize=7)
    for ax in axes[:, 0]:
        ax.set_ylabel("angle (rad)", fontsize=7)
    fig.tight_layout()
    path = folder / "arm_dofs.png"
    fig.savefig(path, dpi=90, metadata={"Software": None})
    plt.close(fig)
    return [FileEntry(path="figures/arm_dofs.png", sha256=sha256_file(path))]
