"""Where frames are rendered: a pool of local worker processes, or a Ray cluster.

Both backends run the same per-frame function (:func:`pipeline.jobs.runner.render_frame`)
on a persistent :class:`WorkerProcess` and expose the same three calls to the job
driver: ``submit(job)``, ``next_result() -> (job, FrameResult)``, ``close()``.
"""
from __future__ import annotations

import importlib
import os
import queue
import threading
from collections import deque

from ..errors import InputError
from .worker_process import WorkerProcess

BACKENDS = ("local", "ray")


def default_threads(workers: int) -> int:
    """Cycles threads per local worker: the cores shared evenly (at least 1)."""
    return max(1, len(available_cpus()) // max(1, int(workers)))


def available_cpus() -> list:
    """The CPUs this process may run on (its affinity mask where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return sorted(os.sched_getaffinity(0))
    return list(range(os.cpu_count() or 1))


def cpu_slice(i: int, workers: int, cpus: list | None = None) -> set | None:
    """The CPUs local worker ``i`` of ``workers`` is pinned to: disjoint, contiguous,
    near-equal slices; ``None`` (no pinning) for a single worker, where affinity cannot
    be set, or with fewer CPUs than workers.

    Why pin: Blender's task scheduler keeps a thread per CPU of its affinity mask and
    spins it while Cycles renders with fewer threads, so unpinned workers steal each
    other's cores (measured: 2 workers on 2 cores rendered 0.74x as fast as 1; pinned,
    each renders at full single-core speed)."""
    cpus = available_cpus() if cpus is None else list(cpus)
    if workers <= 1 or len(cpus) < workers or not hasattr(os, "sched_setaffinity"):
        return None
    bounds = [round(k * len(cpus) / workers) for k in range(workers + 1)]
    return set(cpus[bounds[i]:bounds[i + 1]])


class LocalBackend:
    """``workers`` worker processes on this machine, one driver thread each.

    ``make_worker(i) -> WorkerProcess`` builds worker ``i`` (started lazily by its first
    request and restarted the same way after it dies)."""

    name = "local"

    def __init__(self, workers: int, make_worker, frame_fn):
        self.workers = max(1, int(workers))
        self.make_worker, self.frame_fn = make_worker, frame_fn
        self._jobs: queue.Queue = queue.Queue()
        self._results: queue.Queue = queue.Queue()
        self._threads = []
        self.rss = []  # (worker index, served, rss_mb) per answered frame

    def start(self):
        for i in range(self.workers):
            t = threading.Thread(target=self._loop, args=(i,), daemon=True)
            t.start()
            self._threads.append(t)

    def _loop(self, i):
        worker = self.make_worker(i)
        try:
            while True:
                job = self._jobs.get()
                if job is None:
                    return
                try:
                    result = self.frame_fn(worker, job)
                except BaseException as e:
                    from .runner import FrameResult

                    result = FrameResult(job.key, False, error=f"{type(e).__name__}: {e}")
                result.worker = i
                self._results.put((job, result))
        finally:
            worker.close()

    def submit(self, job):
        self._jobs.put(job)

    def next_result(self):
        return self._results.get()

    def close(self):
        while True:  # cancel what was not started (the driver stopped early)
            try:
                self._jobs.get_nowait()
            except queue.Empty:
                break
        for _ in self._threads:
            self._jobs.put(None)
        for t in self._threads:
            t.join()


def import_ray():
    """The ``ray`` module, or an :class:`InputError` saying how to get it."""
    try:
        return importlib.import_module("ray")
    except ImportError:
        raise InputError("--backend ray needs the 'ray' package, which is not installed "
                         "(pip install 'poseforge[cluster]', then start or join a cluster with `ray start`)") from None


class RayBackend:
    """One Ray actor per worker, each holding a persistent :class:`WorkerProcess` on its
    node. Frame folders must be on a filesystem every node sees (the output folder is
    passed as a path) and every node must have this Python environment at the same path
    (the workers run ``sys.executable``, or ``--blender PATH``). ``address``: a Ray
    cluster address (``None``: ``ray.init()``'s default — an existing cluster or a local
    one); ``num_cpus``: CPUs Ray reserves per actor (so actors do not crowd one node);
    ``num_gpus``: GPUs per actor (default: 1 for a GPU ``device``; for ``auto`` 1 when
    the cluster has GPUs, else 0) — Ray then places at most one worker per GPU on a node
    and sets ``CUDA_VISIBLE_DEVICES`` for it, which the worker process inherits;
    ``workers`` 0: one worker per GPU of the cluster (at most ``max_workers``)."""

    name = "ray"

    def __init__(self, workers: int, make_worker, frame_fn, address: str | None = None,
                 num_cpus: float | None = None, ray=None, num_gpus: float | None = None,
                 device: str = "cpu", max_workers: int | None = None):
        self.ray = ray or import_ray()
        self.workers = max(0, int(workers))
        self.make_worker, self.frame_fn, self.address = make_worker, frame_fn, address
        self.num_cpus, self.num_gpus, self.device, self.max_workers = num_cpus, num_gpus, device, max_workers
        self._pending: deque = deque()
        self._idle: list = []
        self._inflight: dict = {}
        self.rss = []

    def _new_actor(self, i):
        actor_cls = self.ray.remote(_RayFrameActor)
        options = {}
        if self.num_cpus:
            options["num_cpus"] = float(self.num_cpus)
        if self.num_gpus:
            options["num_gpus"] = float(self.num_gpus)
        if options:
            actor_cls = actor_cls.options(**options)
        return actor_cls.remote(i, self.make_worker, self.frame_fn)

    def _cluster_gpus(self) -> float:
        try:
            return float(self.ray.cluster_resources().get("GPU", 0.0))
        except Exception:
            return 0.0

    def start(self):
        from .devices import is_gpu_request, normalize_device

        if not self.ray.is_initialized():
            self.ray.init(address=self.address) if self.address else self.ray.init()
        word = normalize_device(self.device)
        if self.num_gpus is None:
            self.num_gpus = 1.0 if is_gpu_request(word) or (word == "auto" and self._cluster_gpus() > 0) else 0.0
        if self.workers == 0:  # one per GPU of the cluster (CPU devices: one)
            gpus = int(self._cluster_gpus() // self.num_gpus) if self.num_gpus else 1
            self.workers = max(1, min(gpus, self.max_workers or gpus))
        self._idle = [(i, self._new_actor(i)) for i in range(self.workers)]

    def _dispatch(self):
        while self._pending and self._idle:
            job = self._pending.popleft()
            i, actor = self._idle.pop()
            self._inflight[actor.render.remote(job)] = (job, i, actor)

    def submit(self, job):
        self._pending.append(job)
        self._dispatch()

    def next_result(self):
        from .runner import FrameResult

        ready, _ = self.ray.wait(list(self._inflight), num_returns=1)
        ref = ready[0]
        job, i, actor = self._inflight.pop(ref)
        try:
            result = self.ray.get(ref)
        except Exception as e:
            result = FrameResult(job.key, False, error=f"ray actor failed: {type(e).__name__}: {e}", died=True)
            actor = self._new_actor(i)
        result.worker = i
        self._idle.append((i, actor))
        self._dispatch()
        return job, result

    def close(self):
        for _, actor in self._idle:
            try:
                self.ray.get(actor.close.remote())
            except Exception:
                pass


class _RayFrameActor:
    """Body of a Ray actor: one persistent worker process on the actor's node."""

    def __init__(self, i, make_worker, frame_fn):
        self.worker: WorkerProcess = make_worker(i)
        self.frame_fn = frame_fn

    def render(self, job):
        return self.frame_fn(self.worker, job)

    def close(self):
        self.worker.close()
        return True


def make_backend(name: str, workers: int, make_worker, frame_fn, **options):
    """A backend by name (``local`` | ``ray``); unknown names and a missing ``ray`` are
    :class:`InputError` s."""
    if name == "local":
        return LocalBackend(workers, make_worker, frame_fn)
    if name == "ray":
        return RayBackend(workers, make_worker, frame_fn, **options)
    raise InputError(f"unknown backend {name!r} (known: {', '.join(BACKENDS)})")
