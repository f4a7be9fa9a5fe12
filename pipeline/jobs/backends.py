"""Where frames are rendered: the extension point of job backends.

A backend runs the same per-frame function (:func:`pipeline.jobs.runner.render_frame`)
on persistent :class:`~.worker_process.WorkerProcess` es. Two protocols say all the
runner and the CLI know of one, so neither ever asks a backend its name:

* :class:`BackendFactory` — the class :data:`BACKENDS` holds: its own options
  (``options_class``, a :class:`BackendOptions` dataclass it parses itself; the
  ``render`` command makes a ``--<backend>-<option>`` flag of each field), what it checks
  before planning (``check_renderer``), how it picks a GPU device (``choose_device``)
  and how it builds its pool for one job from a :class:`PoolRequest` (``for_job``);
* :class:`Backend` — the pool: ``start()``, ``submit(job)``, ``next_result() -> (job,
  FrameResult)``, ``close()``.

Adding a backend is one module holding such a class and one ``BACKENDS.register``
line below. Built in: ``local`` (:mod:`.local_backend`, worker processes on this
machine) and ``ray`` (:mod:`.ray_backend`, a Ray cluster).

Also here: how a job's workers are built (:meth:`PoolRequest.worker_factory`,
:func:`new_worker`) and how local workers share the CPUs (:func:`default_threads`,
:func:`cpu_slice`).
"""
from __future__ import annotations

import dataclasses
import functools
import importlib
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, Self, runtime_checkable

from ..core.errors import InputError
from ..core.registry import Registry
from .devices import DeviceChoice, DeviceListing
from .records import FrameJob, FrameResult
from .worker_process import WorkerProcess, worker_command

#: ``frame_fn(worker, job) -> FrameResult``: what every backend runs per frame attempt.
FrameFn = Callable[[WorkerProcess, FrameJob], FrameResult]


@runtime_checkable
class Backend(Protocol):
    """A pool of workers rendering :class:`FrameJob` s. ``name``: its registry name
    (for people reading logs; the runner never reads it); ``workers``: pool size once
    started; ``rss``: ``[(worker, served, rss MiB)]`` per answered frame (may stay empty)."""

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


@dataclass(frozen=True)
class BackendOptions:
    """Base of a backend's own options: a frozen dataclass whose fields all have
    defaults. Each field's metadata ``help`` (one line), ``metavar`` and ``type`` (how a
    command-line string converts; default ``str``) make its ``--<backend>-<field>`` flag."""

    @classmethod
    def parse(cls, values: BackendOptions | Mapping[str, Any] | None) -> Self:
        """``values`` as these options: an instance of this class passes through; a
        mapping sets the fields it names (``None`` values keep the defaults). Unknown
        names and another backend's options are :class:`InputError` s naming them."""
        if isinstance(values, cls):
            return values
        if isinstance(values, BackendOptions):
            raise InputError(f"backend options {type(values).__name__} given where {cls.__name__} is read")
        given = {k: v for k, v in dict(values or {}).items() if v is not None}
        known = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(given) - set(known))
        if unknown:
            raise InputError(f"unknown backend option {', '.join(unknown)} (known: {', '.join(known) or 'none'})")
        return cls(**given)


@dataclass(frozen=True)
class NoOptions(BackendOptions):
    """The options of a backend that has none."""


@dataclass(frozen=True)
class PoolRequest:
    """What one render job asks of a backend (:meth:`BackendFactory.for_job`).

    ``workers``: the worker count asked for (``None``: the default, one per GPU of the
    chosen device, else 1); ``size``: workers worth starting here (that count, at most one
    per frame); ``frames``: frames to render; ``device``: the chosen
    :class:`~.devices.DeviceChoice`; ``threads``: Cycles threads per worker (``None``: the
    backend's default); ``blender``, ``env``: the workers' Blender binary (``None``: the bpy
    wheel) and environment; ``worker_args``: arguments every worker gets; ``log_dir``:
    worker logs; ``timeout_s``: seconds one request may take."""

    workers: int | None
    size: int
    frames: int
    device: DeviceChoice
    threads: int | None = None
    blender: str | None = None
    env: dict[str, str] = field(default_factory=dict)
    worker_args: tuple[str, ...] = ()
    log_dir: str = "."
    timeout_s: float = 1800.0

    def worker_factory(self, threads: int | None, pin_workers: int = 1,
                       gpus: list[int | None] | None = None) -> Callable[[int], WorkerProcess]:
        """``make_worker(i)`` of this job with ``threads`` Cycles threads per worker
        (``None``: Blender's choice), pinned as :func:`new_worker` says; picklable (a
        cluster backend ships it to its nodes)."""
        command = worker_command(self.blender, threads) + ["--device", self.device.requested, *self.worker_args]
        return functools.partial(new_worker, command=command, env=self.env, log_dir=self.log_dir,
                                 timeout_s=self.timeout_s, pin_workers=pin_workers, gpus=gpus)


class BackendFactory(Protocol):
    """What :data:`BACKENDS` holds: a backend class.

    ``options_class``: its :class:`BackendOptions`; ``check_renderer(blender)``: fail at
    once, before any planning, when this machine must render and cannot (a cluster's
    nodes have their own Blender: nothing to check here); ``choose_device(device,
    probe)``: the :class:`~.devices.DeviceChoice` for a device word other than ``cpu``
    (``probe()`` asks a worker on this machine what Cycles reports);
    ``for_job(request, frame_fn, options)``: the pool of one job, not started
    (``options``: its :class:`BackendOptions`, a mapping of them, or ``None``); the
    constructor ``(workers, make_worker, frame_fn, **options)`` builds a pool directly
    (``make_worker(i) -> WorkerProcess``)."""

    options_class: type[BackendOptions]

    def check_renderer(self, blender: str | None) -> None: ...

    def choose_device(self, device: str, probe: Callable[[], DeviceListing]) -> DeviceChoice: ...

    def for_job(self, request: PoolRequest, frame_fn: FrameFn,
                options: BackendOptions | Mapping[str, Any] | None = None) -> Backend: ...

    def __call__(self, workers: int, make_worker: Callable[[int], WorkerProcess], frame_fn: FrameFn,
                 **options: Any) -> Backend: ...


#: Job backends by name.
BACKENDS: Registry[BackendFactory] = Registry("backend")
BACKENDS.register("local", "pipeline.jobs.local_backend:LocalBackend", "worker processes on this machine")
BACKENDS.register("ray", "pipeline.jobs.ray_backend:RayBackend",
                  "one Ray actor per worker on a Ray cluster (pip install poseforge[cluster]; a shared filesystem)")


def make_backend(name: str, workers: int, make_worker, frame_fn, **options) -> Backend:
    """A backend by name (a key of :data:`BACKENDS`); unknown names and a missing ``ray``
    are :class:`InputError` s."""
    return BACKENDS.load(name)(workers, make_worker, frame_fn, **options)


def new_worker(i: int, command: list, env: dict, log_dir: str, timeout_s: float, pin_workers: int = 1,
               gpus: list | None = None) -> WorkerProcess:
    """Worker ``i`` running ``command``; with ``pin_workers`` > 1 local workers it is
    pinned to its own CPUs (:func:`cpu_slice`); with ``gpus`` (one GPU index per worker)
    it renders on GPU ``gpus[i]`` alone."""
    if gpus and gpus[i] is not None:
        command = list(command) + ["--gpu-index", str(int(gpus[i]))]
    return WorkerProcess(command, Path(log_dir) / f"worker-{i}.log", env=env, timeout_s=timeout_s,
                         cpus=cpu_slice(i, pin_workers))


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
