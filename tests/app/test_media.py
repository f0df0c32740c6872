"""Media: the researchers' /media (Range requests, ETag, immutable private caching, no path
escaping the set folder, a researcher required) and the participants' files under opaque
per-trial names whose URLs, ETags and dates do not say the level."""

from __future__ import annotations

import re

import pytest

from app import auth
from app.config import Settings
from tests.app.test_admin_support import fast_argon2, login, make_admin  # noqa: F401
from tests.app.test_participation_support import consent_form, make_experiment, token_of


@pytest.fixture
def researcher(client, session_factory) -> None:  # noqa: ANN001
    make_admin(session_factory)
    assert login(client).status_code == 303


def _enrol(client, session_factory, set_ids: list[str], slug: str) -> str:  # noqa: ANN001
    make_experiment(session_factory, set_ids, slug=slug)
    client.get(f"/e/{slug}")
    return token_of(client.post(f"/e/{slug}", data=consent_form(),
                                follow_redirects=False).headers["location"])


def test_media_range_etag_and_cache(client, make_stimulus_set, researcher) -> None:  # noqa: ANN001
    set_id = make_stimulus_set()
    url = f"/media/{set_id}/level-00.mp4"
    full = client.get(url)
    assert full.status_code == 200
    assert full.headers["content-type"] == "video/mp4"
    assert "immutable" in full.headers["cache-control"]
    assert "private" in full.headers["cache-control"]
    assert full.headers.get("etag")
    size = len(full.content)
    part = client.get(url, headers={"Range": "bytes=0-99"})
    assert part.status_code == 206
    assert part.content == full.content[:100]
    assert part.headers["content-range"] == f"bytes 0-99/{size}"
    cached = client.get(url, headers={"If-None-Match": full.headers["etag"]})
    assert cached.status_code == 304


def test_media_is_for_researchers_only(client, make_stimulus_set, session_factory) -> None:  # noqa: ANN001
    """Without a dashboard session or an API token /media answers 401 with what to do, for a
    file that exists as for one that does not (the answer says nothing about the set)."""
    set_id = make_stimulus_set()
    for path in (f"/media/{set_id}/level-00.mp4", f"/media/{set_id}/nope.mp4"):
        refused = client.get(path)
        assert refused.status_code == 401, path
        assert "for researchers" in refused.text
    bad = client.get(f"/media/{set_id}/level-00.mp4",
                     headers={"Authorization": "Bearer sl_not-a-token"})
    assert bad.status_code == 401
    with session_factory() as session:
        admin = auth.create_admin(session, "tokens", "correct horse battery")
        _row, plaintext = auth.create_api_token(session, admin, "media", scope="read")
        session.commit()
    ok = client.get(f"/media/{set_id}/level-00.mp4",
                    headers={"Authorization": f"Bearer {plaintext}"})
    assert ok.status_code == 200 and ok.headers["content-type"] == "video/mp4"


def test_media_refuses_escapes_and_unknown(client, make_stimulus_set, settings: Settings,
                                           researcher) -> None:  # noqa: ANN001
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


def test_head_and_a_reversed_range(client, make_stimulus_set, session_factory,
                                   researcher) -> None:  # noqa: ANN001
    """HEAD answers as GET without the body (media and participant videos); a reversed Range is
    no valid range set and is ignored (RFC 9110, section 14.2): the whole file, not a 400."""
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
    token = _enrol(client, session_factory, [sid], "heads")
    video = client.get(f"/api/v1/participants/{token}").json()["stimuli"][0]["video_url"]
    assert client.head(video).status_code == 200 and client.head(video).content == b""
    assert client.get(video, headers={"Range": "bytes=9-3"}).status_code == 200


def test_participant_files_do_not_say_the_level(client, make_stimulus_set, session_factory,
                                                researcher) -> None:  # noqa: ANN001
    """The same stimulus file has a different name and ETag for each participant, none matching
    /media's; Last-Modified is one fixed date (file times order the levels as rendered); the
    participant's own ETag revalidates (304); a made-up, altered or another participant's name
    is 404; the page links exactly the state's URLs."""
    sid = make_stimulus_set(n_levels=3)
    media_etags = {client.get(f"/media/{sid}/level-{k:02d}.mp4").headers["etag"]
                   for k in range(3)}
    first = _enrol(client, session_factory, [sid], "blind")
    client.cookies.clear()
    assert login(client).status_code == 303  # the second participant comes from another browser
    client.cookies.pop("stridelab_browser", None)
    client.get("/e/blind")
    second = token_of(client.post("/e/blind", data=consent_form(),
                                  follow_redirects=False).headers["location"])
    seen: dict[str, dict[int, tuple[str, str, bytes]]] = {}
    for token in (first, second):
        state = client.get(f"/api/v1/participants/{token}").json()
        page = client.get(f"/p/{token}").text
        seen[token] = {}
        for stim in state["stimuli"]:
            url = stim["video_url"]
            assert re.fullmatch(rf"/api/v1/participants/{token}/files/0-[A-Za-z0-9_-]{{22}}", url)
            assert "level" not in url and url in page and stim["poster_url"] in page
            got = client.get(url)
            assert got.status_code == 200 and got.headers["content-type"] == "video/mp4"
            assert got.headers["last-modified"] == "Thu, 01 Jan 1970 00:00:00 GMT"
            assert got.headers["etag"] not in media_etags
            again = client.get(url, headers={"If-None-Match": got.headers["etag"]})
            assert again.status_code == 304
            seen[token][stim["label"]] = (url, got.headers["etag"], got.content)
    for label, (url, etag, content) in seen[first].items():
        other_url, other_etag, other_content = seen[second][label]
        assert content == other_content  # the same file ...
        assert url.rsplit("/", 1)[1] != other_url.rsplit("/", 1)[1] and etag != other_etag
        # ... and one participant's name is nothing under another's token
        foreign = f"/api/v1/participants/{second}/files/{url.rsplit('/', 1)[1]}"
        assert client.get(foreign).status_code == 404
    url = next(iter(seen[first].values()))[0]
    altered = url[:-1] + ("A" if url[-1] != "A" else "B")
    for bad in (altered, url.replace("/0-", "/1-"), f"/api/v1/participants/{first}/files/0",
                f"/api/v1/participants/{first}/files/x-{'a' * 22}"):
        answer = client.get(bad)
        assert answer.status_code == 404 and "detail" in answer.json(), bad
