"""The render job: scene specs in, complete raw frame folders out.

``render_frames(specs, raw_root, ...)`` renders each spec into
``raw_root/<split>/<scene:06d>/<im:06d>/`` (the spec's key) with persistent Blender
workers, and guarantees:

* **resume** — a frame whose ``meta.json`` exists *and* whose ``spec.json`` equals the
  spec asked for is skipped (a stale frame from another spec is re-rendered);
* **no half-written frame** — each frame is rendered into ``raw_root/.tmp/`` and the
  finished folder renamed into place (one ``rename``), so readers see all or nothing;
* **retry** — a frame that fails is retried once (``retries``), then recorded in the
  summary and the job goes on; a worker that dies is restarted by its next request;
  workers that cannot start at all (a broken install) stop the job with a
  :class:`PoseforgeError` after :data:`MAX_START_FAILURES` tries;
* **determinism** — every seed is in the spec, so results do not depend on the worker
  count or on the order frames finish in (the summary is sorted by key);
* **device** — ``device`` (:mod:`.devices`) picks the Cycles backend; with a GPU the
  local pool holds one worker per GPU, each pinned to its own (``--gpu-index``), and
  ``auto`` (the default) without a GPU falls back to the CPU with one warning line in
  ``.logs/job.log`` and in the summary (a caller rendering in several jobs resolves the
  device once with :func:`resolve_job_device` and passes the choice, so the line is not
  repeated per job); ground truth never depends on the device;
* **scene affinity** — the views of one scene (specs with the same static content:
  :func:`~pipeline.scene.scene_spec.static_content_key`) go to one worker, in order, so
  its executor builds the scene once; scenes spread over the workers (:mod:`.affinity`);
* **overlap** — ``on_scene_done(split, scene_id)`` is called (from the driver thread) as
  soon as every frame of a scene is finished (rendered, skipped as done, or failed for
  good), so its dataset files can be written while other scenes still render.

One job at a time per ``raw_root`` (leftovers in ``.tmp`` are removed at start).
"""
from __future__ import annotations

import dataclasses
import json
import os
import shutil
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from ..core.errors import InputError, PoseforgeError
from ..core.io_utils import dumps_json
from ..scene.frame_key import frame_key_of, raw_frame_dir
from ..scene.raw_frame import GROUND_TRUTH_METHODS, META_FILE
from ..scene.scene_spec import SceneSpec, static_content_key
from .affinity import split_groups
from .backends import BACKENDS, Backend, BackendFactory, BackendOptions, PoolRequest
from .devices import DeviceChoice, normalize_device, probe_devices
from .progress import Progress
from .records import FrameJob, FrameResult
from .worker_process import (
    UnusableRenderer,
    WorkerDied,
    WorkerProcess,
    WorkerStartError,
    worker_command,
    worker_env,
)

TMP_DIR = ".tmp"
LOG_DIR = ".logs"
#: Consecutive failed worker starts after which the job stops (a broken install, not a bad frame).
MAX_START_FAILURES = 3


@dataclass(frozen=True)
class FrameFailure:
    """A frame that failed for good: its ``key``, the last ``error`` and the
    ``attempts`` made (0: its spec was unreadable)."""

    key: str
    error: str | None
    attempts: int

    def to_dict(self) -> dict:
        return {"key": self.key, "error": self.error, "attempts": self.attempts}


@dataclass(frozen=True)
class FrameTiming:
    """One rendered frame: ``key``, ``worker`` index, ``seconds`` (request round trip,
    s) and the executor's ``build`` / ``render`` (Blender's render calls) / ``write``
    seconds."""

    key: str
    worker: int
    seconds: float
    build: float
    render: float
    write: float


@dataclass
class RenderSummary:
    """What a job did. ``seconds``: sums over rendered frames of the executor's timings
    (``build``, ``render`` = Blender's render calls, ``write``); ``wall_s`` the job's wall
    time; ``failures``: :class:`FrameFailure` s sorted by key; ``rss``:
    ``[(worker, frames served, rss MiB)]`` per rendered frame, in completion order;
    ``peak_rss_mb``: the highest peak RSS a worker reported (MiB, while rendering);
    ``frames``: a :class:`FrameTiming` per rendered frame in completion order; ``device``: the
    :class:`~.devices.DeviceChoice` dict the job rendered with; ``warnings``: lines also
    logged to ``.logs/job.log`` (a CPU fallback)."""

    total: int = 0
    rendered: int = 0
    skipped: int = 0
    failures: list[FrameFailure] = field(default_factory=list)
    retried: int = 0
    worker_restarts: int = 0
    wall_s: float = 0.0
    workers: int = 1
    seconds: dict = field(default_factory=lambda: {"build": 0.0, "render": 0.0, "write": 0.0})
    rss: list[tuple[int, int, float]] = field(default_factory=list)
    frames: list[FrameTiming] = field(default_factory=list)
    peak_rss_mb: float = 0.0
    device: dict = field(default_factory=lambda: DeviceChoice("cpu", "CPU").to_dict())
    warnings: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.failures

    def to_dict(self) -> dict:
        """JSON-ready (failures and frames as dicts, keys in field order)."""
        d = asdict(self)
        d["ok"] = self.ok
        return d


def frame_dir_for(raw_root: str | Path, spec: dict) -> Path:
    """Folder of a spec's raw frame: ``raw_root/<split>/<scene:06d>/<im:06d>``."""
    return raw_frame_dir(raw_root, spec)


def _normalized(spec: dict) -> dict:
    return json.loads(dumps_json(SceneSpec.from_dict(spec).to_dict(), indent=None))


def is_done(frame_dir: str | Path, spec: dict) -> bool:
    """True when the frame is complete and was rendered from this very spec."""
    frame_dir = Path(frame_dir)
    if not (frame_dir / META_FILE).is_file():
        return False
    try:
        done_spec = json.loads((frame_dir / "spec.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return done_spec == _normalized(spec)


def publish(tmp_dir: Path, frame_dir: Path) -> None:
    """Move a finished frame folder into place (replacing a stale one)."""
    frame_dir.parent.mkdir(parents=True, exist_ok=True)
    if frame_dir.exists():
        shutil.rmtree(frame_dir)
    os.replace(tmp_dir, frame_dir)


def render_frame(worker: WorkerProcess, job: FrameJob) -> FrameResult:
    """The per-frame function (every backend runs this): render ``job`` with ``worker``
    into a temporary folder and rename it into place."""
    tmp = Path(job.tmp_root) / f"{job.key.replace('/', '_')}.{os.getpid()}.{job.attempt}"
    if tmp.exists():
        shutil.rmtree(tmp)
    t0 = time.perf_counter()
    try:
        answer = worker.request(job.spec, tmp)
    except WorkerDied as e:
        shutil.rmtree(tmp, ignore_errors=True)
        return FrameResult(job.key, False, error=str(e), died=not isinstance(e, WorkerStartError),
                           start_failed=isinstance(e, WorkerStartError),
                           unusable_renderer=isinstance(e, UnusableRenderer), seconds=time.perf_counter() - t0)
    result = FrameResult(job.key, bool(answer.get("ok")), error=answer.get("error"), meta=answer.get("meta") or {},
                         seconds=time.perf_counter() - t0, served=worker.served)
    # an error answer reports no peak RSS: the result keeps its 0.0 (not reported) then
    if "rss_mb" in answer:
        result.rss_mb = float(answer["rss_mb"])
    if "peak_rss_mb" in answer:
        result.peak_rss_mb = float(answer["peak_rss_mb"])
    if result.ok and not (tmp / META_FILE).is_file():
        result.ok, result.error = False, "worker answered ok but wrote no meta.json"
    if result.ok:
        publish(tmp, Path(job.frame_dir))
    else:
        shutil.rmtree(tmp, ignore_errors=True)
    return result


def log_job(raw_root: str | Path, line: str) -> None:
    """Append ``line`` to the job log ``.logs/job.log`` (warnings a user must see)."""
    log = Path(raw_root) / LOG_DIR / "job.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "a", encoding="utf-8") as f:
        f.write(f"{time.strftime('%Y-%m-%dT%H:%M:%S')} {line}\n")


def resolve_device(device: str | None, backend: BackendFactory, command: list, env: dict) -> DeviceChoice:
    """The device a job renders on. ``cpu``: no probe. Otherwise the backend chooses
    (:meth:`~.backends.BackendFactory.choose_device`; ``probe()`` asks a worker started
    with ``command`` and ``env`` what Cycles reports, a second or two)."""
    word = normalize_device(device)
    if word == "cpu":
        return DeviceChoice(word, "CPU")
    return backend.choose_device(word, lambda: probe_devices(command, env))


def resolve_job_device(device: str | None = None, backend: str = "local", blender: str | None = None,
                       env: dict | None = None) -> DeviceChoice:
    """The :class:`~.devices.DeviceChoice` :func:`render_frames` would make for these
    arguments (``None``: ``auto``), made once: a run of several jobs passes it to each, so
    an ``auto`` that falls back to the CPU is said once, not once per job."""
    return resolve_device(device, BACKENDS.load(backend), worker_command(blender), worker_env(blender, env))


def render_frames(
    specs: Iterable[dict],
    raw_root: str | Path,
    workers: int | None = 1,
    blender: str | None = None,
    backend: str = "local",
    retries: int = 1,
    threads: int | None = None,
    timeout_s: float = 1800.0,
    progress: bool = True,
    env: dict | None = None,
    backend_options: BackendOptions | Mapping[str, Any] | None = None,
    device: str | DeviceChoice | None = "auto",
    on_scene_done: Callable[[str, int], None] | None = None,
    ground_truth: str = GROUND_TRUTH_METHODS[0],
) -> RenderSummary:
    """Render every spec dict into its raw frame folder under ``raw_root``.

    ``workers``: persistent Blender processes (``None``: one per GPU on a GPU device,
    else 1); ``blender``: a Blender binary (default: the bpy wheel under this Python);
    ``backend``: a name in :data:`~.backends.BACKENDS` (``local`` | ``ray``) and
    ``backend_options`` its options (its :class:`~.backends.BackendOptions` or a mapping
    of them); ``retries``: extra attempts for a failing frame; ``threads``: Cycles threads
    per worker (default: the backend's; local: the cores shared evenly); ``env``: extra
    environment of the workers; ``device``: ``auto`` (default) | ``cpu`` | ``optix`` |
    ``cuda`` | ``hip`` | ``oneapi`` | ``metal`` (:mod:`.devices`; an explicit GPU backend
    Cycles does not report is an :class:`InputError`), or the
    :class:`~.devices.DeviceChoice` of :func:`resolve_job_device` (no probe; its warning
    goes into the summary, the caller has logged it); ``on_scene_done(split, scene_id)``: called once
    per scene of ``specs`` when all its frames are finished (see the module docstring);
    ``ground_truth``: ``raycast`` (default: Embree ray casting in the worker beside the RGB
    render, no ground-truth renders) or ``cycles`` (1-spp Cycles passes on the CPU).
    Returns a :class:`RenderSummary`: frames that fail are recorded there, never raised;
    only workers that cannot start at all raise :class:`PoseforgeError`.
    """
    t0 = time.perf_counter()
    raw_root = Path(raw_root)
    raw_root.mkdir(parents=True, exist_ok=True)
    tmp_root = raw_root / TMP_DIR
    shutil.rmtree(tmp_root, ignore_errors=True)  # leftovers of a killed job
    tmp_root.mkdir()
    summary = RenderSummary(workers=max(1, int(workers or 1)))
    scenes = _SceneTracker(on_scene_done)
    jobs = _pending_jobs(specs, raw_root, tmp_root, summary, scenes)
    if jobs:
        factory = BACKENDS.load(backend)
        w_env = worker_env(blender, env)
        if isinstance(device, DeviceChoice):  # resolved (and said) by the caller
            choice, resolved_here = device, False
        else:
            choice, resolved_here = resolve_device(device, factory, worker_command(blender), w_env), True
        summary.device = choice.to_dict()
        if choice.warning:
            summary.warnings.append(choice.warning)
            if resolved_here:
                log_job(raw_root, f"warning: {choice.warning}")
        if workers is None:
            summary.workers = len(choice.gpus) if choice.is_gpu and choice.gpus else 1
        request = PoolRequest(
            workers=workers, size=min(summary.workers, len(jobs)), frames=len(jobs), device=choice, threads=threads,
            blender=blender, env=w_env, log_dir=str(raw_root / LOG_DIR), timeout_s=timeout_s,
            worker_args=("--ground-truth", str(ground_truth)))
        pool = factory.for_job(request, render_frame, backend_options)
        bar = Progress(len(jobs), enabled=progress)
        pool.start()
        try:
            _drive(pool, jobs, retries, summary, bar, scenes)
        finally:
            pool.close()
    summary.failures.sort(key=lambda f: f.key)
    shutil.rmtree(tmp_root, ignore_errors=True)
    summary.wall_s = time.perf_counter() - t0
    return summary


def _pending_jobs(specs: Iterable[dict], raw_root: Path, tmp_root: Path, summary: RenderSummary,
                  scenes: _SceneTracker) -> list[FrameJob]:
    """The frames of ``specs`` still to render; unreadable specs become failures and
    frames done by an earlier run are counted as skipped (in ``summary``); every frame's
    scene is tracked in ``scenes`` (those already finished are released)."""
    jobs, seen = [], set()
    for spec in specs:
        try:
            parsed = SceneSpec.from_dict(spec)
            key = parsed.key
        except InputError as e:
            summary.total += 1
            summary.failures.append(FrameFailure(_key_guess(spec), str(e), 0))
            continue
        if key in seen:
            raise InputError(f"two scene specs share the frame key {key}")
        seen.add(key)
        summary.total += 1
        frame_dir = frame_dir_for(raw_root, spec)
        scenes.add(key)
        if is_done(frame_dir, spec):
            summary.skipped += 1
            continue
        jobs.append(FrameJob(spec, key, str(frame_dir), str(tmp_root), group=_group_of(parsed)))
    for job in jobs:
        scenes.pending(job.key)
    scenes.release_finished()  # scenes rendered by an earlier run
    return jobs


def _group_of(spec: SceneSpec) -> str:
    """The affinity group of a spec (:mod:`.affinity`): its static content key, or ``""``
    (a group of its own) when that cannot be computed (a non-finite number)."""
    try:
        return static_content_key(spec)
    except ValueError:
        return ""


class _SceneTracker:
    """Counts unfinished frames per ``(split, scene_id)`` and calls ``callback(split,
    scene_id)`` once a scene has none left."""

    def __init__(self, callback: Callable[[str, int], None] | None) -> None:
        self.callback = callback
        self.open: dict[tuple[str, int], int] = {}  # (split, scene_id) → unfinished frames
        self.released: set[tuple[str, int]] = set()

    @staticmethod
    def _scene(key: str) -> tuple[str, int]:
        split, scene, _ = key.rsplit("/", 2)
        return split, int(scene)

    def add(self, key: str) -> None:
        self.open.setdefault(self._scene(key), 0)

    def pending(self, key: str) -> None:
        self.open[self._scene(key)] += 1

    def finished(self, key: str) -> None:
        scene = self._scene(key)
        self.open[scene] -= 1
        if self.open[scene] == 0:
            self._release(scene)

    def release_finished(self) -> None:
        for scene, left in sorted(self.open.items()):
            if left == 0:
                self._release(scene)

    def _release(self, scene: tuple[str, int]) -> None:
        if self.callback is not None and scene not in self.released:
            self.released.add(scene)
            self.callback(*scene)


def _drive(runner: Backend, jobs: list[FrameJob], retries: int, summary: RenderSummary, bar: Progress,
           scenes: _SceneTracker | None = None) -> None:
    split_groups(jobs, runner.workers)  # (the pool is started: its size is known)
    for job in jobs:
        runner.submit(job)
    outstanding, failed, start_failures = len(jobs), 0, 0
    while outstanding:
        job, result = runner.next_result()
        outstanding -= 1
        summary.worker_restarts += int(result.died)
        start_failures = start_failures + 1 if result.start_failed else 0
        if result.unusable_renderer:
            raise PoseforgeError(result.error or "Blender worker did not start")
        if start_failures >= MAX_START_FAILURES:
            raise PoseforgeError(f"{result.error} — stopping after {start_failures} failed starts")
        if result.ok:
            summary.rendered += 1
            t = result.meta["timings"]  # the executor's meta.json always has them (pipeline.scene.raw_frame)
            for k in summary.seconds:
                summary.seconds[k] += float(t[k])
            summary.rss.append((result.worker, result.served, result.rss_mb))
            summary.peak_rss_mb = max(summary.peak_rss_mb, result.peak_rss_mb)
            summary.frames.append(FrameTiming(job.key, result.worker, round(result.seconds, 6), build=t["build"],
                                              render=t["render"], write=t["write"]))
        elif job.attempt < retries:
            summary.retried += 1
            runner.submit(dataclasses.replace(job, attempt=job.attempt + 1))
            outstanding += 1
            continue
        else:
            failed += 1
            summary.failures.append(FrameFailure(job.key, result.error, job.attempt + 1))
        bar.update(summary.rendered, failed)
        if scenes is not None:
            scenes.finished(job.key)


def _key_guess(spec) -> str:
    try:
        return frame_key_of(spec["frame"])
    except Exception:
        return "<unreadable spec>"
