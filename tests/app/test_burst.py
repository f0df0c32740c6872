"""A burst larger than the server's worker threads, on a small connection pool, completes: no
deadlock between threads waiting for connections and requests waiting for threads."""

from __future__ import annotations

import asyncio
from pathlib import Path

import httpx

from app.config import Settings
from tests.support.participants import client_id, enroll
from tests.support.server import ServerProcess, setup_open_study

BURST = 60  # more than AnyIO's 40 worker threads


def test_burst_of_choices_on_a_small_pool(settings: Settings, tmp_path: Path) -> None:
    small = settings.model_copy(update={"db_pool_size": 2, "db_max_overflow": 0})
    setup_open_study(small, tmp_path / "sets", slug="burst")
    server = ServerProcess(small)
    server.start()
    try:
        tokens = []
        for i in range(BURST):
            with httpx.Client() as http:
                tokens.append(enroll(http, server.url, "burst", f"b{i:03d}"))

        async def blast() -> list[int]:
            limits = httpx.Limits(max_connections=BURST)
            async with httpx.AsyncClient(timeout=20.0, limits=limits) as http:
                responses = await asyncio.gather(
                    *(
                        http.post(
                            f"{server.url}/api/v1/participants/{t}/choice",
                            json={"id": client_id(), "position": 1},
                        )
                        for t in tokens
                    )
                )
            return [r.status_code for r in responses]

        statuses = asyncio.run(blast())
    finally:
        server.stop()
    assert statuses == [201] * BURST, server.log_tail()
