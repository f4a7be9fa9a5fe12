"""The ``local`` job backend: worker processes on this machine (:data:`.backends.BACKENDS`)."""
from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Mapping
from typing import Any

from .affinity import AffinityQueue
from .backends import BackendOptions, FrameFn, NoOptions, PoolRequest, default_threads
from .devices import DeviceChoice, DeviceListing, choose_device, gpu_indices
from .records import FrameJob, FrameResult
from .worker_process import WorkerProcess, check_renderer


class LocalBackend:
    """``workers`` worker processes on this machine, one driver thread each; a thread
    takes its next job from an :class:`~.affinity.AffinityQueue` (the views of one scene
    go to one worker, in order).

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
        self._jobs = AffinityQueue()
        self._ready = threading.Condition()  # guards ``_jobs`` and ``_closing``
        self._closing = False
        self._results: queue.Queue[tuple[FrameJob, FrameResult]] = queue.Queue()
        self._threads: list[threading.Thread] = []
        self.rss: list[tuple[int, int, float]] = []  # (worker index, served, rss_mb) per answered frame

    def start(self) -> None:
        for i in range(self.workers):
            t = threading.Thread(target=self._loop, args=(i,), daemon=True)
            t.start()
            self._threads.append(t)

    def _next_job(self, i: int) -> FrameJob | None:
        """Worker ``i``'s next job (waits for one); ``None`` once the pool closes."""
        with self._ready:
            while not self._closing:
                job = self._jobs.take(i)
                if job is not None:
                    return job
                self._ready.wait()
        return None

    def _loop(self, i: int) -> None:
        worker = self.make_worker(i)
        try:
            while True:
                job = self._next_job(i)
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
        with self._ready:
            self._jobs.put(job)
            self._ready.notify_all()

    def next_result(self) -> tuple[FrameJob, FrameResult]:
        return self._results.get()

    def close(self) -> None:
        with self._ready:  # cancel what was not started (the driver stopped early)
            self._jobs.clear()
            self._closing = True
            self._ready.notify_all()
        for t in self._threads:
            t.join()
