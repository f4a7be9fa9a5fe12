"""Render datasets from Python: plan → render raw frames with persistent Blender workers
(:func:`pipeline.jobs.render_frames`) → annotate and write the BOP dataset → summary.

::

    from pipeline import api
    run = api.render_benchmark("catalog", "dataset", api.BenchmarkConfig(views=4))
    run = api.render_dr("catalog", "dr", api.DRConfig(scenes=2), api.JobConfig(workers=2))
    assert run.complete, run.summary.render_failures

Everything is resumable: calling again with the same arguments skips finished raw frames
(kept in ``<out>/.poseforge/raw`` unless :attr:`JobConfig.raw` says elsewhere) and
finished BOP scenes. The run's summary is ``<out>/render_summary.json``
(:class:`~pipeline.jobs.summary.RunSummary`).
"""
from __future__ import annotations

import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..core.errors import InputError
from ..core.io_utils import write_json
from ..jobs.backends import BACKENDS
from ..planning.plan import RecipePlan
from ..scene.scene_spec import SceneSpec
from .config import BenchmarkConfig, DRConfig, JobConfig, Log
from .guard import refuse_reimported_script
from .kinds import BenchmarkKind, DatasetKind, DRKind

if TYPE_CHECKING:  # the job modules are imported when a run starts
    from ..jobs.runner import RenderSummary
    from ..jobs.summary import RunSummary

#: A run's own folder inside its output: the saved plan, the raw frames by default.
STATE_DIR = ".poseforge"
SUMMARY_FILE = "render_summary.json"


@dataclass(frozen=True)
class RenderResult:
    """What a render run did: ``kind`` (``benchmark`` | ``dr``), the dataset folder
    ``out``, its ``summary`` (:class:`~pipeline.jobs.summary.RunSummary`, as written to
    ``render_summary.json``) and the dataset writer's ``report`` (its ``report.json``,
    a file format: a dict)."""

    kind: str
    out: Path
    summary: RunSummary
    report: dict[str, Any]

    @property
    def complete(self) -> bool:
        """Every planned image was rendered and written."""
        return self.summary.complete


def render_benchmark(catalog: str | Path, out: str | Path, config: BenchmarkConfig | None = None,
                     job: JobConfig | None = None) -> RenderResult:
    """Render the ObjaversePose-style BOP test set of ``catalog`` into ``out`` (defaults:
    ``scene_templates/benchmark.yaml``, changed by ``config``; ``job``: how it renders)."""
    return render_dataset(BenchmarkKind(config), catalog, out, job)


def render_dr(catalog: str | Path, out: str | Path, config: DRConfig | None = None,
              job: JobConfig | None = None) -> RenderResult:
    """Render a domain-randomized BOP ``train_pbr`` fine-tuning set of ``catalog`` into
    ``out`` (defaults: ``scene_templates/dr.yaml``, changed by ``config``)."""
    return render_dataset(DRKind(config), catalog, out, job)


def render_dataset(kind: DatasetKind, catalog: str | Path, out: str | Path, job: JobConfig | None = None) -> RenderResult:
    """Plan, render (resumable), write and summarize one run of ``kind``. Raises
    :class:`InputError` when nothing can be planned; frames and scenes that fail are in
    the result (``complete`` is then ``False``), never raised."""
    refuse_reimported_script()
    job = job or JobConfig()
    t_start = time.perf_counter()
    # Absolute: the workers run in another working directory (and the DR specs name the
    # variant models by path).
    out = Path(out).resolve()
    BACKENDS.load(job.backend).check_renderer(job.blender)  # before planning: a missing Blender is one line
    state = out / STATE_DIR
    raw_root = Path(job.raw).resolve() if job.raw else state / "raw"
    log = job.logger()

    t0 = time.perf_counter()
    plan = kind.plan(catalog, out, state, job.blender)
    t_plan = time.perf_counter() - t0
    if not plan.specs:
        reasons = "; ".join(f"{f['catalog_id']}: {f['reason']}" for f in plan.failures[:3])
        raise InputError(f"nothing to render ({reasons or kind.nothing_selected(plan)})", catalog)
    kind.keep(plan, state, t_plan, log)

    summary, report, t_write_dataset = _render_and_write(kind, plan, out, raw_root, job, log)
    result = _run_summary(plan, summary, report, job.backend, (t_plan, t_write_dataset, t_start))
    write_json(out / SUMMARY_FILE, result.to_dict())
    if result.complete and job.discard_raw:
        shutil.rmtree(raw_root, ignore_errors=True)
    return RenderResult(kind.name, out, result, report)


def scene_chunks(plan: RecipePlan, chunk_images: int | None) -> list[list[SceneSpec]]:
    """The plan's specs in runs of whole scenes of about ``chunk_images`` (None: one run)."""
    if not chunk_images:
        return [plan.specs]
    chunks: list[list[SceneSpec]] = []
    current: list[SceneSpec] = []
    for _, specs in sorted(plan.scenes().items()):
        current += specs
        if len(current) >= chunk_images:
            chunks.append(current)
            current = []
    return chunks + ([current] if current else [])


def _render_and_write(kind: DatasetKind, plan: RecipePlan, out: Path, raw_root: Path, job: JobConfig,
                      log: Log) -> tuple[RenderSummary, dict[str, Any], float]:
    """Render every spec of ``plan`` (resumable, in :func:`scene_chunks` of
    ``kind.chunk_images``, so only one chunk's spec dicts are held at a time), then write
    the dataset with ``kind.write``. Returns ``(render summary, writer report, seconds
    writing)``; the report gains ``overlap``, the scenes written beside the renderers
    (:class:`~pipeline.jobs.scene_writer.OverlapReport` as a dict), whose timings are
    added to its ``timing_s``."""
    from ..bop.writer import write_scenes
    from ..jobs import log_job, render_frames, resolve_job_device
    from ..jobs.progress import Progress, format_duration
    from ..jobs.scene_writer import SceneWriterPool
    from ..jobs.summary import merge_render_summaries

    # --- render, and write each scene as soon as its frames are done ------------------
    # The device is chosen once for the run (every chunk renders on it): an ``auto`` that
    # finds no GPU says so in one line here, in the job log and in the summary.
    device = resolve_job_device(job.device or plan.recipe.render.device, job.backend, job.blender)
    if device.warning:
        log(f"warning: {device.warning}")
        log_job(raw_root, f"warning: {device.warning}")
    depth = {"depth_model": kind.config.depth, "depth_profile": kind.config.depth_profile}
    # The scene folders are the benchmark writer's for DR sets too (dr adds root files only).
    pool = SceneWriterPool(write_scenes, plan, raw_root, out, processes=job.writers,
                           options=depth) if job.writers else None
    try:
        summary = merge_render_summaries([
            render_frames([s.to_dict() for s in chunk], raw_root, workers=job.workers, blender=job.blender,
                          backend=job.backend, progress=not job.quiet, backend_options=job.backend_options,
                          device=device, on_scene_done=pool.submit if pool else None, ground_truth=job.ground_truth)
            for chunk in scene_chunks(plan, kind.chunk_images)])
        overlap = pool.join() if pool is not None else None
    finally:
        if pool:
            pool.close()
    for warning in summary.warnings:
        if warning != device.warning:  # said above, before rendering
            log(f"warning: {warning}")
    log(f"rendered {summary.rendered} images, {summary.skipped} already done, {len(summary.failures)} failed "
        f"({format_duration(summary.wall_s)})"
        + (f"; {overlap.scenes_written} scenes written meanwhile" if overlap is not None else ""))

    # --- annotate + write -------------------------------------------------------------
    t0 = time.perf_counter()
    bar = Progress(len(plan.scenes()), label="write", enabled=not job.quiet, unit="scenes")
    report = kind.write(
        plan, raw_root, out, **depth,
        render_failures=[{"key": f.key, "reason": f.error, "attempts": f.attempts} for f in summary.failures],
        progress=lambda done, total: bar.update(done),
    )
    t_write_dataset = time.perf_counter() - t0
    if overlap is not None:  # scenes written beside the renderers: their work counts per image too
        report["overlap"] = overlap.to_dict()
        timing = report.setdefault("timing_s", {})
        for k, v in overlap.timing_s.items():
            timing[k] = timing.get(k, 0) + v
    return summary, report, t_write_dataset


def _per_image(seconds: float, n: int) -> float:
    return seconds / n if n else 0.0


def _run_summary(plan: RecipePlan, summary: RenderSummary, report: dict[str, Any], backend: str,
                 times: tuple[float, float, float]) -> RunSummary:
    """The ``render_summary.json`` of a render run (per-image seconds, wall times, job)
    from the merged job ``summary`` and the dataset writer's ``report`` (its
    ``report.json``: a file format, read as a dict); ``times``: ``(planning s, dataset
    writing s, perf_counter at the run's start)``."""
    from ..jobs.summary import RunSummary, SecondsPerImage, WallTimes, job_digest

    t_plan, t_write_dataset, t_start = times
    n_new = summary.rendered
    timing = report.get("timing_s", {})
    n_written = int(timing.get("images", 0))
    split = {
        "planning": _per_image(t_plan, len(plan.specs)),
        "rendering": _per_image(summary.seconds["build"] + summary.seconds["render"], n_new),
        "rendering_wall": _per_image(summary.wall_s * summary.workers, n_new),
        "annotating": _per_image(timing.get("annotating", 0.0) + timing.get("sensor", 0.0), n_written),
        "writing": _per_image(summary.seconds["write"], n_new)
                   + _per_image(timing.get("writing", 0.0) + timing.get("reading", 0.0), n_written),
    }
    return RunSummary(
        images_planned=len(plan.specs),
        images_rendered=n_new,
        images_skipped=summary.skipped,
        images_written=report.get("images_written"),
        render_failures=summary.failures,
        failed_frames=report.get("failed_frames", []),
        missing_frames=report.get("missing_frames", []),
        unreachable_visibility=len(report.get("unreachable_visibility", [])),
        missed_visibility=len(report.get("missed_visibility", [])),
        seconds_per_image=SecondsPerImage(**{k: round(v, 4) for k, v in split.items()}),
        wall_s=WallTimes(planning=round(t_plan, 3), rendering=round(summary.wall_s, 3),
                         dataset=round(t_write_dataset, 3), total=round(time.perf_counter() - t_start, 3)),
        render_job=job_digest(summary),
        workers=summary.workers,
        backend=backend,
        render_device=summary.device,
        warnings=summary.warnings,
        overlap=report.get("overlap"),
    )
