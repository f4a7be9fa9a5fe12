"""The ``local`` job backend: worker processes on this machine (:data:`.backends.BACKENDS`)."""
from __future__ import annotations

import queue
import threading
from collections.abc import Callable

from .records import FrameJob, FrameResult
from .worker_process import WorkerProcess


class LocalBackend:
    """``workers`` worker processes on this machine, one driver thread each.

    ``make_worker(i) -> WorkerProcess`` builds worker ``i`` (started lazily by its first
    request and restarted the same way after it dies)."""

    name = "local"

    def __init__(self, workers: int, make_worker: Callable[[int], WorkerProcess],
                 frame_fn: Callable[[WorkerProcess, FrameJob], FrameResult]) -> None:
        self.workers = max(1, int(workers))
        self.make_worker, self.frame_fn = make_worker, frame_fn
        self._jobs: queue.Queue[FrameJob | None] = queue.Queue()
        self._results: queue.Queue[tuple[FrameJob, FrameResult]] = queue.Queue()
        self._threads: list[threading.Thread] = []
        self.rss: list[tuple[int, int, float]] = []  # (worker index, served, rss_mb) per answered frame

    def start(self) -> None:
        for i in range(self.workers):
            t = threading.Thread(target=self._loop, args=(i,), daemon=True)
            t.start()
            self._threads.append(t)

    def _loop(self, i: int) -> None:
        worker = self.make_worker(i)
        try:
            while True:
                job = self._jobs.get()
                if job is None:
                    return
                try:
                    result = self.frame_fn(worker, job)
                except BaseException as e:
                    result = FrameResult(job.key, False, error=f"{type(e).__name__}: {e}")
                result.worker = i
                self._results.put((job, result))
        finally:
            worker.close()

    def submit(self, job: FrameJob) -> None:
        self._jobs.put(job)

    def next_result(self) -> tuple[FrameJob, FrameResult]:
        return self._results.get()

    def close(self) -> None:
        while True:  # cancel what was not started (the driver stopped early)
            try:
                self._jobs.get_nowait()
            except queue.Empty:
                break
        for _ in self._threads:
            self._jobs.put(None)
        for t in self._threads:
            t.join()
