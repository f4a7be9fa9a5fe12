"""Where frames are rendered: the extension point of job backends.

A backend runs the same per-frame function (:func:`pipeline.jobs.runner.render_frame`)
on persistent :class:`~.worker_process.WorkerProcess` es and follows :class:`Backend`:
``start()``, ``submit(job)``, ``next_result() -> (job, FrameResult)``, ``close()``.
Backends register in :data:`BACKENDS` (a :class:`pipeline.registry.Registry`); adding
one is a module with a class whose constructor follows :class:`BackendFactory` and one
``BACKENDS.register`` line below. Built in: ``local`` (:mod:`.local_backend`, worker
processes on this machine) and ``ray`` (:mod:`.ray_backend`, a Ray cluster).

Also here: how local workers share the CPUs (:func:`default_threads`, :func:`cpu_slice`).
"""
from __future__ import annotations

import importlib
import os
from collections.abc import Callable
from typing import Protocol, runtime_checkable

from ..errors import InputError
from ..registry import Registry
from .records import FrameJob, FrameResult
from .worker_process import WorkerProcess


@runtime_checkable
class Backend(Protocol):
    """A pool of workers rendering :class:`FrameJob` s. ``name``: its registry name;
    ``workers``: pool size once started; ``rss``: ``[(worker, served, rss MiB)]`` per
    answered frame (may stay empty)."""

    name: str
    workers: int
    rss: list[tuple[int, int, float]]

    def start(self) -> None:
        """Bring the pool up (workers themselves may start lazily on their first job)."""

    def submit(self, job: FrameJob) -> None:
        """Queue one job; never blocks on rendering."""

    def next_result(self) -> tuple[FrameJob, FrameResult]:
        """Block until one submitted job has finished; its job and result (failures are
        results with ``ok=False``, never raised)."""

    def close(self) -> None:
        """Stop the workers; jobs not started are dropped (the driver stopped early)."""


class BackendFactory(Protocol):
    """What :data:`BACKENDS` holds (a backend class): ``make_worker(i) -> WorkerProcess``
    builds worker ``i``; ``frame_fn(worker, job) -> FrameResult`` renders one job;
    ``options``: backend-specific keywords (``--backend-option`` style)."""

    def __call__(self, workers: int, make_worker: Callable[[int], WorkerProcess],
                 frame_fn: Callable[[WorkerProcess, FrameJob], FrameResult], **options) -> Backend: ...


#: Job backends by name.
BACKENDS: Registry[BackendFactory] = Registry("backend")
BACKENDS.register("local", "pipeline.jobs.local_backend:LocalBackend", "worker processes on this machine")
BACKENDS.register("ray", "pipeline.jobs.ray_backend:RayBackend", "one Ray actor per worker on a Ray cluster")


def make_backend(name: str, workers: int, make_worker, frame_fn, **options) -> Backend:
    """A backend by name (a key of :data:`BACKENDS`); unknown names and a missing ``ray``
    are :class:`InputError` s."""
    return BACKENDS.load(name)(workers, make_worker, frame_fn, **options)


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


def import_ray():
    """The ``ray`` module, or an :class:`InputError` saying how to get it."""
    try:
        return importlib.import_module("ray")
    except ImportError:
        raise InputError("--backend ray needs the 'ray' package, which is not installed "
                         "(pip install 'poseforge[cluster]', then start or join a cluster with `ray start`)") from None
