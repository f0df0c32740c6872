"""Precompute jobs for the dashboard: the web process enqueues, one detached worker process runs
them one at a time, writing its stage, fraction and a heartbeat to the `precompute_jobs` row.

The worker survives the web process restarting (it is a separate session leader, started with
`start_detached_worker` or `stridelab worker`), holds a lock file so only one runs per var/ folder,
and stops a job when its row says `cancel_requested`. With STRIDELAB_WORKER_STOPS_WITH set to a
process id (the demo's server sets its own), the worker stops when that process ends. A job
whose heartbeat stops (its worker was killed) is marked failed by the next worker instead of
staying "running" for ever.

Services take a session and flush; the caller commits (the web request's session dependency, or
the worker's own short units of work).
"""

from __future__ import annotations

import fcntl
import json
import os
import subprocess
import sys
from datetime import timedelta
from pathlib import Path
from typing import Any

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from app.config import Settings
from app.db import as_utc, utcnow
from app.models.jobs import PrecomputeJob
from simulation.core.request import PrecomputeError, SetRequest

HEARTBEAT_S = 2.0
# A running job whose heartbeat is older than this belongs to a worker that died.
STALE_AFTER_S = 60.0
LOCK_NAME = "precompute-worker.lock"
# A process id whose end the worker follows (the demo's server sets it, so the worker it starts
# stops with it instead of living on under PID 1); unset: the worker runs until stopped.
STOPS_WITH_ENV = "STRIDELAB_WORKER_STOPS_WITH"
LOG_NAME = "precompute-worker.log"
# Each pipeline stage's share of a set's whole build, as (start, end) fractions (rendering and
# encoding run together level by level): the dashboard's and the command line's overall progress.
STAGE_SPAN = {"limit search": (0.0, 0.1), "motion": (0.1, 0.15), "rendering": (0.15, 0.95),
              "encoding": (0.15, 0.95)}
# The request fields a job's args may carry (SetRequest's, JSON-friendly).
ARG_FIELDS = ("mocap", "runner", "body", "noise", "injection", "seed", "levels", "duration_s",
              "fps", "width", "height", "limit", "view", "title", "pad_to_same_size", "style",
              "control", "workers")


class JobError(ValueError):
    """A job request or action that cannot be carried out; the message names the field."""


class JobCancelled(Exception):  # noqa: N818 - a signal between threads, not an error
    """Raised inside the pipeline (from its progress callback) when the job is to stop."""


def request_from_args(args: dict[str, Any]) -> Any:
    """The validated `SetRequest` of a job's args; JobError naming the bad field."""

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
    """Record progress and liveness of a running job in one conditional UPDATE (a heartbeat that
    races the job's end never overwrites its final state); True when the job has been asked to
    stop, or is no longer running."""
    asked = session.execute(
        update(PrecomputeJob)
        .where(PrecomputeJob.id == job_id, PrecomputeJob.state == "running")
        .values(stage=stage[:40], fraction=max(0.0, min(1.0, float(fraction))),
                heartbeat_at=utcnow())
        .returning(PrecomputeJob.cancel_requested)
        .execution_options(synchronize_session=False)
    ).scalar_one_or_none()
    return True if asked is None else bool(asked)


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


class WorkerLock:
    """An exclusive lock file: one precompute worker per var/ folder."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._handle: Any = None

    def acquire(self) -> bool:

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

            fcntl.flock(self._handle, fcntl.LOCK_UN)
            self._handle.close()
            self._handle = None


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


def watched_pid_gone(environ: dict[str, str] | None = None) -> bool:
    """Whether the process named by STRIDELAB_WORKER_STOPS_WITH has ended (False when unset)."""
    raw = (os.environ if environ is None else environ).get(STOPS_WITH_ENV, "")
    if not raw.isdigit():
        return False
    try:
        os.kill(int(raw), 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False  # alive, owned by someone else
    return False
