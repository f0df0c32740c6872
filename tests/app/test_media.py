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
