"""A real server process (uvicorn) on a loopback port, for crash-safety tests and the load
benchmark; and an open study to point it at."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

from app.auth import create_admin
from app.config import Settings
from app.db import make_engine, make_sessionmaker, session_scope
from app.experiments import (
    ConditionInput,
    ExperimentInput,
    add_condition,
    create_experiment,
    open_experiment,
)
from app.migrate import upgrade
from app.stimuli.service import import_set
from tests.support.sets import build_set

REPO_ROOT = Path(__file__).resolve().parent.parent.parent


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def setup_open_study(
    settings: Settings,
    sets_root: Path,
    *,
    slug: str = "load",
    n_levels: int = 4,
    target_n: int = 100_000,
) -> str:
    """Migrate, import a small real set, and open an experiment over it; returns the set id."""
    engine = make_engine(settings)
    upgrade(engine)
    folder = build_set(sets_root, n_levels=n_levels, n_frames=30, width=160, height=120)
    factory = make_sessionmaker(engine)
    for session in session_scope(factory):
        result = import_set(session, folder, settings.media_dir)
        admin = create_admin(session, f"admin-{slug}", "a-long-test-password-1")
        experiment = create_experiment(
            session,
            admin,
            ExperimentInput(
                title=f"{slug} study",
                slug=slug,
                consent_text="Consent.",
                instructions_text="Pick one.",
                completion_code="CODE",
            ),
        )
        add_condition(
            session,
            admin,
            experiment,
            ConditionInput(stimulus_set_id=result.set_id, target_n=target_n),
        )
        open_experiment(session, admin, experiment)
    engine.dispose()
    return folder.name


def setup_open_study_file(settings: Settings, sets_root: Path, *, slug: str = "study") -> None:
    """Migrate, import two small real sets, and open a study of 2 blocks x 2 trials with a
    Williams order over them (from its study file)."""
    import tomli_w

    from app.experiments.studies import open_study
    from app.experiments.study_file import parse_study

    engine = make_engine(settings)
    upgrade(engine)
    factory = make_sessionmaker(engine)
    for session in session_scope(factory):
        ids = []
        for tag in ("one", "two"):
            folder = build_set(sets_root / tag, n_levels=4, n_frames=15, width=64, height=48,
                               tag=tag)
            ids.append(import_set(session, folder, settings.media_dir).set_id)
        admin = create_admin(session, f"admin-{slug}", "a-long-test-password-1")
        text = tomli_w.dumps({
            "slug": slug, "title": "study", "texts": {"consent": "Consent."},
            "sets": [{"name": "one", "set": ids[0]}, {"name": "two", "set": ids[1]}],
            "blocks": [{"name": "a", "trials": ["one", "two"], "order": "williams"},
                       {"name": "b", "trials": ["two", "one"], "order": "williams"}],
        })
        open_study(session, admin, parse_study(text), {"one": ids[0], "two": ids[1]})
    engine.dispose()


class ServerProcess:
    """`uvicorn app.commands.serve:build_app` in a child process, configured through the
    environment exactly as a deployment would be."""

    def __init__(self, settings: Settings, port: int | None = None, workers: int = 1) -> None:
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.workers = workers
        self.env = {
            **os.environ,
            "STRIDELAB_ENV": "test",
            "STRIDELAB_DATABASE_URL": settings.database_url,
            "STRIDELAB_MEDIA_DIR": str(settings.media_dir),
            "STRIDELAB_VAR_DIR": str(settings.var_dir),
            "STRIDELAB_SECRET_KEY": settings.resolved_secret_key(),
            "STRIDELAB_BASE_URL": self.url,
            "STRIDELAB_DB_POOL_SIZE": str(settings.db_pool_size),
            "STRIDELAB_DB_MAX_OVERFLOW": str(settings.db_max_overflow),
        }
        self.proc: subprocess.Popen[bytes] | None = None
        # A file, not a pipe: an unread pipe fills up and blocks the server mid-run.
        self.log_path = Path(settings.var_dir) / f"server-{self.port}.log"

    def start(self, timeout_s: float = 30.0) -> None:
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        log = self.log_path.open("ab")
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "uvicorn",
                "app.commands.serve:build_app",
                "--factory",
                "--host",
                "127.0.0.1",
                "--port",
                str(self.port),
                "--workers",
                str(self.workers),
                "--log-level",
                "warning",
                "--no-access-log",
            ],
            env=self.env,
            cwd=REPO_ROOT,
            stdout=log,
            stderr=log,
        )
        log.close()
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                err = self.log_path.read_text(errors="replace")
                raise RuntimeError(f"server exited with {self.proc.returncode}: {err[-2000:]}")
            try:
                if httpx.get(f"{self.url}/health/live", timeout=1.0).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.05)
        self.kill()
        raise RuntimeError("server did not answer /health/live in time")

    def log_tail(self, n_chars: int = 4000) -> str:
        return (
            self.log_path.read_text(errors="replace")[-n_chars:] if self.log_path.exists() else ""
        )

    def kill(self) -> None:
        """SIGKILL: no shutdown handlers, no flushing: a crash."""
        if self.proc and self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGKILL)
            self.proc.wait(timeout=10)

    def stop(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.kill()
