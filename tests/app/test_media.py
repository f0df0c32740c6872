"""Media: Range requests, ETag, immutable caching, no path escaping the set folder."""

from __future__ import annotations

from app.config import Settings


def test_media_range_etag_and_cache(client, make_stimulus_set, settings: Settings) -> None:  # noqa: ANN001
    set_id = make_stimulus_set()
    url = f"/media/{set_id}/level-00.mp4"
    full = client.get(url)
    assert full.status_code == 200
    assert full.headers["content-type"] == "video/mp4"
    assert "immutable" in full.headers["cache-control"]
    assert full.headers.get("etag")
    size = len(full.content)
    part = client.get(url, headers={"Range": "bytes=0-99"})
    assert part.status_code == 206
    assert part.content == full.content[:100]
    assert part.headers["content-range"] == f"bytes 0-99/{size}"
    cached = client.get(url, headers={"If-None-Match": full.headers["etag"]})
    assert cached.status_code == 304


def test_media_refuses_escapes_and_unknown(client, make_stimulus_set, settings: Settings) -> None:  # noqa: ANN001
    set_id = make_stimulus_set()
    (settings.media_dir / "secret.txt").write_text("no")
    for path in (
        f"/media/{set_id}/../secret.txt",
        f"/media/{set_id}/%2e%2e/secret.txt",
        f"/media/{set_id}/..%2fsecret.txt",
        f"/media/{set_id}/nope.mp4",
        "/media/notahexid0000000/level-00.mp4",
        f"/media/{set_id}/",
    ):
        assert client.get(path).status_code == 404, path


def test_security_headers_on_every_response(client) -> None:  # noqa: ANN001
    response = client.get("/health")
    assert response.status_code == 200
    csp = response.headers["content-security-policy"]
    assert "default-src 'self'" in csp and "media-src 'self' blob:" in csp
    assert response.headers["x-content-type-options"] == "nosniff"
    assert response.headers["referrer-policy"]


def test_head_and_a_reversed_range(client, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    """HEAD answers as GET without the body (media and participant videos); a reversed Range is
    no valid range set and is ignored (RFC 9110, section 14.2): the whole file, not a 400."""
    from tests.app.test_participation_support import consent_form, make_experiment, token_of

    sid = make_stimulus_set(n_levels=3)
    url = f"/media/{sid}/level-01.mp4"
    full = client.get(url)
    head = client.head(url)
    assert head.status_code == 200 and head.content == b""
    assert head.headers["content-length"] == str(len(full.content))
    reversed_range = client.get(url, headers={"Range": "bytes=100-50"})
    assert reversed_range.status_code == 200 and reversed_range.content == full.content
    beyond = client.get(url, headers={"Range": f"bytes={len(full.content) + 10}-"})
    assert beyond.status_code == 416
    make_experiment(session_factory, [sid], slug="heads")
    client.get("/e/heads")
    token = token_of(client.post("/e/heads", data=consent_form(),
                                 follow_redirects=False).headers["location"])
    video = f"/api/v1/participants/{token}/videos/0"
    assert client.head(video).status_code == 200 and client.head(video).content == b""
    assert client.get(video, headers={"Range": "bytes=9-3"}).status_code == 200
