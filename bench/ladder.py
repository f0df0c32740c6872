"""What a dense ladder costs (docs/tasks.md): a 41-level 10-s set built from scratch, and what an
`adjust` switch looks like on it.

Builds the set with `stridelab precompute` (a fresh output folder, nothing reused) and prints:
(a) the build's wall time, per level and per stage (the manifest's timings);
(b) the disk the set takes, per level (video, poster, trajectory) and in all;
(c) what one ladder trial downloads: every level's video (the `adjust` page preloads them all,
    the levels nearest the start first) and the start level's poster;
(d) on a simulated runner's set, the jump a level switch makes on screen under the two rules:
    the same frame index, and the same gait phase (`app.participation.switching`), as the
    RMS joint-angle change over every DOF (deg), the gait phase change (cycles) and the pelvis
    jump against the camera target (cm), over switches between adjacent levels and between
    level 0 and the top level at seeded random times.

    MUJOCO_GL=egl .venv/bin/python bench/ladder.py                       # male runner, 41 levels
    MUJOCO_GL=egl .venv/bin/python bench/ladder.py --levels 5 --duration 2   # quick
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("MUJOCO_GL", "egl")

SWITCHES_PER_PAIR = 200


def build(out: Path, args: argparse.Namespace) -> tuple[Path, float]:
    source = (["--runner", args.runner, "--injection", "sensor"] if args.mocap is None
              else ["--mocap", args.mocap])
    cmd = [sys.executable, "-m", "app", "precompute", *source, "--noise", args.noise,
           "--levels", str(args.levels), "--duration", str(args.duration),
           "--workers", str(args.workers), "--quiet", "--out", str(out)]
    started = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=REPO)
    wall = time.perf_counter() - started
    folders = [p for p in out.iterdir() if (p / "manifest.json").exists()]
    if len(folders) != 1:
        raise SystemExit(f"expected one set under {out}, found {len(folders)}")
    return folders[0], wall


def _mb(n: float) -> str:
    return f"{n / 1e6:.2f} MB"


def jumps(folder: Path, manifest: dict, rng: np.random.Generator) -> dict[str, dict[str, float]]:
    """Median and 95th percentile of each jump measure under both rules."""
    from app.participation.switching import cycle_times_s, mapped_time_s
    from simulation.core.motion import Motion
    from simulation.pipeline.render import follow_lookat_m

    fps = float(manifest["video"]["fps"])
    motions = [Motion.load_npz(folder / lv["trajectory"]) for lv in manifest["levels"]]
    knots = [cycle_times_s(m.times_s, m.cycle_u) for m in motions]
    screen = [m.root_pos_m[:, :2] - follow_lookat_m(m.root_pos_m, fps, 1.0) for m in motions]
    n = len(motions)
    pairs = [(k, k + 1) for k in range(n - 1)] + [(0, n - 1)]
    out: dict[str, dict[str, list[float]]] = {
        rule: {"pose_deg": [], "phase_cycles": [], "pelvis_cm": []}
        for rule in ("same frame", "same phase")}
    for a, b in pairs:
        ma, mb = motions[a], motions[b]
        frames = min(ma.n_frames, mb.n_frames)
        for i in rng.integers(0, frames, SWITCHES_PER_PAIR):
            t = i / fps
            for rule, j in (("same frame", int(i)),
                            ("same phase", int(round(mapped_time_s(t, knots[a], knots[b]) * fps)))):
                j = min(max(j, 0), mb.n_frames - 1)
                pose = np.degrees(np.sqrt(np.mean((ma.angles_rad[i] - mb.angles_rad[j]) ** 2)))
                out[rule]["pose_deg"].append(float(pose))
                out[rule]["phase_cycles"].append(abs(float(ma.cycle_u[i] - mb.cycle_u[j])))
                out[rule]["pelvis_cm"].append(
                    100 * float(np.linalg.norm(screen[a][i] - screen[b][j])))
    return {rule: {f"{k} median": float(np.median(v)) for k, v in d.items()}
            | {f"{k} p95": float(np.percentile(v, 95)) for k, v in d.items()}
            for rule, d in out.items()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runner", default="male")
    parser.add_argument("--mocap", default=None, help="a clip instead of a runner")
    parser.add_argument("--noise", default="in_phase_sine")
    parser.add_argument("--levels", type=int, default=41)
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0, help="the switch times' seed")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="stridelab-ladder-") as tmp:
        folder, wall = build(Path(tmp), args)
        manifest = json.loads((folder / "manifest.json").read_text())
        levels = manifest["levels"]
        n = len(levels)
        print(f"set {manifest['set_id']}: {n} levels of {args.duration:g} s, "
              f"{'clip ' + args.mocap if args.mocap else 'runner ' + args.runner}, "
              f"{args.noise}, {args.workers} worker(s), {os.cpu_count()} cores")
        print(f"(a) build wall time {wall:.1f} s = {wall / n:.2f} s per level")
        for stage, seconds in sorted(manifest.get("timings_s", {}).items()):
            print(f"    {stage}: {seconds:.1f} s")
        sizes = {kind: [(folder / lv[kind]).stat().st_size for lv in levels]
                 for kind in ("video", "poster", "trajectory")}
        total = sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())
        print(f"(b) disk {_mb(total)} in all; per level: video {_mb(np.mean(sizes['video']))} "
              f"(max {_mb(max(sizes['video']))}), poster {_mb(np.mean(sizes['poster']))}, "
              f"trajectory {_mb(np.mean(sizes['trajectory']))}")
        download = sum(sizes["video"]) + sizes["poster"][0]
        print(f"(c) one ladder trial downloads {_mb(download)} ({n} videos and a poster); "
              f"at 10 Mbit/s the start level plays after "
              f"{8 * sizes['video'][0] / 10e6:.1f} s and every level is in after "
              f"{8 * download / 10e6:.0f} s")
        if manifest["source"]["kind"] == "simulation":
            figures = jumps(folder, manifest, np.random.default_rng(args.seed))
            print(f"(d) switch jumps over {SWITCHES_PER_PAIR} random times per pair "
                  f"({n - 1} adjacent pairs and 0 -> {n - 1}):")
            for rule, values in figures.items():
                print(f"    {rule}: " + ", ".join(f"{k} {v:.2f}" for k, v in values.items()))
        else:
            print("(d) a clip set: every level has the clip's frames and gait phase, so a switch "
                  "keeps the frame index (tests/browser/test_adjust_detect.py)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
