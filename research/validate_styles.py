"""Render styles, cameras and controls on a real clip (run by `make validate`): one frame of each
style and each camera at the same instant (docs/figures/styles.png, views.png, controls.png), and
a full default-size set (10 levels, 10 s, 640 x 480) for every style, camera and control, whose
trajectories must be the plain set's byte for byte; writes docs/stimuli-sets.md.

    python -m research.validate_styles                  # figures and every set (CPU-hours)
    python -m research.validate_styles --figures-only   # the figures (a minute)
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image, ImageDraw  # noqa: E402

from simulation.core.manifest import verify_set  # noqa: E402
from simulation.core.paths import REPO_DIR, mocap_dir  # noqa: E402
from simulation.core.request import SetRequest  # noqa: E402
from simulation.core.vocabulary import CONTROLS, STYLES, VIEWS  # noqa: E402
from simulation.pipeline.build import build_set  # noqa: E402
from simulation.pipeline.render import (  # noqa: E402
    MotionRenderer,
    build_scene,
    fixed_camera,
    load_render_settings,
)
from simulation.pipeline.sources import resolve_source  # noqa: E402
from simulation.pipeline.styles import control_frame  # noqa: E402

CLIP = "09_01"
INSTANT_S = 1.0
W, H = 640, 480


def _frame(source: Any, style: str, view: str, t_index: int, control: str | None = None
           ) -> np.ndarray:
    motion = source.nominal
    settings = load_render_settings(view=view, style=style)
    x = motion.root_pos_m[:, 0]
    model = build_scene(mujoco.MjSpec.from_string(source.body_xml), settings, width=W, height=H,
                        x_range_m=(float(x.min()), float(x.max())))
    fixed = fixed_camera(motion.root_pos_m, settings, width=W, height=H) if view == "fixed" \
        else None
    reverse = control == "reversed"
    with MotionRenderer(model, settings, width=W, height=H, fixed=fixed) as drawer:
        for k, frame in enumerate(drawer.frames(motion, 30.0, reverse=reverse)):
            if k == t_index:
                return control_frame(frame, control)
    raise ValueError(f"the clip has no frame {t_index}")


def _grid(frames: list[tuple[str, np.ndarray]], columns: int, path: Path) -> None:
    rows = (len(frames) + columns - 1) // columns
    sheet = Image.new("RGB", (columns * W // 2, rows * (H // 2 + 22)), "white")
    draw = ImageDraw.Draw(sheet)
    for k, (label, frame) in enumerate(frames):
        x, y = (k % columns) * W // 2, (k // columns) * (H // 2 + 22)
        sheet.paste(Image.fromarray(frame).resize((W // 2, H // 2)), (x, y + 22))
        draw.text((x + 6, y + 5), label, fill="black")
    sheet.save(path, optimize=True)


def figures(out: Path) -> list[Path]:
    source = resolve_source(SetRequest(mocap=mocap_dir() / f"{CLIP}.bvh",
                                       duration_s=2.0).validated())
    k = int(INSTANT_S * 30)
    paths = [out / "styles.png", out / "views.png", out / "controls.png"]
    _grid([(s, _frame(source, s, "three_quarter", k)) for s in STYLES], 2, paths[0])
    _grid([(v, _frame(source, "capsule", v, k)) for v in VIEWS], 2, paths[1])
    n = source.nominal.n_frames
    # The reversed clip's frame k is the plain clip's frame n - 1 - k: shown beside frame k,
    # the other two show frame k transformed.
    _grid([("plain", _frame(source, "capsule", "side", k)),
           (f"reversed (frame {k} of the reversed clip)",
            _frame(source, "capsule", "side", k, "reversed")),
           ("mirrored", _frame(source, "capsule", "side", k, "mirrored")),
           ("inverted", _frame(source, "capsule", "side", k, "inverted"))], 2, paths[2])
    assert n > k
    return paths


def all_sets(out: Path, workers: int | None, controls: bool = True) -> list[dict[str, Any]]:
    base = SetRequest(mocap=mocap_dir() / f"{CLIP}.bvh", seed=1, levels=10, duration_s=10.0)
    variants: list[tuple[str, dict[str, Any]]] = [("capsule, side (the default)", {})]
    variants += [(f"{s}, side", {"style": s}) for s in STYLES if s != "capsule"]
    variants += [(f"capsule, {v}", {"view": v}) for v in VIEWS if v != "side"]
    variants += [(f"capsule, side, {c}", {"control": c}) for c in CONTROLS if controls]
    rows = []
    reference: list[str] | None = None
    for label, change in variants:
        request = SetRequest(**{**base.__dict__, **change}).validated()
        folder = build_set(request, out, workers=workers)  # a complete set is reused
        manifest = verify_set(folder)
        hashes = [lv.trajectory_sha256 for lv in manifest.levels]
        reference = reference or hashes
        rows.append({
            "set": label, "set_id": manifest.set_id,
            "build_s": manifest.timings_s.get("total", 0.0),
            "rendering_s": manifest.timings_s.get("rendering_summed_over_workers", 0.0),
            "mb": sum(p.stat().st_size for p in folder.iterdir() if p.is_file()) / 1e6,
            "same_trajectories": hashes == reference,
        })
        print(f"{label}: {manifest.set_id} built in {rows[-1]['build_s']:.0f} s", flush=True)
    return rows


def write_doc(path: Path, rows: list[dict[str, Any]]) -> None:
    lines = [
        "# Stimulus sets of every style, camera and control",
        "",
        f"Written by `python -m research.validate_styles` (`make validate`): clip {CLIP}, "
        "10 levels of in-phase sine noise to the kinematic limit, 10 s at 30 fps, 640 x 480, "
        "seed 1, each built in full and verified against its manifest. The build and rendering "
        "times (rendering summed over the workers, encoding apart) are the sets' manifests', "
        "measured as each was built on a shared machine: they are not a comparison of the styles "
        "(bench/styles.py times them against each other in one run). The last column checks "
        "every level's `trajectory_sha256` against the default set's.",
        "",
        "| set | set id | build (s) | rendering (s) | size (MB) | same trajectories |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['set']} | `{r['set_id']}` | {r['build_s']:.0f} | "
                     f"{r['rendering_s']:.0f} | {r['mb']:.1f} | "
                     f"{'yes' if r['same_trajectories'] else 'NO'} |")
    path.write_text("\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--figures-only", action="store_true")
    parser.add_argument("--out", type=Path, default=REPO_DIR / "var" / "validate" / "styles")
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--skip-controls", action="store_true",
                        help="build the styles' and cameras' sets only")
    args = parser.parse_args(argv if argv is not None else sys.argv[1:] if __name__ == "__main__"
                             else [])
    for path in figures(REPO_DIR / "docs" / "figures"):
        print(f"wrote {path.relative_to(REPO_DIR)}")
    if args.figures_only:
        return 0
    rows = all_sets(args.out, args.workers, controls=not args.skip_controls)
    write_doc(REPO_DIR / "docs" / "stimuli-sets.md", rows)
    return 0 if all(r["same_trajectories"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
