"""One executor for the independent tasks of the precompute (one per level) and the limit search
(one per seed and amplitude): in this process (one worker, no start-up cost), on a spawn process
pool kept for the executor's lifetime (MuJoCo's EGL contexts do not survive fork), or on a Dask
scheduler (`tcp://host:8786`, or a `distributed.Client`).

Tasks are module-level functions of picklable arguments, so where they run never changes a result.
Errors come as the caller's own error class (`error=`), with the same messages everywhere."""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

SPAWN = mp.get_context("spawn")
POLL_S = 0.2
WORKER_DIED = ("workers: a worker process died (out of memory, or the main module lacks an "
               "`if __name__ == '__main__':` guard under spawn)")


def default_workers() -> int:
    return max(1, os.cpu_count() or 1)


class Executor:
    """Runs a module-level function over tasks. A context manager: `close()` ends the pool or
    the Dask client it made (a client passed in stays open)."""

    def __init__(self, *, workers: int | None = None, dask: Any = None,
                 error: type[Exception] = ValueError,
                 initializer: Callable[..., None] | None = None,
                 initargs: tuple[Any, ...] = ()) -> None:
        n = default_workers() if workers is None else workers
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise error(f"workers: a positive integer, got {workers!r}")
        self.workers = n
        self.dask = dask
        self.error = error
        self._initializer = initializer
        self._initargs = initargs
        self._pool: ProcessPoolExecutor | None = None
        self._client: Any = None
        self._own_client = False

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None
        if self._client is not None and self._own_client:
            self._client.close()
        self._client = None

    @property
    def remote(self) -> bool:
        """True when the tasks run on Dask (their files must come back as bytes)."""
        return self.dask is not None

    def runs_here(self, n_tasks: int) -> bool:
        """True when `n_tasks` tasks would run in this process, one after the other."""
        return not self.remote and (self.workers == 1 or n_tasks == 1)

    def client(self) -> Any:
        """The Dask client, connected on first use."""
        if self._client is None:
            try:
                from distributed import Client  # optional: only a Dask run needs it
            except ImportError as exc:
                raise self.error(f"dask: distributed is not installed ({exc})") from None
            if not isinstance(self.dask, str):
                self._client, self._own_client = self.dask, False
                return self._client
            try:
                self._client = Client(self.dask, timeout="20s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise self.error(
                    f"dask: cannot reach the scheduler at {self.dask!r} ({exc})") from None
            self._own_client = True
        return self._client

    def _pool_for(self) -> ProcessPoolExecutor:
        if self._pool is None:
            os.environ.setdefault("MUJOCO_GL", "egl")
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=SPAWN,
                                             initializer=self._initializer,
                                             initargs=self._initargs)
        return self._pool

    def map(self, fn: Callable[[Any], Any], tasks: Sequence[Any]) -> list[Any]:
        """fn over the tasks, results in task order."""
        tasks = list(tasks)
        if not tasks:
            return []
        if self.remote:
            client = self.client()
            return client.gather(client.map(fn, tasks, pure=False))
        if self.runs_here(len(tasks)):
            return [fn(t) for t in tasks]
        try:
            return list(self._pool_for().map(fn, tasks))
        except BrokenProcessPool:
            self._pool = None
            raise self.error(WORKER_DIED) from None

    def completed(self, fn: Callable[[Any], Any], tasks: Sequence[Any],
                  poll: Callable[[], None] | None = None) -> Iterator[Any]:
        """fn over the tasks, each result as soon as it is done; `poll()` runs between results
        (about every 0.2 s), for progress the tasks report meanwhile."""
        tasks = list(tasks)
        poll = poll or (lambda: None)
        if self.remote:
            yield from self._completed_dask(fn, tasks, poll)
        elif self.runs_here(len(tasks)):
            for task in tasks:
                yield fn(task)
        else:
            yield from self._completed_pool(fn, tasks, poll)

    def _completed_pool(self, fn: Callable[[Any], Any], tasks: list[Any],
                        poll: Callable[[], None]) -> Iterator[Any]:
        pool = self._pool_for()
        pending: set[Future[Any]] = {pool.submit(fn, task) for task in tasks}
        try:
            while pending:
                done, pending = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
                poll()
                for future in done:
                    try:
                        result = future.result()
                    except BrokenProcessPool:
                        raise self.error(WORKER_DIED) from None
                    yield result
            poll()
        except BaseException:
            # Interrupted or cancelled: stop the tasks in flight too, not just the queued ones
            # (a level takes minutes at full size). The pool has no public way to do that
            # before Python 3.14's terminate_workers().
            running = list((getattr(pool, "_processes", None) or {}).values())
            pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None
            for process in running:
                process.terminate()
            raise

    def _completed_dask(self, fn: Callable[[Any], Any], tasks: list[Any],
                        poll: Callable[[], None]) -> Iterator[Any]:
        from distributed import as_completed  # optional, as in client()

        client = self.client()
        futures = [client.submit(fn, task, pure=False) for task in tasks]
        finished = as_completed(futures)
        count = 0
        while count < len(futures):
            for future in finished.next_batch(block=False):
                count += 1
                yield future.result()
            poll()
            if count < len(futures):
                time.sleep(POLL_S)
