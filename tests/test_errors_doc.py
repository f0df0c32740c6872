"""docs/errors.md is a table of bad inputs with the error each gets; this runs every row."""

from __future__ import annotations

import json
import re
import shlex
from dataclasses import dataclass
from pathlib import Path

import pytest

from app.cli import main as cli_main
from tests.app.test_participation_support import consent_form, make_experiment, token_of
from tests.conftest import MOCAP_DIR
from tests.support.sets import build_set

DOC = Path(__file__).resolve().parent.parent / "docs" / "errors.md"
CLIP = MOCAP_DIR / "09_01.bvh"


@dataclass(frozen=True)
class Row:
    number: int
    section: str
    cells: tuple[str, ...]


def _rows() -> list[Row]:
    rows, section = [], ""
    for line in DOC.read_text().splitlines():
        if line.startswith("## "):
            section = line[3:].strip()
            continue
        match = re.match(r"^\|\s*(\d+)\s*\|(.*)\|\s*$", line)
        if match:
            cells = tuple(c.strip() for c in match.group(2).split("|"))
            rows.append(Row(int(match.group(1)), section, cells))
    return rows


ROWS = _rows()


def test_doc_rows_are_numbered_and_complete() -> None:
    assert [r.number for r in ROWS] == list(range(1, len(ROWS) + 1))
    assert {r.section for r in ROWS} == {"HTTP", "Command line"}
    assert len(ROWS) >= 40


@pytest.fixture
def world(client, settings, session_factory, make_stimulus_set, tmp_path):  # noqa: ANN001, ANN201
    from app.auth import create_admin, create_api_token

    set_id = make_stimulus_set(n_levels=4)
    make_experiment(session_factory, [set_id], slug="study", targets=[100])
    make_experiment(session_factory, [set_id], slug="gated", device_gate=True)

    def enrol(pid: str) -> str:
        client.cookies.clear()
        response = client.post(f"/e/study?PROLIFIC_PID={pid}",
                               data=consent_form(PROLIFIC_PID=pid), follow_redirects=False)
        assert response.status_code == 303, response.text
        return token_of(response.headers["location"])

    token, chosen = enrol("pid-errors-1"), enrol("pid-errors-2")
    first = client.post(f"/api/v1/participants/{chosen}/choice",
                        json={"id": "firstchoice1", "position": 1})
    assert first.status_code == 201
    client.cookies.clear()
    with session_factory() as session:
        admin = create_admin(session, "errors", "a-long-errors-password-1")
        _row, bearer = create_api_token(session, admin, "errors doc")
        session.commit()
    empty = tmp_path / "empty"
    empty.mkdir()
    text = CLIP.read_text()
    head, motion = text.split("MOTION", 1)
    truncated = tmp_path / "truncated.bvh"
    truncated.write_text(head + "MOTION" + motion[: len(motion) // 2].rsplit(" ", 1)[0])
    lines = text.splitlines()
    frame_line = next(i for i, line in enumerate(lines) if line.startswith("Frame Time")) + 3
    values = lines[frame_line].split()
    values[5] = "nan"
    lines[frame_line] = " ".join(values)
    nan_bvh = tmp_path / "nan.bvh"
    nan_bvh.write_text("\n".join(lines) + "\n")
    altered = build_set(tmp_path / "altered", tag="altered")
    video = altered / "level-01.mp4"
    video.write_bytes(video.read_bytes()[:-7] + b"tamper!")
    return {
        "{token}": token,
        "{chosen_token}": chosen,
        "{set_id}": set_id,
        "{bearer}": bearer,
        "{clip}": str(CLIP),
        "{truncated_bvh}": str(truncated),
        "{nan_bvh}": str(nan_bvh),
        "{altered_set}": str(altered),
        "{tmp}": str(empty),
        "{long_comment}": "y" * 6000,
        "{huge_comment}": "x" * (settings.max_body_bytes + 10),
    }


def _fill(text: str, values: dict[str, str]) -> str:
    for key, value in values.items():
        text = text.replace(key, value)
    return text


def _http_row(row: Row, client, world: dict[str, str]) -> None:  # noqa: ANN001
    request, body, status, expected = row.cells
    ticks = re.findall(r"`([^`]+)`", request)
    method, path = ticks[0].split(" ", 1)
    if "after a first choice" in request:
        path = path.replace("{token}", "{chosen_token}")
    headers: dict[str, str] = {}
    for extra in ticks[1:]:
        if extra == "{bearer}":
            headers["Authorization"] = f"Bearer {world['{bearer}']}"
        else:
            name, value = extra.split(":", 1)
            headers[name.strip()] = value.strip()
    path = _fill(path, world).replace("../", "%2e%2e/")
    content = _fill(body.strip("`"), world) if body else None
    if content is not None:
        kind = "application/json" if path.startswith("/api/") else (
            "application/x-www-form-urlencoded")
        headers["Content-Type"] = kind
    client.cookies.clear()
    response = client.request(method, path, content=content, headers=headers)
    assert response.status_code == int(status), (row.number, response.text[:500])
    assert expected.lower() in response.text.lower(), (row.number, response.text[:500])


def _cli_row(
    row: Row, settings, world: dict[str, str], monkeypatch: pytest.MonkeyPatch,  # noqa: ANN001
    capsys: pytest.CaptureFixture[str],
) -> None:
    command, exit_status, expected = row.cells
    words = shlex.split(_fill(command.strip("`"), world))
    monkeypatch.setenv("STRIDELAB_ENV", "test")
    monkeypatch.setenv("STRIDELAB_DATABASE_URL", settings.database_url)
    monkeypatch.setenv("STRIDELAB_MEDIA_DIR", str(settings.media_dir))
    monkeypatch.setenv("STRIDELAB_VAR_DIR", str(settings.var_dir))
    monkeypatch.setenv("STRIDELAB_SECRET_KEY", settings.resolved_secret_key())
    while "=" in words[0]:
        name, value = words.pop(0).split("=", 1)
        monkeypatch.setenv(name, value)
    assert words.pop(0) == "stridelab"
    capsys.readouterr()
    try:
        status = cli_main(words)
    except SystemExit as exc:  # argparse's own usage errors
        status = exc.code
    captured = capsys.readouterr()
    assert status == int(exit_status), (row.number, captured.err[-1500:])
    assert expected.lower() in captured.err.lower(), (row.number, captured.err[-1500:])
    assert "Traceback" not in captured.err


def _failures(rows: list[Row], run) -> list[str]:  # noqa: ANN001
    failures = []
    for row in rows:
        try:
            run(row)
        except AssertionError as exc:
            failures.append(f"row {row.number}: {exc}")
    return failures


def test_every_http_row(client, world: dict[str, str]) -> None:  # noqa: ANN001
    rows = [r for r in ROWS if r.section == "HTTP"]
    failures = _failures(rows, lambda row: _http_row(row, client, world))
    assert not failures, "\n".join(failures)


def test_every_cli_row(
    settings, world: dict[str, str], monkeypatch: pytest.MonkeyPatch,  # noqa: ANN001
    capsys: pytest.CaptureFixture[str],
) -> None:
    rows = [r for r in ROWS if r.section == "Command line"]

    def run(row: Row) -> None:
        with monkeypatch.context() as patch:
            _cli_row(row, settings, world, patch, capsys)

    failures = _failures(rows, run)
    assert not failures, "\n".join(failures)


def test_json_bodies_in_the_doc_are_valid_json() -> None:
    for row in ROWS:
        if row.section == "HTTP" and row.cells[1].startswith("`{"):
            json.loads(row.cells[1].strip("`").replace("{long_comment}", "").replace(
                "{huge_comment}", ""))
