"""The precompute worker: claims queued jobs (`app.jobs`) and runs each through the pipeline,
importing the finished set into the media folder. It runs as `stridelab worker`, never inside a
web process, so the web tier's imports stop at the queue and never reach MuJoCo."""

from __future__ import annotations

import os
import signal
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.config import Settings
from app.db import make_engine, make_sessionmaker, unit_of_work
from app.jobs import (
    HEARTBEAT_S,
    LOCK_NAME,
    STAGE_SPAN,
    JobCancelled,
    WorkerLock,
    claim_next,
    finish,
    heartbeat,
    reap_stale,
    request_from_args,
    watched_pid_gone,
)
from app.models.jobs import PrecomputeJob
from app.stimuli.service import import_set
from simulation.pipeline.build import build_set


@dataclass
class _Progress:
    stage: str = "starting"
    fraction: float = 0.0


# The stages' shares of a job's total time, for one overall fraction (rendering dominates).
def _unit_of_work(factory: sessionmaker[Session], action: Callable[[Session], Any]) -> Any:
    with unit_of_work(factory) as session:
        return action(session)


def run_job(factory: sessionmaker[Session], job: PrecomputeJob, settings: Settings, *,
            heartbeat_s: float = HEARTBEAT_S) -> str:
    """Run one claimed job to its end state (done, failed or cancelled), importing the set into
    the media folder when done; returns that state."""

    job_id = int(job.id)
    progress = _Progress()
    stop = threading.Event()
    cancelled = threading.Event()

    def beat() -> None:
        while not stop.wait(heartbeat_s):
            if watched_pid_gone():
                # The process this worker stops with has ended: stop as `kill PID` would (the
                # job marked failed, its temporary folder removed).
                os.kill(os.getpid(), signal.SIGTERM)
                return
            try:
                asked = _unit_of_work(
                    factory, lambda s: heartbeat(s, job_id, progress.stage, progress.fraction))
            except Exception:  # noqa: BLE001 - a busy database must not kill the job
                continue
            if asked:
                cancelled.set()

    def on_progress(stage: str, done: float, total: float) -> None:
        if cancelled.is_set():
            raise JobCancelled
        lo, hi = STAGE_SPAN.get(stage, (0.0, 1.0))
        share = done / total if total else 1.0
        progress.stage = stage
        progress.fraction = max(progress.fraction, lo + (hi - lo) * share)

    thread = threading.Thread(target=beat, name=f"job-{job_id}-heartbeat", daemon=True)
    thread.start()
    try:
        request = request_from_args(dict(job.args))
        workers = job.args.get("workers")
        folder = build_set(request, settings.media_dir, workers=workers, progress=on_progress)
        if cancelled.is_set():
            raise JobCancelled
        progress.stage = "importing"
        stop.set()  # no heartbeat after this point: the job's final state is written next
        thread.join(timeout=5)

        def store(session: Session) -> str:
            result = import_set(session, folder, settings.media_dir)
            finish(session, job_id, state="done", set_id=result.set_id)
            return result.set_id

        _unit_of_work(factory, store)
        return "done"
    except JobCancelled:
        _unit_of_work(factory, lambda s: finish(s, job_id, state="cancelled"))
        return "cancelled"
    except KeyboardInterrupt:
        _unit_of_work(factory, lambda s: finish(
            s, job_id, state="failed", error="the worker was stopped while this job ran"))
        raise
    except Exception as exc:  # noqa: BLE001 - every failure is recorded on the job row
        message = str(exc) if isinstance(exc, ValueError) else f"{type(exc).__name__}: {exc}"
        if not isinstance(exc, ValueError):
            # Not a bad input but a fault: its traceback goes to the worker's log.
            traceback.print_exc()
        _unit_of_work(factory, lambda s: finish(s, job_id, state="failed", error=message))
        return "failed"
    finally:
        stop.set()
        thread.join(timeout=5)


def run_worker(settings: Settings, *, once: bool = False, poll_s: float = 2.0,
               stop: threading.Event | None = None, heartbeat_s: float = HEARTBEAT_S) -> int:
    """The worker loop: reap stale jobs, claim the next, run it; with `once`, stop when the queue
    is empty. Returns the number of jobs run; -1 when another worker holds the lock."""
    lock = WorkerLock(Path(settings.var_dir) / LOCK_NAME)
    if not lock.acquire():
        return -1
    if threading.current_thread() is threading.main_thread():
        # `kill PID` ends the worker the way Ctrl-C does: the job in hand is marked failed and
        # its temporary folder removed, instead of a row left "running" and litter in media/.
        signal.signal(signal.SIGTERM, _raise_interrupt)
    engine = make_engine(settings)
    factory = make_sessionmaker(engine)
    ran = 0
    try:
        while stop is None or not stop.is_set():
            _unit_of_work(factory, reap_stale)
            if watched_pid_gone():
                break
            job = _unit_of_work(factory, lambda s: claim_next(s, os.getpid()))
            if job is None:
                if once:
                    break
                if stop is not None:
                    stop.wait(poll_s)
                else:
                    time.sleep(poll_s)
                continue
            run_job(factory, job, settings, heartbeat_s=heartbeat_s)
            ran += 1
        return ran
    finally:
        engine.dispose()
        lock.release()


def _raise_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt
