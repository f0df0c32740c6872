"""The precompute_jobs queue and its worker: validation, claiming, progress, cancel, stale
workers, the lock, a real job end to end and a detached worker."""

from __future__ import annotations

import os
import signal
import threading
import time
from datetime import timedelta
from pathlib import Path

import pytest
from sqlalchemy import select

from app import jobs, worker
from app.db import utcnow
from app.models.jobs import PrecomputeJob
from simulation.core.paths import mocap_dir

CLIP = mocap_dir() / "09_01.bvh"
# Two levels of 1 s at 160x120: the loop of 09_01 starts at phase 0.78, so 1 s holds one full
# gait cycle, enough for its scale table.
SMALL = {"mocap": str(CLIP), "noise": "in_phase_sine", "seed": 1, "levels": 2,
         "duration_s": 1.0, "fps": 30, "width": 160, "height": 120, "limit": 0.4, "workers": 1}

needs_clip = pytest.mark.skipif(not CLIP.is_file(), reason="the shared clips are not there")


def _in_session(session_factory, action):
    with session_factory() as session:
        result = action(session)
        session.commit()
        return result


def _state(session_factory, job_id: int) -> PrecomputeJob:
    with session_factory() as session:
        return session.get(PrecomputeJob, job_id)


@needs_clip
def test_enqueue_validates_and_queues(session_factory):
    with session_factory() as session:
        with pytest.raises(jobs.JobError, match="noise"):
            jobs.enqueue(session, {**SMALL, "noise": "pink"})
        with pytest.raises(jobs.JobError, match="colour"):
            jobs.enqueue(session, {**SMALL, "colour": "red"})
        with pytest.raises(jobs.JobError, match="workers"):
            jobs.enqueue(session, {**SMALL, "workers": 0})
        assert session.scalars(select(PrecomputeJob)).all() == []
        job = jobs.enqueue(session, SMALL)
        session.commit()
        assert job.state == "queued" and job.args["levels"] == 2 and not job.cancel_requested


@needs_clip
def test_claim_takes_the_oldest_once(session_factory):
    ids = _in_session(session_factory, lambda s: [jobs.enqueue(s, SMALL).id for _ in range(2)])
    first = _in_session(session_factory, lambda s: jobs.claim_next(s, 111))
    second = _in_session(session_factory, lambda s: jobs.claim_next(s, 222))
    assert (first.id, second.id) == tuple(ids)
    assert first.state == "running" and first.worker_pid == 111 and first.heartbeat_at
    assert _in_session(session_factory, lambda s: jobs.claim_next(s, 333)) is None


@needs_clip
def test_cancel_queued_at_once_and_running_at_the_next_heartbeat(session_factory):
    queued, running = _in_session(session_factory,
                                  lambda s: [jobs.enqueue(s, SMALL).id for _ in range(2)])
    _in_session(session_factory, lambda s: jobs.cancel(s, queued))
    assert _state(session_factory, queued).state == "cancelled"
    claimed = _in_session(session_factory, lambda s: jobs.claim_next(s, 1))
    assert claimed.id == running
    assert _in_session(session_factory, lambda s: jobs.heartbeat(s, running, "rendering", 0.5)) \
        is False
    _in_session(session_factory, lambda s: jobs.cancel(s, running))
    assert _in_session(session_factory, lambda s: jobs.heartbeat(s, running, "rendering", 0.6))
    row = _state(session_factory, running)
    assert row.state == "running" and row.stage == "rendering" and row.fraction == 0.6
    with session_factory() as session, pytest.raises(jobs.JobError, match="no such job"):
        jobs.cancel(session, 9999)


@needs_clip
def test_a_job_whose_worker_died_is_failed(session_factory):
    job_id = _in_session(session_factory, lambda s: jobs.enqueue(s, SMALL).id)
    _in_session(session_factory, lambda s: jobs.claim_next(s, 4242))
    assert _in_session(session_factory, jobs.reap_stale) == 0

    def age(session):
        session.get(PrecomputeJob, job_id).heartbeat_at = utcnow() - timedelta(minutes=5)

    _in_session(session_factory, age)
    assert _in_session(session_factory, jobs.reap_stale) == 1
    row = _state(session_factory, job_id)
    assert row.state == "failed" and "4242" in row.error


def test_only_one_worker_holds_the_lock(settings):
    lock = jobs.WorkerLock(Path(settings.var_dir) / jobs.LOCK_NAME)
    assert lock.acquire()
    try:
        assert jobs.worker_running(settings)
        assert worker.run_worker(settings, once=True) == -1
    finally:
        lock.release()
    assert not jobs.worker_running(settings)
    assert worker.run_worker(settings, once=True) == 0


@needs_clip
def test_worker_runs_a_job_to_an_imported_set(settings, session_factory, tmp_path):
    from app.models import StimulusSet
    from simulation.core.manifest import verify_set

    job_id = _in_session(session_factory, lambda s: jobs.enqueue(s, SMALL).id)
    garbage = tmp_path / "garbage.bvh"
    garbage.write_text("HIERARCHY\nnot a skeleton\n")
    bad_args = {**SMALL, "mocap": str(garbage)}
    bad = _in_session(session_factory, lambda s: jobs.enqueue(s, bad_args).id)
    assert worker.run_worker(settings, once=True, heartbeat_s=0.2) == 2
    row = _state(session_factory, job_id)
    assert row.state == "done" and row.fraction == 1.0 and row.error == ""
    assert row.set_id and row.started_at and row.finished_at
    verify_set(Path(settings.media_dir) / row.set_id)
    with session_factory() as session:
        assert session.get(StimulusSet, row.set_id).n_levels == 2
    failed = _state(session_factory, bad)
    assert failed.state == "failed" and "garbage.bvh" in failed.error


@needs_clip
def test_cancelling_a_running_job_stops_it_and_leaves_no_set(settings, session_factory):
    job_id = _in_session(session_factory, lambda s: jobs.enqueue(s, {**SMALL, "levels": 4}).id)
    stop = threading.Event()
    thread = threading.Thread(target=worker.run_worker, args=(settings,),
                              kwargs={"poll_s": 0.1, "stop": stop, "heartbeat_s": 0.1})
    thread.start()
    try:
        deadline = time.monotonic() + 60
        while _state(session_factory, job_id).stage not in ("rendering", "encoding"):
            assert time.monotonic() < deadline, "the job never started rendering"
            time.sleep(0.05)
        _in_session(session_factory, lambda s: jobs.cancel(s, job_id))
        while _state(session_factory, job_id).state == "running":
            assert time.monotonic() < deadline, "the job was not cancelled"
            time.sleep(0.05)
    finally:
        stop.set()
        thread.join(timeout=60)
    row = _state(session_factory, job_id)
    assert row.state == "cancelled" and row.set_id is None
    media = Path(settings.media_dir)
    assert not media.exists() or list(media.iterdir()) == []


@needs_clip
def test_detached_worker_outlives_its_caller_and_stops_cleanly(settings, session_factory):
    job_id = _in_session(session_factory, lambda s: jobs.enqueue(s, {**SMALL, "levels": 4}).id)
    pid = jobs.start_detached_worker(settings)
    assert pid is not None
    log = Path(settings.var_dir) / jobs.LOG_NAME

    def log_tail() -> str:
        return log.read_text(errors="replace")[-3000:] if log.is_file() else "(no log)"

    reaped = None
    try:
        deadline = time.monotonic() + 120
        while not jobs.worker_running(settings):
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                reaped = status
            assert not done, f"the worker exited ({status}) before taking its lock: {log_tail()}"
            assert time.monotonic() < deadline, f"the worker did not start: {log_tail()}"
            time.sleep(0.1)
        assert jobs.start_detached_worker(settings) is None
        assert os.getsid(pid) == pid, "it leads its own session, so it survives the web process"
        while _state(session_factory, job_id).stage not in ("rendering", "encoding"):
            assert time.monotonic() < deadline, "the job never started rendering"
            time.sleep(0.1)
    finally:
        if reaped is None:
            os.kill(pid, signal.SIGTERM)
            _, status = os.waitpid(pid, 0)
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0, log_tail()
    row = _state(session_factory, job_id)
    assert row.state == "failed" and "stopped" in row.error
    media = Path(settings.media_dir)
    assert not media.exists() or list(media.iterdir()) == [], "no half-built set is left"


def test_a_worker_stops_with_the_process_it_follows(settings, monkeypatch) -> None:  # noqa: ANN001
    import subprocess
    import sys

    assert not jobs.watched_pid_gone({})
    assert not jobs.watched_pid_gone({jobs.STOPS_WITH_ENV: str(os.getpid())})
    server = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(2)"])
    monkeypatch.setenv(jobs.STOPS_WITH_ENV, str(server.pid))
    pid = jobs.start_detached_worker(settings)
    assert pid is not None
    deadline = time.monotonic() + 60
    while not jobs.worker_running(settings):
        assert time.monotonic() < deadline, "the worker did not start"
        time.sleep(0.1)
    server.wait()  # the "server" ends (and is reaped, so its pid is gone)
    assert jobs.watched_pid_gone({jobs.STOPS_WITH_ENV: str(server.pid)})
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGTERM)
            os.waitpid(pid, 0)
            raise AssertionError("the worker outlived the process it follows")
        time.sleep(0.1)
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0
    assert not jobs.worker_running(settings)
