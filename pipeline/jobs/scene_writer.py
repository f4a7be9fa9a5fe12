"""Write BOP scenes beside the renderers: annotation, sensor depth and PNG/JSON writing
of a scene start as soon as its last frame is rendered, in worker processes, so a job
takes about max(render, write) instead of their sum.

:class:`SceneWriterPool` is handed to :func:`pipeline.jobs.render_frames` as
``on_scene_done``; each finished scene becomes one task that runs the scene writer
(:func:`pipeline.bop.writer.write_scenes`) on a plan holding that scene's specs alone.
Those scene folders get their completion markers, so the final pass (the dataset
writer) skips them and only merges: models,
``camera.json``, targets, ``dataset.json`` and the report. A task that fails loses
nothing: its scene has no marker and the final pass writes it again.

Processes are started with ``spawn`` (the driver holds threads; a forked child could
inherit a held lock).
"""
from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import multiprocessing
import threading
import time
from dataclasses import dataclass, field

from ..core.threads import limit_native_threads

#: Keys of the writer's ``timing_s`` summed over tasks.
TIMING_KEYS = ("reading", "sensor", "annotating", "writing", "images")


@dataclass(frozen=True)
class SceneWriteError:
    """A scene whose early write raised (``error``: ``"<type>: <message>"``); the final
    pass writes it again."""

    scene_id: int
    error: str

    def to_dict(self) -> dict:
        return {"scene_id": self.scene_id, "error": self.error}


@dataclass(frozen=True)
class OverlapReport:
    """What :class:`SceneWriterPool` wrote beside the renderers: ``scenes_written``,
    ``seconds`` (task time summed over scenes, s, rounded to ms), ``timing_s`` (the
    writer's :data:`TIMING_KEYS` summed: seconds, and ``images`` written) and the
    ``errors``. :meth:`to_dict` is the ``overlap`` entry of ``render_summary.json``."""

    scenes_written: int
    seconds: float
    timing_s: dict[str, float] = field(default_factory=dict)
    errors: tuple[SceneWriteError, ...] = ()

    def to_dict(self) -> dict:
        return {"scenes_written": self.scenes_written, "seconds": self.seconds, "timing_s": dict(self.timing_s),
                "errors": [e.to_dict() for e in self.errors]}


def _write_scene_task(writer, plan_part, raw_root: str, out_dir: str, options: dict) -> dict:
    """Body of one task (runs in a pool process): the writer on one scene's plan."""
    t0 = time.perf_counter()
    rep = writer(plan_part, raw_root, out_dir, **options)
    rep["seconds"] = time.perf_counter() - t0
    return rep


class SceneWriterPool:
    """``processes`` writer processes for the scenes of ``plan``.

    ``writer``: the scene writer (:func:`pipeline.bop.writer.write_scenes`; any
    module-level function of its signature: it is pickled by name); ``options``: its
    keyword arguments (``depth_model``, ``depth_profile``...);
    ``split``: only scenes of this split are taken (others are left to the final pass).
    Call :meth:`submit` (``on_scene_done``) per finished scene and :meth:`join` at the
    end; :attr:`written` lists ``(scene_id, seconds since the pool started)`` in
    completion order, :attr:`errors` the :class:`SceneWriteError` s of tasks that raised."""

    def __init__(self, writer, plan, raw_root, out_dir, processes: int = 1, options: dict | None = None):
        self.writer, self.plan = writer, plan
        self.raw_root, self.out_dir = str(raw_root), str(out_dir)
        self.options = dict(options or {})
        self.processes = max(1, int(processes))
        self._scenes = plan.scenes()
        self._pool: cf.ProcessPoolExecutor | None = None
        self._futures: dict[cf.Future, int] = {}
        self._lock = threading.Lock()
        self.t0 = time.perf_counter()
        self.written: list[tuple[int, float]] = []
        self.errors: list[SceneWriteError] = []
        self.timing_s: dict[str, float] = dict.fromkeys(TIMING_KEYS, 0.0)
        self.timing_s["images"] = 0
        self.seconds = 0.0

    def _ensure_pool(self):
        if self._pool is None:
            self._pool = cf.ProcessPoolExecutor(max_workers=self.processes,
                                                mp_context=multiprocessing.get_context("spawn"),
                                                initializer=limit_native_threads)
        return self._pool

    def submit(self, split: str, scene_id: int) -> None:
        """Queue scene ``scene_id`` of ``split`` for writing (returns at once)."""
        if split != self.plan.split or int(scene_id) not in self._scenes:
            return
        # Only this scene's specs travel to the pool process (DR plans hold 40k specs).
        part = dataclasses.replace(self.plan, specs=list(self._scenes[int(scene_id)]), camera_plans={})
        with self._lock:
            try:
                fut = self._ensure_pool().submit(_write_scene_task, self.writer, part, self.raw_root, self.out_dir,
                                                 self.options)
            except cf.process.BrokenProcessPool as e:  # a writer died: the final pass writes the scene
                self.errors.append(SceneWriteError(int(scene_id), f"{type(e).__name__}: {e}"))
                return
            self._futures[fut] = int(scene_id)
        fut.add_done_callback(self._done)

    def _done(self, fut) -> None:
        sid = self._futures[fut]
        try:
            rep = fut.result()
        except BaseException as e:  # the final pass rewrites the scene: nothing is lost
            with self._lock:
                self.errors.append(SceneWriteError(sid, f"{type(e).__name__}: {e}"))
            return
        with self._lock:
            self.written.append((sid, round(time.perf_counter() - self.t0, 3)))
            self.seconds += float(rep["seconds"])  # _write_scene_task's; timing_s: SceneWrites' keys
            for k in TIMING_KEYS:
                self.timing_s[k] += rep["timing_s"][k]

    def join(self) -> OverlapReport:
        """Wait for every queued scene; what was written meanwhile."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        return OverlapReport(scenes_written=len(self.written), seconds=round(self.seconds, 3),
                             timing_s=dict(self.timing_s), errors=tuple(self.errors))

    def close(self) -> None:
        """Stop without waiting for queued scenes (an interrupted job; they stay unmarked)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
