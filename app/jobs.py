"""Precompute jobs for the dashboard: the web process enqueues, one detached worker process runs
them one at a time, writing its stage, fraction and a heartbeat to the `precompute_jobs` row.

The worker survives the web process restarting (it is a separate session leader, started with
`start_detached_worker` or `stridelab worker`), holds a lock file so only one runs per var/ folder,
and stops a job when its row says `cancel_requested`. A job whose heartbeat stops (its worker was
killed) is marked failed by the next worker instead of staying "running" for ever.

Services take a session and flush; the caller commits (the web request's session dependency, or
the worker's own short units of work).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from datetime import timedelta
from pathlib import Path
from typing import Any

from sqlalchemy import select, update
from sqlalchemy.orm import Session, sessionmaker

from app.config import Settings
from app.db import as_utc, make_engine, make_sessionmaker, unit_of_work, utcnow
from app.models.jobs import PrecomputeJob
from app.stimuli.service import import_set

HEARTBEAT_S = 2.0
# A running job whose heartbeat is older than this belongs to a worker that died.
STALE_AFTER_S = 60.0
LOCK_NAME = "precompute-worker.lock"
LOG_NAME = "precompute-worker.log"
# The request fields a job's args may carry (SetRequest's, JSON-friendly).
ARG_FIELDS = ("mocap", "runner", "body", "noise", "injection", "seed", "levels", "duration_s",
              "fps", "width", "height", "limit", "view", "title", "workers")


class JobError(ValueError):
    """A job request or action that cannot be carried out; the message names the field."""


class JobCancelled(Exception):  # noqa: N818 - a signal between threads, not an error
    """Raised inside the pipeline (from its progress callback) when the job is to stop."""


def request_from_args(args: dict[str, Any]) -> Any:
    """The validated `SetRequest` of a job's args; JobError naming the bad field."""
    from simulation.core.request import PrecomputeError, SetRequest

    unknown = sorted(set(args) - set(ARG_FIELDS))
    if unknown:
        raise JobError(
            f"args: unknown field(s) {', '.join(unknown)}; known: {', '.join(ARG_FIELDS)}")
    fields = {k: v for k, v in args.items() if k != "workers" and v is not None}
    if "mocap" in fields:
        fields["mocap"] = Path(str(fields["mocap"]))
    try:
        return SetRequest(**fields).validated()
    except (PrecomputeError, TypeError) as exc:
        raise JobError(str(exc)) from None


def enqueue(session: Session, args: dict[str, Any]) -> PrecomputeJob:
    """Queue a precompute job after validating its args (nothing is queued on bad input)."""
    request_from_args(args)
    workers = args.get("workers")
    if workers is not None and (not isinstance(workers, int) or workers < 1):
        raise JobError(f"args.workers: must be a positive integer, got {workers!r}")
    job = PrecomputeJob(args=json.loads(json.dumps(args)), state="queued", stage="queued",
                        fraction=0.0, error="", cancel_requested=False)
    session.add(job)
    session.flush()
    return job


def cancel(session: Session, job_id: int) -> PrecomputeJob:
    """Cancel a job: a queued one at once, a running one at its worker's next heartbeat."""
    job = session.get(PrecomputeJob, job_id)
    if job is None:
        raise JobError(f"job {job_id}: no such job")
    if job.state == "queued":
        job.state = "cancelled"
        job.stage = "cancelled"
        job.finished_at = utcnow()
    elif job.state == "running":
        job.cancel_requested = True
    session.flush()
    return job


def list_jobs(session: Session, limit: int = 50) -> list[PrecomputeJob]:
    return list(session.scalars(
        select(PrecomputeJob).order_by(PrecomputeJob.id.desc()).limit(limit)))


def get_job(session: Session, job_id: int) -> PrecomputeJob | None:
    return session.get(PrecomputeJob, job_id)


def job_summary(job: PrecomputeJob) -> dict[str, Any]:
    """A job's state and progress as plain data (the sets page polls it)."""
    return {
        "id": job.id,
        "state": job.state,
        "stage": job.stage,
        "fraction": job.fraction,
        "error": job.error,
        "set_id": job.set_id,
        "cancel_requested": job.cancel_requested,
        "created_at": job.created_at.isoformat() if job.created_at else None,
        "heartbeat_at": job.heartbeat_at.isoformat() if job.heartbeat_at else None,
    }


def claim_next(session: Session, worker_pid: int) -> PrecomputeJob | None:
    """Take the oldest queued job for this worker, or None. The conditional UPDATE makes the claim
    safe even if two workers raced past the lock."""
    while True:
        job_id = session.scalar(
            select(PrecomputeJob.id).where(PrecomputeJob.state == "queued")
            .order_by(PrecomputeJob.id).limit(1))
        if job_id is None:
            return None
        now = utcnow()
        claimed = session.execute(
            update(PrecomputeJob)
            .where(PrecomputeJob.id == job_id, PrecomputeJob.state == "queued")
            .values(state="running", stage="starting", fraction=0.0, started_at=now,
                    heartbeat_at=now, worker_pid=worker_pid)
            .execution_options(synchronize_session=False)
        ).rowcount
        session.flush()
        if claimed:
            job = session.get(PrecomputeJob, job_id)
            session.refresh(job)
            return job


def heartbeat(session: Session, job_id: int, stage: str, fraction: float) -> bool:
    """Record progress and liveness; True when the job has been asked to stop."""
    job = session.get(PrecomputeJob, job_id)
    if job is None:
        return True
    session.refresh(job)
    job.stage = stage[:40]
    job.fraction = max(0.0, min(1.0, float(fraction)))
    job.heartbeat_at = utcnow()
    session.flush()
    return bool(job.cancel_requested)


def finish(session: Session, job_id: int, *, state: str, set_id: str | None = None,
           error: str = "") -> None:
    job = session.get(PrecomputeJob, job_id)
    if job is None:
        return
    job.state = state
    job.stage = state
    if state == "done":
        job.fraction = 1.0
    job.set_id = set_id
    job.error = error[:4000]
    job.finished_at = utcnow()
    job.heartbeat_at = utcnow()
    session.flush()


def reap_stale(session: Session, *, older_than_s: float = STALE_AFTER_S) -> int:
    """Fail running jobs whose worker stopped beating; returns how many."""
    cutoff = utcnow() - timedelta(seconds=older_than_s)
    jobs = session.scalars(select(PrecomputeJob).where(PrecomputeJob.state == "running")).all()
    count = 0
    for job in jobs:
        beat = job.heartbeat_at or job.started_at
        if beat is None or as_utc(beat) < cutoff:
            job.state = "failed"
            job.stage = "failed"
            job.error = (f"the worker (pid {job.worker_pid}) stopped responding: no heartbeat "
                         f"for {older_than_s:.0f} s")
            job.finished_at = utcnow()
            count += 1
    session.flush()
    return count


# ----------------------------------------------------------------------------------------------
# The worker


@dataclass
class _Progress:
    stage: str = "starting"
    fraction: float = 0.0


# The stages' shares of a job's total time, for one overall fraction (rendering dominates).
_STAGE_SPAN = {"limit search": (0.0, 0.1), "motion": (0.1, 0.15), "rendering": (0.15, 0.95),
               "encoding": (0.15, 0.95)}


def _unit_of_work(factory: sessionmaker[Session], action: Callable[[Session], Any]) -> Any:
    with unit_of_work(factory) as session:
        return action(session)


def run_job(factory: sessionmaker[Session], job: PrecomputeJob, settings: Settings, *,
            heartbeat_s: float = HEARTBEAT_S) -> str:
    """Run one claimed job to its end state (done, failed or cancelled), importing the set into
    the media folder when done; returns that state."""
    from simulation.pipeline.build import build_set

    job_id = int(job.id)
    progress = _Progress()
    stop = threading.Event()
    cancelled = threading.Event()

    def beat() -> None:
        while not stop.wait(heartbeat_s):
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
        lo, hi = _STAGE_SPAN.get(stage, (0.0, 1.0))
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


class WorkerLock:
    """An exclusive lock file: one precompute worker per var/ folder."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._handle: Any = None

    def acquire(self) -> bool:
        import fcntl

        self.path.parent.mkdir(parents=True, exist_ok=True)
        handle = self.path.open("a+")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            return False
        handle.seek(0)
        handle.truncate()
        handle.write(f"{os.getpid()}\n")
        handle.flush()
        self._handle = handle
        return True

    def release(self) -> None:
        if self._handle is not None:
            import fcntl

            fcntl.flock(self._handle, fcntl.LOCK_UN)
            self._handle.close()
            self._handle = None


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


def worker_running(settings: Settings) -> bool:
    """Whether a worker holds the lock now."""
    lock = WorkerLock(Path(settings.var_dir) / LOCK_NAME)
    if lock.acquire():
        lock.release()
        return False
    return True


def start_detached_worker(settings: Settings) -> int | None:
    """Start `stridelab worker` as its own session (it outlives the web process), logging to
    var/precompute-worker.log; returns its pid, or None when one is already running."""
    if worker_running(settings):
        return None
    var = Path(settings.var_dir)
    var.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "STRIDELAB_DATABASE_URL": settings.database_url,
           "STRIDELAB_MEDIA_DIR": str(settings.media_dir), "STRIDELAB_VAR_DIR": str(var),
           "STRIDELAB_ENV": settings.env}
    if settings.secret_key:
        env["STRIDELAB_SECRET_KEY"] = settings.secret_key
    env.setdefault("MUJOCO_GL", "egl")
    with (var / LOG_NAME).open("ab") as log:
        process = subprocess.Popen(  # noqa: S603 - our own interpreter and module
            [sys.executable, "-m", "app", "worker"], stdin=subprocess.DEVNULL, stdout=log,
            stderr=subprocess.STDOUT, start_new_session=True, env=env,
        )
    return process.pid
