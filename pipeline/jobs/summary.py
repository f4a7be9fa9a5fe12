"""Render job summaries across jobs: :func:`merge_render_summaries` adds up the
:class:`~pipeline.jobs.runner.RenderSummary` of jobs run one after another (``render dr``
renders in chunks of whole scenes), :func:`job_digest` is the summary without its
per-frame lists, as ``render_summary.json`` keeps it; :class:`RunSummary` is that file."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .runner import FrameFailure, RenderSummary


@dataclass(frozen=True)
class SecondsPerImage:
    """Seconds per image of each step of a render run (rounded to 0.1 ms):
    ``planning`` (per planned image), ``rendering`` (Blender build + render calls per
    rendered image), ``rendering_wall`` (job wall time x workers per rendered image),
    ``annotating`` (annotation + sensor depth per written image), ``writing`` (raw frame
    writing per rendered image + dataset reading/writing per written image)."""

    planning: float
    rendering: float
    rendering_wall: float
    annotating: float
    writing: float

    def to_dict(self) -> dict[str, float]:
        return {"planning": self.planning, "rendering": self.rendering, "rendering_wall": self.rendering_wall,
                "annotating": self.annotating, "writing": self.writing}


@dataclass(frozen=True)
class WallTimes:
    """Wall seconds of a render run's steps (rounded to ms): ``planning``,
    ``rendering`` (the render jobs), ``dataset`` (the final dataset pass), ``total``."""

    planning: float
    rendering: float
    dataset: float
    total: float

    def to_dict(self) -> dict[str, float]:
        return {"planning": self.planning, "rendering": self.rendering, "dataset": self.dataset, "total": self.total}


@dataclass(frozen=True)
class RunSummary:
    """``render_summary.json`` of one ``poseforge render`` run (:meth:`to_dict`, keys in
    this order).

    Counts of images ``planned`` / ``rendered`` / ``skipped`` (done by an earlier run) /
    ``written`` (by the dataset writer; ``None`` if it reported none); per-frame lists
    ``render_failures`` (:class:`~.runner.FrameFailure`), ``failed_frames`` and
    ``missing_frames`` (the writer's); numbers of ``unreachable_visibility`` levels and
    ``missed_visibility`` frames; :class:`SecondsPerImage`, :class:`WallTimes`;
    ``render_job``: :func:`job_digest` of the merged job summary; ``workers``,
    ``backend``, ``render_device`` (a :class:`~.devices.DeviceChoice` dict), ``warnings``;
    ``overlap``: :meth:`.scene_writer.OverlapReport.to_dict` when scenes were written
    beside the renderers, else ``None``."""

    images_planned: int
    images_rendered: int
    images_skipped: int
    images_written: int | None
    render_failures: list[FrameFailure]
    failed_frames: list[Any]
    missing_frames: list[Any]
    unreachable_visibility: int
    missed_visibility: int
    seconds_per_image: SecondsPerImage
    wall_s: WallTimes
    render_job: dict[str, Any]
    workers: int
    backend: str
    render_device: dict[str, Any]
    warnings: list[str] = field(default_factory=list)
    overlap: dict[str, Any] | None = None

    @property
    def complete(self) -> bool:
        """Every planned image was rendered and written."""
        return not self.render_failures and not self.failed_frames and not self.missing_frames

    def to_dict(self) -> dict[str, Any]:
        return {
            "images_planned": self.images_planned,
            "images_rendered": self.images_rendered,
            "images_skipped": self.images_skipped,
            "images_written": self.images_written,
            "render_failures": [f.to_dict() for f in self.render_failures],
            "failed_frames": self.failed_frames,
            "missing_frames": self.missing_frames,
            "unreachable_visibility": self.unreachable_visibility,
            "missed_visibility": self.missed_visibility,
            "seconds_per_image": self.seconds_per_image.to_dict(),
            "wall_s": self.wall_s.to_dict(),
            "render_job": self.render_job,
            "workers": self.workers,
            "backend": self.backend,
            "render_device": self.render_device,
            "warnings": self.warnings,
            "overlap": self.overlap,
        }

#: Counters of a :class:`RenderSummary` that add up across jobs.
ADDITIVE_COUNTS = ("total", "rendered", "skipped", "retried", "worker_restarts")


def merge_render_summaries(parts: list[RenderSummary]) -> RenderSummary:
    """One :class:`RenderSummary` of jobs run one after another: counts, wall and
    executor seconds add up, failures (sorted by key), RSS samples and frames
    concatenate, warnings are kept once each, the peak RSS is the highest; the device
    and worker count are those of the last job that rendered (a job that skipped every
    frame probes no device), else of the first."""
    out = RenderSummary(workers=parts[0].workers if parts else 1)
    for p in parts:
        for k in ADDITIVE_COUNTS:
            setattr(out, k, getattr(out, k) + getattr(p, k))
        out.wall_s += p.wall_s
        out.failures += p.failures
        out.rss += p.rss
        out.frames += p.frames
        for k, v in p.seconds.items():
            out.seconds[k] += v  # every summary has the executor's build / render / write
        if p.rendered or p is parts[0]:
            out.device, out.workers = p.device, p.workers
        out.warnings += [w for w in p.warnings if w not in out.warnings]
        out.peak_rss_mb = max(out.peak_rss_mb, p.peak_rss_mb)
    out.failures.sort(key=lambda f: f.key)
    return out


def job_digest(summary: RenderSummary) -> dict[str, Any]:
    """``summary.to_dict()`` without its per-frame lists (they grow with the dataset):
    ``worker_rss_mb`` ``{first, last, max}`` (MiB) of the RSS samples and the ten
    ``slowest_frames`` instead."""
    d = summary.to_dict()
    frames, rss = d.pop("frames"), d.pop("rss")
    d["worker_rss_mb"] = {"first": rss[0][2], "last": rss[-1][2], "max": max(r[2] for r in rss)} if rss else {}
    d["slowest_frames"] = sorted(frames, key=lambda f: -f["seconds"])[:10]
    return d
