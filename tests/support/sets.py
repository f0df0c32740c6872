"""Small but real stimulus sets for the app's tests: a few frames per level encoded with PyAV,
a poster, a trajectory file and a manifest that `verify_set` accepts."""

from __future__ import annotations

import io
from pathlib import Path

import av
import numpy as np
from PIL import Image

from simulation.core.manifest import (
    Level,
    LevelChecks,
    LoopInfo,
    Manifest,
    MaximumInfo,
    MocapSource,
    NoiseInfo,
    ScalingInfo,
    VideoInfo,
    set_id_of,
    sha256_file,
    write_manifest,
)

REFERENCE_NOMINAL_RAD = 1.5


def encode_frames(path: Path, frames: np.ndarray, fps: int = 30) -> None:
    """H.264 (yuv420p, faststart) from an array (T, H, W, 3) of uint8."""
    with av.open(str(path), "w", options={"movflags": "+faststart"}) as container:
        stream = container.add_stream("libx264", rate=fps)
        stream.width = frames.shape[2]
        stream.height = frames.shape[1]
        stream.pix_fmt = "yuv420p"
        stream.options = {"crf": "28", "preset": "ultrafast", "g": "30"}
        for frame in frames:
            for packet in stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def build_set(
    root: Path,
    *,
    n_levels: int = 3,
    n_frames: int = 15,
    width: int = 64,
    height: int = 48,
    seed: int = 1,
    maximum_rad: float = 0.65,
    tag: str = "test",
) -> Path:
    """Write a complete set folder under `root` and return it. Each level's frames differ (a bar
    whose position depends on the level), so files and hashes differ per level."""
    fps = 30
    inputs = {
        "tag": tag,
        "n_levels": n_levels,
        "n_frames": n_frames,
        "w": width,
        "h": height,
        "seed": seed,
        "max": maximum_rad,
    }
    set_id = set_id_of(inputs)
    folder = root / set_id
    folder.mkdir(parents=True, exist_ok=True)
    levels = []
    for k in range(n_levels):
        frames = np.full((n_frames, height, width, 3), 40, dtype=np.uint8)
        for t in range(n_frames):
            x = (t * 3 + k * 7) % (width - 4)
            frames[t, :, x : x + 4, :] = (200, 80 + 40 * k % 170, 60)
        video = folder / f"level-{k:02d}.mp4"
        encode_frames(video, frames, fps)
        poster = folder / f"level-{k:02d}.jpg"
        buf = io.BytesIO()
        Image.fromarray(frames[0]).save(buf, format="JPEG")
        poster.write_bytes(buf.getvalue())
        traj = folder / f"level-{k:02d}.npz"
        # A clip set's levels share the clip's frames and gait phase (one cycle per 0.7 s).
        times_s = np.arange(n_frames) / fps
        np.savez_compressed(traj, angles_rad=np.zeros((n_frames, 2)) + k, times_s=times_s,
                            cycle_u=times_s / 0.7)
        amp = maximum_rad * k / (n_levels - 1)
        levels.append(
            Level(
                level=k,
                amplitude_rad_p2p=amp,
                amplitude_pct_p2p=100 * amp / REFERENCE_NOMINAL_RAD,
                fraction_of_maximum=k / (n_levels - 1),
                fell=False,
                checks=LevelChecks(
                    rms_arm_deviation_rad=0.1 * k,
                    speed_m_s=3.4,
                    foot_skate_cm=0.5,
                    penetration=False,
                ),
                video=video.name,
                video_sha256=sha256_file(video),
                poster=poster.name,
                poster_sha256=sha256_file(poster),
                trajectory=traj.name,
                trajectory_sha256=sha256_file(traj),
            )
        )
    manifest = Manifest(
        set_id=set_id,
        title=f"test set {tag}",
        source=MocapSource(
            kind="mocap",
            clip="09_01",
            clip_sha256="0" * 64,
            body="clip",
            loop=LoopInfo(cycle_s=0.7),
        ),
        noise=NoiseInfo(
            type="in_phase_sine",
            injection="kinematic",
            dofs=["shoulder_l_y", "shoulder_r_y"],
            seed=seed,
        ),
        scaling=ScalingInfo(
            reference_dof="shoulder_y",
            nominal_p2p_rad={"shoulder_y": REFERENCE_NOMINAL_RAD},
            scale={"shoulder_y": 1.0},
        ),
        maximum=MaximumInfo(
            rad_p2p=maximum_rad, pct_p2p=100 * maximum_rad / REFERENCE_NOMINAL_RAD, how="given"
        ),
        levels=levels,
        video=VideoInfo(fps=fps, duration_s=n_frames / fps, width=width, height=height),
        versions={"stridelab": "test"},
        code_sha256="0" * 64,
    )
    write_manifest(folder, manifest)
    return folder
