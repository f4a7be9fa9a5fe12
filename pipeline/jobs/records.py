"""What travels between the job driver (:mod:`.runner`) and a backend (:mod:`.backends`):
one :class:`FrameJob` in, one :class:`FrameResult` out per attempt.

Below both modules (it imports neither), so backends can build results of their own (a
worker thread that raised, a Ray actor that died) without importing the runner.
"""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class FrameJob:
    """One frame to render: its spec dict, key, final folder, attempt number (0-based)
    and ``group``: the jobs a backend hands to one worker in a row (:mod:`.affinity`;
    ``""``: a group of its own)."""

    spec: dict
    key: str
    frame_dir: str
    tmp_root: str
    attempt: int = 0
    group: str = ""


@dataclass
class FrameResult:
    """Outcome of one attempt. ``meta``: the frame's meta (timings) when ``ok``;
    ``died``: the worker process died during the attempt; ``unusable_renderer``: the
    worker refused to start on this Blender (too old), so no frame can render."""

    key: str
    ok: bool
    error: str | None = None
    meta: dict = field(default_factory=dict)
    rss_mb: float = 0.0
    peak_rss_mb: float = 0.0
    seconds: float = 0.0
    died: bool = False
    start_failed: bool = False
    unusable_renderer: bool = False
    worker: int = -1
    served: int = 0
