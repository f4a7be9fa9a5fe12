"""The ``ray`` job backend: one Ray actor per worker (:data:`.backends.BACKENDS`)."""
from __future__ import annotations

import sys
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from .affinity import AffinityQueue
from .backends import BackendOptions, FrameFn, PoolRequest, import_ray
from .devices import DeviceChoice, DeviceListing, is_gpu_request, normalize_device
from .records import FrameResult
from .worker_process import WorkerProcess

#: How long ``start`` waits for every Ray worker to come up (Blender start-up, placement).
READY_TIMEOUT_S = 120.0
#: Actors of one worker that may die in a row before being up (a node going down) before
#: the next one takes jobs anyway.
ACTOR_START_TRIES = 3


@dataclass(frozen=True)
class RayOptions(BackendOptions):
    """``--backend ray`` options (flags ``--ray-address``, ``--ray-num-cpus``,
    ``--ray-num-gpus``): see :class:`RayBackend`."""

    address: str | None = field(default=None, metadata={
        "help": "Ray cluster address (default: ray.init()'s)", "metavar": "ADDR"})
    num_cpus: float | None = field(default=None, metadata={
        "help": "CPUs Ray reserves per worker (Ray's default 1)", "metavar": "N", "type": float})
    num_gpus: float | None = field(default=None, metadata={
        "help": "GPUs Ray reserves per worker (default: 1 on a GPU device, else 0)", "metavar": "N", "type": float})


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
    ``workers`` 0: one worker per GPU of the cluster (at most ``max_workers``). Jobs
    wait in an :class:`~.affinity.AffinityQueue`: the views of one scene go to one actor,
    in order; an actor that is lost gives its scenes back. Actors the cluster has no
    room for at start take jobs only once they are up."""

    name = "ray"
    options_class = RayOptions

    @staticmethod
    def check_renderer(blender: str | None) -> None:
        """Nothing to check here: the cluster's nodes have their own Blender (this machine may not)."""

    @staticmethod
    def choose_device(device: str, probe: Callable[[], DeviceListing]) -> DeviceChoice:
        """Each node decides for itself (the scheduler hands its GPUs to the actors), so
        the driver probes nothing and only records the request."""
        return DeviceChoice(device, "ray-node", warning=None)

    @classmethod
    def for_job(cls, request: PoolRequest, frame_fn: FrameFn,
                options: BackendOptions | Mapping[str, Any] | None = None) -> RayBackend:
        """The job's actors; threads are left to Blender on each node unless asked; with no
        worker count on a GPU device, one worker per GPU of the cluster (decided once Ray is
        up, at most one per frame)."""
        opts = RayOptions.parse(options)
        workers = 0 if request.workers is None and request.device.requested != "cpu" else request.size
        return cls(workers, request.worker_factory(request.threads), frame_fn, address=opts.address,
                   num_cpus=opts.num_cpus, num_gpus=opts.num_gpus, device=request.device.requested,
                   max_workers=request.frames)

    def __init__(self, workers: int, make_worker, frame_fn, address: str | None = None,
                 num_cpus: float | None = None, ray=None, num_gpus: float | None = None,
                 device: str = "auto", max_workers: int | None = None):
        self.ray = ray or import_ray()
        self.workers = max(0, int(workers))
        self.make_worker, self.frame_fn, self.address = make_worker, frame_fn, address
        self.num_cpus, self.num_gpus, self.device, self.max_workers = num_cpus, num_gpus, device, max_workers
        self._pending = AffinityQueue()
        self._idle: list = []
        self._inflight: dict = {}
        self._unplaced: dict = {}  # ready ref → (i, actor): actors not up yet
        self._start_failures: Counter[int] = Counter()  # worker → its actors that died before up, in a row
        self.rss: list[tuple[int, int, float]] = []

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
        if not self.ray.is_initialized():
            self.ray.init(address=self.address) if self.address else self.ray.init()
        word = normalize_device(self.device)
        if self.num_gpus is None:
            self.num_gpus = 1.0 if is_gpu_request(word) or (word == "auto" and self._cluster_gpus() > 0) else 0.0
        if self.workers == 0:  # one per GPU of the cluster (CPU devices: one)
            gpus = int(self._cluster_gpus() // self.num_gpus) if self.num_gpus else 1
            self.workers = max(1, min(gpus, self.max_workers or gpus))
        self._wait_ready([(i, self._new_actor(i)) for i in range(self.workers)])

    def _wait_ready(self, actors: list):
        """Wait (bounded) until every actor of ``actors`` ``[(i, actor)]`` is up: one that
        cannot start fails the job now, not after its first frame, and the first frames
        are not all taken by the node that started fastest. Actors the cluster has no room
        for yet are reported and the job goes on with those that started; they take jobs
        (claim scenes) only once up (:meth:`next_result`)."""
        refs = {actor.ready.remote(): (i, actor) for i, actor in actors}
        ready, waiting = self.ray.wait(list(refs), num_returns=len(refs), timeout=READY_TIMEOUT_S)
        self.ray.get(ready)  # a worker that failed to start raises here, naming its error
        self._idle = [refs[r] for r in ready]
        self._unplaced = {r: refs[r] for r in waiting}
        if waiting:
            print(f"poseforge: {len(waiting)} of {len(refs)} Ray workers not placed after "
                  f"{READY_TIMEOUT_S:.0f} s (cluster resources?); rendering with the others meanwhile",
                  file=sys.stderr, flush=True)

    def _dispatch(self):
        idle = []
        for i, actor in self._idle:
            job = self._pending.take(i)
            if job is None:  # nothing this actor may take (the scenes left are others')
                idle.append((i, actor))
            else:
                self._inflight[actor.render.remote(job)] = (job, i, actor)
        self._idle = idle

    def submit(self, job):
        self._pending.put(job)
        self._dispatch()

    def _actor_up(self, ref) -> None:
        """An unplaced actor's ``ready`` call finished: the actor takes jobs from now on;
        if it died instead (placed on a node that was going down), a new one is made, up
        to :data:`ACTOR_START_TRIES` times in a row; then it takes jobs anyway, and they
        fail as a lost actor's do."""
        i, actor = self._unplaced.pop(ref)
        try:
            self.ray.get(ref)
        except Exception:
            self._start_failures[i] += 1
            if self._start_failures[i] < ACTOR_START_TRIES:
                actor = self._new_actor(i)
                self._unplaced[actor.ready.remote()] = (i, actor)
                return
        else:
            self._start_failures[i] = 0
        self._idle.append((i, actor))
        self._dispatch()

    def next_result(self):
        while True:
            ready, _ = self.ray.wait(list(self._inflight) + list(self._unplaced), num_returns=1)
            ref = ready[0]
            if ref in self._unplaced:
                self._actor_up(ref)
                continue
            job, i, actor = self._inflight.pop(ref)
            try:
                result = self.ray.get(ref)
            except Exception as e:
                result = FrameResult(job.key, False, error=f"ray actor failed: {type(e).__name__}: {e}", died=True)
                # Its scenes are claimed afresh (the new actor builds them again anyway). The
                # new actor takes a job at once, before the lost frame comes back as a retry:
                # just after a node died it may be placed there too and lose its first job.
                self._pending.release(i)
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
        for _, actor in self._unplaced.values():  # (a call would wait for its placement)
            try:
                self.ray.kill(actor)
            except Exception:
                pass


class _RayFrameActor:
    """Body of a Ray actor: one persistent worker process on the actor's node."""

    def __init__(self, i, make_worker, frame_fn) -> None:
        self.worker: WorkerProcess = make_worker(i)
        self.frame_fn = frame_fn

    def ready(self) -> bool:
        return True

    def render(self, job):
        return self.frame_fn(self.worker, job)

    def close(self):
        self.worker.close()
        return True
