"""Render jobs: pools of persistent Blender workers turning scene specs into raw frames.

* :func:`render_frames` (:mod:`.runner`) — resume, retry, progress, determinism.
* :class:`WorkerProcess`, :func:`worker_command` (:mod:`.worker_process`) — one worker.
* :func:`make_backend` (:mod:`.backends`: the :data:`BACKENDS` registry, the
  :class:`BackendFactory` and :class:`Backend` protocols, :class:`BackendOptions`,
  :class:`PoolRequest`) — ``local`` processes (:mod:`.local_backend`) or a ``ray``
  cluster (:mod:`.ray_backend`, :class:`RayOptions`).
* :class:`FrameJob`, :class:`FrameResult` (:mod:`.records`) — what a backend is given
  and gives back per frame attempt.
"""
from .backends import BACKENDS, Backend, BackendFactory, BackendOptions, PoolRequest, make_backend
from .local_backend import LocalBackend
from .progress import Progress
from .ray_backend import RayBackend, RayOptions
from .records import FrameJob, FrameResult
from .runner import (
    FrameFailure,
    FrameTiming,
    RenderSummary,
    frame_dir_for,
    is_done,
    log_job,
    render_frame,
    render_frames,
    resolve_job_device,
)
from .worker_process import WorkerDied, WorkerProcess, WorkerStartError, worker_command, worker_env

__all__ = [
    "BACKENDS", "Backend", "BackendFactory", "BackendOptions", "PoolRequest", "LocalBackend", "RayBackend", "RayOptions",
    "make_backend", "Progress", "FrameJob", "FrameResult",
    "FrameFailure", "FrameTiming", "RenderSummary", "frame_dir_for", "is_done", "log_job", "render_frame", "render_frames",
    "resolve_job_device", "WorkerDied",
    "WorkerProcess", "WorkerStartError", "worker_command", "worker_env",
]
