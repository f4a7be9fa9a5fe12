"""Render jobs: pools of persistent Blender workers turning scene specs into raw frames.

* :func:`render_frames` (:mod:`.runner`) — resume, retry, progress, determinism.
* :class:`WorkerProcess`, :func:`worker_command` (:mod:`.worker_process`) — one worker.
* :func:`make_backend` (:mod:`.backends`) — ``local`` processes or a ``ray`` cluster.
"""
from .backends import BACKENDS, LocalBackend, RayBackend, make_backend
from .progress import Progress
from .runner import (
    FrameJob,
    FrameResult,
    RenderSummary,
    frame_dir_for,
    is_done,
    render_frame,
    render_frames,
)
from .worker_process import WorkerDied, WorkerProcess, WorkerStartError, worker_command, worker_env

__all__ = [
    "BACKENDS", "LocalBackend", "RayBackend", "make_backend", "Progress", "FrameJob", "FrameResult",
    "RenderSummary", "frame_dir_for", "is_done", "render_frame", "render_frames", "WorkerDied",
    "WorkerProcess", "WorkerStartError", "worker_command", "worker_env",
]
