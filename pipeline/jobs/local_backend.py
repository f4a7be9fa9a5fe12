"""The ``local`` job backend: worker processes on this machine (:data:`.backends.BACKENDS`)."""
from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Mapping
from typing import Any

from .backends import BackendOptions, FrameFn, NoOptions, PoolRequest, default_threads
from .devices import DeviceChoice, DeviceListing, choose_device, gpu_indices
from .records import FrameJob, FrameResult
from .worker_process import WorkerProcess, check_renderer


class LocalBackend:
    """``workers`` worker processes on this machine, one driver thread each.

    ``make_worker(i) -> WorkerProcess`` builds worker ``i`` (started lazily by its first
    request and restarted the same way after it dies). For a job (:meth:`for_job`) the
    workers share this machine's cores evenly, each pinned to its own CPUs, and on a GPU
    device each renders on its own GPU (round robin)."""

    name = "local"
    options_class = NoOptions

    @staticmethod
    def check_renderer(blender: str | None) -> None:
        """This machine renders: a missing Blender (or bpy) is one line before planning."""
        check_renderer(blender)

    @staticmethod
    def choose_device(device: str, probe: Callable[[], DeviceListing]) -> DeviceChoice:
        """What this machine's Cycles reports decides (a second or two to ask)."""
        return choose_device(device, probe())

    @classmethod
    def for_job(cls, request: PoolRequest, frame_fn: FrameFn,
                options: BackendOptions | Mapping[str, Any] | None = None) -> LocalBackend:
        NoOptions.parse(options)  # none to take: a stray one is an error, not ignored
        n = request.size
        threads = default_threads(n) if request.threads is None else request.threads
        return cls(n, request.worker_factory(threads, pin_workers=n, gpus=gpu_indices(request.device, n)), frame_fn)

    def __init__(self, workers: int, make_worker: Callable[[int], WorkerProcess], frame_fn: FrameFn) -> None:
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
