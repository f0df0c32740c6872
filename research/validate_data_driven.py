"""Fit `data_driven` noise on a folder of clips and write what the fit supports into
`docs/data-driven.md` (run by `make validate`): the cycles, the components kept and the share of
the variance each carries with its 95% bootstrap interval, the DOFs' relative sizes beside the
scale table's, the clips' cross-correlations with their bootstrap intervals against the model's
resampled ones, and how the intervals narrow as clips are added (subsamples of the folder).

    python -m research.validate_data_driven [--clips FOLDER] [--out docs/data-driven.md]

Takes under a minute on one core.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from simulation.core.dofs import ARM_NOISE_DOFS
from simulation.core.paths import REPO_DIR, mocap_dir
from simulation.mocap.clips import load_clips
from simulation.mocap.variability import REFERENCE_DOF, clip_cycles, deviation_model
from simulation.noise.data_driven import (
    bootstrap_correlations,
    component_share_intervals,
    cycle_deviations,
    fit_deviation_model,
)
from simulation.noise.scaling import scale_table
from simulation.noise.signals import NoiseSpec, unit_signals

BOOT = 1000
SEED = 20261218


def _rng(k: int = 0) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(SEED, spawn_key=(k,))))


def _md(headers: list[str], rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def report(folder: Path) -> str:
    cycles, names = clip_cycles(folder)
    deviations = cycle_deviations(cycles)
    model = deviation_model(folder)
    low, high = component_share_intervals(deviations, model, _rng(1), n_boot=BOOT)
    comp_rows = [[str(i + 1), f"{model.explained[i]:.3f}", f"[{low[i]:.3f}, {high[i]:.3f}]",
                  f"{model.explained[:i + 1].sum():.3f}"] for i in range(model.n_components)]
    rest = model.explained_all[model.n_components:]
    # The DOFs' sizes: the data's (relative to the reference) beside the scale table's, on the
    # clips' own looped mean motion (the first clip's: the table is per clip).
    first = load_clips(folder)[0]
    table = scale_table(first.motion, ARM_NOISE_DOFS)
    relative = model.relative_p2p()
    size_rows = [[d, f"{relative[d]:.2f}", f"{table.scale[d]:.2f}"] for d in ARM_NOISE_DOFS]
    r, r_low, r_high = bootstrap_correlations(deviations, _rng(2), n_boot=BOOT)
    signals = unit_signals(NoiseSpec("data_driven", seed=1), duration_s=10.0, data_model=model)
    u = np.arange(0, 2000, 0.01)
    sampled = np.corrcoef(np.stack([signals[d](u) for d in ARM_NOISE_DOFS], axis=1), rowvar=False)
    pairs = [(i, j) for i in range(len(ARM_NOISE_DOFS)) for j in range(i + 1, len(ARM_NOISE_DOFS))]
    inside = sum(r_low[i, j] <= sampled[i, j] <= r_high[i, j] for i, j in pairs)
    corr_rows = [[f"{ARM_NOISE_DOFS[i]} / {ARM_NOISE_DOFS[j]}", f"{r[i, j]:+.2f}",
                  f"[{r_low[i, j]:+.2f}, {r_high[i, j]:+.2f}]", f"{sampled[i, j]:+.2f}"]
                 for i, j in pairs if abs(r[i, j]) >= 0.3]
    # How the first component's interval narrows with more clips: subsamples of the folder.
    growth_rows = []
    for n in range(5, len(cycles) + 1, 2):
        widths = []
        for k in range(20):
            pick = _rng(100 + 31 * n + k).choice(len(cycles), n, replace=False)
            sub = fit_deviation_model(cycles[pick], ARM_NOISE_DOFS, REFERENCE_DOF,
                                      variance_kept=1.0, calibrate=False)
            lo, hi = component_share_intervals(cycle_deviations(cycles[pick]), sub,
                                               _rng(500 + k), n_boot=200)
            widths.append(hi[0] - lo[0])
        growth_rows.append([str(n), f"{np.mean(widths):.3f}"])
    unit_deg = np.degrees(model.unit_p2p)
    lines = [
        "# Data-driven noise: the fit on the clips",
        "",
        f"Written by `python -m research.validate_data_driven` (`make validate`) from "
        f"`{folder.name}`: {len(cycles)} whole gait cycles from {len(set(names))} clips "
        f"({', '.join(sorted(set(names)))}), each resampled at 100 phases from right "
        f"touchdown; the model is in docs/noise.md. Bootstrap intervals: {BOOT} resamples of "
        "the cycles with replacement, percentile 95%, seeded.",
        "",
        "## Components",
        "",
        f"{model.n_components} components carry {model.explained.sum():.3f} of the variance "
        f"(the rule keeps the fewest holding 0.95, at most cycles - 1 = {len(cycles) - 1}); the "
        f"ones left out carry {', '.join(f'{v:.3f}' for v in rest) or 'nothing'}.",
        "",
        _md(["component", "share of variance", "95% bootstrap interval", "cumulative"],
            comp_rows),
        "",
        "Resampling cycles with replacement duplicates some, which concentrates variance in the "
        "leading components: the percentile intervals of the leading shares lean upwards (the "
        "first share's estimate can fall below its interval) and measure spread, not bias. "
        f"With {len(cycles)} cycles the spectrum is flat: no component stands clear of the next "
        "by more than its interval, so the data support the joint covariance of the deviations "
        "(what the noise samples) but not a reading of any single component as a movement "
        "pattern. The interval of the first component's share narrows as cycles are added "
        "(mean width over 20 random subsets of the folder's cycles, 200 resamples each):",
        "",
        _md(["cycles", "mean width of component 1's interval"], growth_rows),
        "",
        "Any BVH folder can be the source (`simulation.mocap.variability.deviation_model`); a "
        "set records the folder's sha256 and the fit (manifest `noise.parameters.data_model`).",
        "",
        "## Sizes",
        "",
        f"Amplitude A means the reference DOF's ({REFERENCE_DOF}) mean per-cycle peak-to-peak "
        f"deviation; in the data it is {model.unit_p2p:.4f} rad ({unit_deg:.1f} deg). Every "
        "other DOF keeps the data's size relative to it (its scale is 1), which differs from the "
        f"scale table (the DOF's own range relative to the reference's, clip {first.name}):",
        "",
        _md(["DOF", "data-driven (relative p2p)", "scale table"], size_rows),
        "",
        "## Cross-correlations",
        "",
        f"Of the {len(pairs)} pairs of DOFs, {inside} have the model's resampled correlation "
        "(2000 cycles, seed 1) inside the clips' 95% bootstrap interval. The pairs with "
        "|r| >= 0.3 in the clips:",
        "",
        _md(["DOFs", "clips r", "95% bootstrap interval", "resampled r"], corr_rows),
        "",
        "The bound of the unit signal per DOF (|signal| never exceeds it, in units of A): "
        + ", ".join(f"{d} {v:.1f}" for d, v in model.bound().items()) + ".",
    ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--clips", type=Path, default=mocap_dir())
    parser.add_argument("--out", type=Path, default=REPO_DIR / "docs" / "data-driven.md")
    args = parser.parse_args(argv if argv is not None else sys.argv[1:] if __name__ == "__main__"
                             else [])
    args.out.write_text(report(args.clips))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
