"""Frames -> H.264 MP4 through PyAV (libx264), and the poster image.

The settings come from render.toml's [encode] section: High profile, yuv420p (what every browser
decodes), a constant CRF, a keyframe every `keyframe_interval` frames so seeking lands close to
where the participant asked, and `+faststart` so a browser can start playing before the whole file
has arrived. Never compare the bytes of two encodes: x264 output depends on threading.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import numpy as np
from PIL import Image


class EncodeError(ValueError):
    """Bad encoder settings or frames; the message names the parameter."""


class VideoWriter:
    """Streams RGB frames into an MP4 file; use as a context manager."""

    def __init__(self, path: Path, *, fps: int, width: int, height: int,
                 settings: dict[str, Any], threads: int = 0) -> None:

        if width % 2 or height % 2:
            raise EncodeError(f"width and height must be even for yuv420p, got {width}x{height}")
        if fps <= 0:
            raise EncodeError(f"fps must be positive, got {fps}")
        self.path = path
        self.width = int(width)
        self.height = int(height)
        self.frames_written = 0
        self._container = av.open(str(path), mode="w", format="mp4",
                                  options={"movflags": "+faststart"})
        keyint = int(settings["keyframe_interval"])
        stream = self._container.add_stream(
            str(settings["codec"]), rate=Fraction(int(fps), 1),
            options={
                "crf": str(int(settings["crf"])),
                "preset": str(settings["preset"]),
                "profile": str(settings["profile"]),
                # Fixed GOP: a keyframe exactly every `keyint` frames, none inserted at cuts.
                # No macroblock tree: with it this libx264 gives different bytes for the same
                # frames from run to run at sizes that are not multiples of 64 (measured), and a
                # set rebuilt from the same inputs must be the same files.
                "x264-params": f"keyint={keyint}:min-keyint={keyint}:scenecut=0:mbtree=0",
            },
        )
        stream.width = self.width
        stream.height = self.height
        stream.pix_fmt = str(settings["pix_fmt"])
        stream.codec_context.gop_size = keyint
        if threads:
            stream.codec_context.thread_count = int(threads)
        self._stream = stream

    def write(self, frame_rgb: np.ndarray) -> None:
        if frame_rgb.shape != (self.height, self.width, 3) or frame_rgb.dtype != np.uint8:
            raise EncodeError(
                f"frame has shape {frame_rgb.shape} {frame_rgb.dtype}, expected "
                f"({self.height}, {self.width}, 3) uint8"
            )
        frame = av.VideoFrame.from_ndarray(frame_rgb, format="rgb24")
        frame.pts = self.frames_written
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames_written += 1

    def close(self) -> None:
        if self._container is None:
            return
        for packet in self._stream.encode(None):
            self._container.mux(packet)
        self._container.close()
        self._container = None

    def abort(self) -> None:
        if self._container is not None:
            self._container.close()
            self._container = None

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type: object, *rest: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def encode_frames(path: Path, frames: Iterable[np.ndarray], *, fps: int, width: int, height: int,
                  settings: dict[str, Any]) -> int:
    """Encode every frame to `path`; returns the number written."""
    with VideoWriter(path, fps=fps, width=width, height=height, settings=settings) as writer:
        for frame in frames:
            writer.write(frame)
    return writer.frames_written


def write_poster(path: Path, frame_rgb: np.ndarray, quality: int) -> None:
    """The still shown before a video plays: a JPEG of one frame."""
    Image.fromarray(frame_rgb).save(path, format="JPEG", quality=int(quality), optimize=True)


def probe_video(path: Path) -> dict[str, Any]:
    """What a decoder sees in an MP4: codec, profile, pixel format, size, frame count, the frames'
    keyframe flags, and whether the moov atom comes before the media data (faststart)."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        ctx = stream.codec_context
        info: dict[str, Any] = {
            "codec": ctx.name,
            "profile": ctx.profile,
            "pix_fmt": ctx.pix_fmt,
            "width": ctx.width,
            "height": ctx.height,
            "fps": float(stream.average_rate) if stream.average_rate else None,
        }
        keyframes: list[bool] = []
        for frame in container.decode(stream):
            keyframes.append(bool(frame.key_frame))
        info["frames"] = len(keyframes)
        info["keyframes"] = [i for i, key in enumerate(keyframes) if key]
    info["faststart"] = _moov_before_mdat(path)
    return info


def _moov_before_mdat(path: Path) -> bool:
    with path.open("rb") as handle:
        while True:
            header = handle.read(8)
            if len(header) < 8:
                return False
            size = int.from_bytes(header[:4], "big")
            kind = header[4:8]
            if kind == b"moov":
                return True
            if kind == b"mdat":
                return False
            if size == 1:
                size = int.from_bytes(handle.read(8), "big")
                handle.seek(size - 16, 1)
            elif size < 8:
                return False
            else:
                handle.seek(size - 8, 1)


def iter_decoded_rgb(path: Path) -> Iterator[np.ndarray]:
    """Decode an MP4 back to RGB frames (for tests and figures)."""
    with av.open(str(path)) as container:
        for frame in container.decode(container.streams.video[0]):
            yield frame.to_ndarray(format="rgb24")
