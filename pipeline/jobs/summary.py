"""Render job summaries across jobs: :func:`merge_render_summaries` adds up the
:class:`~pipeline.jobs.runner.RenderSummary` of jobs run one after another (``render dr``
renders in chunks of whole scenes), :func:`job_digest` is the summary without its
per-frame lists, as ``render_summary.json`` keeps it."""
from __future__ import annotations

from .runner import RenderSummary

#: Counters of a :class:`RenderSummary` that add up across jobs.
ADDITIVE_COUNTS = ("total", "rendered", "skipped", "retried", "worker_restarts")


def merge_render_summaries(parts: list) -> RenderSummary:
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
            out.seconds[k] = out.seconds.get(k, 0.0) + v
        if p.rendered or p is parts[0]:
            out.device, out.workers = p.device, p.workers
        out.warnings += [w for w in p.warnings if w not in out.warnings]
        out.peak_rss_mb = max(out.peak_rss_mb, p.peak_rss_mb)
    out.failures.sort(key=lambda f: f["key"])
    return out


def job_digest(summary: RenderSummary) -> dict:
    """``summary.to_dict()`` without its per-frame lists (they grow with the dataset):
    ``worker_rss_mb`` ``{first, last, max}`` (MiB) of the RSS samples and the ten
    ``slowest_frames`` instead."""
    d = summary.to_dict()
    frames, rss = d.pop("frames"), d.pop("rss")
    d["worker_rss_mb"] = {"first": rss[0][2], "last": rss[-1][2], "max": max(r[2] for r in rss)} if rss else {}
    d["slowest_frames"] = sorted(frames, key=lambda f: -f["seconds"])[:10]
    return d
