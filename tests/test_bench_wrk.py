"""The saturation benchmark's wrk driver (bench/_wrk.py): its output parser, and its Lua script
against a live server (each participant's choice posted once, the rest of the run refused), with
no timing asserted."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from sqlalchemy import func, select

from app.models import Choice
from bench._wrk import CHOICE_LUA, parse, wrk_run
from tests.app.test_participation_support import consent_form, make_experiment, token_of

SAMPLE = """Running 10s test @ http://127.0.0.1:8000/health/live
  1 threads and 32 connections
  Thread Stats   Avg      Stdev     Max   +/- Stdev
    Latency    24.01ms    2.10ms  40.12ms   90.00%
    Req/Sec     1.33k    80.00     1.50k    70.00%
  Latency Distribution
     50%   23.80ms
     75%   24.50ms
     90%   26.00ms
     99%   31.20ms
  13301 requests in 10.00s, 1.90MB read
  Non-2xx or 3xx responses: 7
Requests/sec:   1329.87
Transfer/sec:    194.80KB
"""


def test_parse_reads_rate_latency_and_refusals() -> None:
    r = parse(SAMPLE)
    assert (r.requests, r.seconds, r.requests_per_s, r.non_2xx) == (13301, 10.0, 1329.87, 7)
    assert r.latency_ms == {"50": 23.8, "75": 24.5, "90": 26.0, "99": 31.2}
    assert r.socket_errors == 0 and "1329.9 req/s" in r.line()


@pytest.mark.skipif(shutil.which("wrk") is None, reason="wrk is not installed")
def test_the_choice_script_posts_each_participant_once(
    client, live_server, make_stimulus_set, session_factory, tmp_path: Path,  # noqa: ANN001
) -> None:
    made = make_experiment(session_factory, [make_stimulus_set()])
    tokens = []
    for k in range(3):
        client.cookies.clear()
        response = client.post(f"/e/{made.slug}", data=consent_form(PROLIFIC_PID=f"wrk{k:03d}"),
                               follow_redirects=False)  # fmt: skip
        tokens.append(token_of(response.headers["location"]))
    (tmp_path / "tokens.txt").write_text("\n".join(tokens) + "\n")
    (tmp_path / "choice.lua").write_text(CHOICE_LUA)
    result = wrk_run(live_server.url, seconds=1, connections=1, script=tmp_path / "choice.lua",
                     env={"STRIDELAB_WRK_TOKENS": str(tmp_path / "tokens.txt")})  # fmt: skip
    with session_factory() as session:
        assert session.scalar(select(func.count(Choice.id))) == 3
    # After the three the script starts over; a repeat (same participant, same choice id) is
    # answered without storing anything twice.
    assert result.requests >= 3 and result.socket_errors == 0
