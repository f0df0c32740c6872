"""Padding a set's videos and posters to one size (`--pad-to-same-size`): the pure box and
segment builders, and a built set whose files are one size each, decode to the same frames and
pixels as the unpadded set's, and still match the manifest's hashes."""

from __future__ import annotations

import io
import json

import av
import numpy as np
import pytest
from PIL import Image

from simulation.core.manifest import verify_set
from simulation.pipeline.build import build_set
from simulation.pipeline.padding import (
    PaddingError,
    common_size,
    jpeg_comments,
    mp4_free_box,
    pad_jpeg,
    pad_mp4,
)
from tests.simulation.test_precompute import _fixed_code_hash, _request, _source  # noqa: F401


def test_common_size_leaves_no_gap_too_small_for_a_pad() -> None:
    assert common_size([100, 90, 100], 8) == 100
    assert common_size([100, 95, 100], 8) == 108  # 5 B is no MP4 box: everyone grows by 8
    assert common_size([7, 7], 8) == 7
    assert common_size([100, 98], 4) == 104


def test_free_box_and_comment_segments_are_exactly_their_size() -> None:
    box = mp4_free_box(20)
    assert len(box) == 20 and box[:8] == b"\x00\x00\x00\x14free"
    with pytest.raises(PaddingError):
        mp4_free_box(7)
    for n in (0, 4, 5, 100, 65537, 65538, 65541, 200_003):
        out = jpeg_comments(n)
        assert len(out) == n
        at = 0
        while at < n:  # a chain of well-formed COM segments, nothing else
            assert out[at:at + 2] == b"\xff\xfe"
            at += 2 + int.from_bytes(out[at + 2:at + 4], "big")
        assert at == n
    with pytest.raises(PaddingError):
        jpeg_comments(3)


def test_pad_refuses_other_files_and_shrinking() -> None:
    with pytest.raises(PaddingError, match="not an MP4"):
        pad_mp4(b"\xff\xd8\xff\xe0" + bytes(20), 100)
    with pytest.raises(PaddingError, match="not a JPEG"):
        pad_jpeg(b"\x00\x00\x00\x18ftypisom", 100)
    with pytest.raises(PaddingError, match="larger than the target"):
        pad_mp4(b"\x00\x00\x00\x10ftypisom" + bytes(100), 50)


def _frames(path) -> list[np.ndarray]:  # noqa: ANN001
    with av.open(str(path)) as container:
        return [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]


def test_a_padded_set_is_one_size_and_decodes_as_the_unpadded(tmp_path) -> None:  # noqa: ANN001
    plain = build_set(_request(), tmp_path, workers=1, source=_source())
    padded = build_set(_request(pad_to_same_size=True), tmp_path, workers=1, source=_source())
    assert plain.name != padded.name, "padding is an input of the set id"
    raw = json.loads((plain / "manifest.json").read_text())
    assert "padded_video_bytes" not in raw["video"]  # an unpadded set reads as before
    manifest = verify_set(padded)  # the hashes are of the padded files
    video_sizes = {(padded / lv.video).stat().st_size for lv in manifest.levels}
    poster_sizes = {(padded / lv.poster).stat().st_size for lv in manifest.levels}
    assert video_sizes == {manifest.video.padded_video_bytes}
    assert poster_sizes == {manifest.video.padded_poster_bytes}
    before = {(plain / lv.video).stat().st_size for lv in verify_set(plain).levels}
    assert len(before) > 1, "the unpadded levels differ in size (else the test shows nothing)"
    for level in manifest.levels:
        a, b = _frames(plain / level.video), _frames(padded / level.video)
        assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
        pa = np.asarray(Image.open(io.BytesIO((plain / level.poster).read_bytes())))
        pb = np.asarray(Image.open(io.BytesIO((padded / level.poster).read_bytes())))
        assert np.array_equal(pa, pb)
