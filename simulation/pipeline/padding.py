"""Every video (and every poster) of a set padded to one size, so a participant cannot rank the
levels by their download size (`--pad-to-same-size`).

H.264 at a fixed CRF spends more bytes on more motion, so without padding a video's size rises
with its noise level. An MP4 gains a top-level `free` box at its end (ISO/IEC 14496-12 8.1.2:
players skip it); a JPEG gains comment (COM) segments after its start-of-image marker (decoders
skip them). Neither changes a decoded frame. The file hashes in the manifest are of the padded
files.
"""

from __future__ import annotations

from pathlib import Path

MP4_BOX_HEADER = 8  # 32-bit size + 4-byte type
JPEG_SEGMENT_HEADER = 4  # marker FF FE + 16-bit length (which counts itself)
JPEG_SEGMENT_MAX = 0xFFFF + 2  # the length field's maximum plus the marker
_SOI = b"\xff\xd8"


class PaddingError(ValueError):
    """A file that cannot be padded (not an MP4 or a JPEG, or larger than the target)."""


def common_size(sizes: list[int], smallest_pad: int) -> int:
    """The size every file is padded to: the largest, unless some file falls short of it by less
    than the smallest pad there is, then that much more (so every file takes a pad or none)."""
    top = max(sizes)
    if any(0 < top - s < smallest_pad for s in sizes):
        return top + smallest_pad
    return top


def mp4_free_box(n_bytes: int) -> bytes:
    """A `free` box of exactly n_bytes (header included), zero-filled."""
    if n_bytes < MP4_BOX_HEADER or n_bytes > 0xFFFFFFFF:
        raise PaddingError(f"an MP4 free box is 8 B to 4 GiB, not {n_bytes} B")
    return n_bytes.to_bytes(4, "big") + b"free" + bytes(n_bytes - MP4_BOX_HEADER)


def pad_mp4(data: bytes, size: int) -> bytes:
    if data[4:8] != b"ftyp":
        raise PaddingError("not an MP4 file (no ftyp box first)")
    gap = size - len(data)
    if gap < 0:
        raise PaddingError(f"the file is {len(data)} B, larger than the target {size} B")
    return data if gap == 0 else data + mp4_free_box(gap)


def jpeg_comments(n_bytes: int) -> bytes:
    """COM segments of exactly n_bytes in all, zero-filled."""
    if 0 < n_bytes < JPEG_SEGMENT_HEADER:
        raise PaddingError(f"a JPEG comment segment is at least 4 B, not {n_bytes} B")
    out = bytearray()
    left = n_bytes
    while left:
        take = min(left, JPEG_SEGMENT_MAX)
        if 0 < left - take < JPEG_SEGMENT_HEADER:  # never leave a remainder too small for one
            take -= JPEG_SEGMENT_HEADER
        out += b"\xff\xfe" + (take - 2).to_bytes(2, "big") + bytes(take - JPEG_SEGMENT_HEADER)
        left -= take
    return bytes(out)


def pad_jpeg(data: bytes, size: int) -> bytes:
    if not data.startswith(_SOI):
        raise PaddingError("not a JPEG file (no start-of-image marker)")
    gap = size - len(data)
    if gap < 0:
        raise PaddingError(f"the file is {len(data)} B, larger than the target {size} B")
    return data if gap == 0 else _SOI + jpeg_comments(gap) + data[len(_SOI):]


def pad_files(paths: list[Path]) -> int:
    """Pad files of one kind (all .mp4 or all .jpg) in place to one size; returns that size."""
    suffixes = {p.suffix.lower() for p in paths}
    if suffixes == {".mp4"}:
        pad, smallest = pad_mp4, MP4_BOX_HEADER
    elif suffixes <= {".jpg", ".jpeg"} and suffixes:
        pad, smallest = pad_jpeg, JPEG_SEGMENT_HEADER
    else:
        raise PaddingError(f"pad_files takes .mp4 files or .jpg files, got {sorted(suffixes)}")
    contents = [p.read_bytes() for p in paths]
    size = common_size([len(c) for c in contents], smallest)
    for path, data in zip(paths, contents, strict=True):
        padded = pad(data, size)
        if padded is not data:
            path.write_bytes(padded)
    return size
