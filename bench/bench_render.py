"""Benchmark of the Blender executor and the job runner (prints figures; no assertions).

Scenes are real benchmark plans (:func:`pipeline.planning.benchmark.plan_benchmark`) of
the built-in sample catalog (textured GLBs, procedural support materials, random
lights, occluders), so they exercise everything a benchmark render does.

1. **Throughput** at ``--resolution`` (640x480) and ``--samples`` (16, OIDN as the
   template says): seconds per image, and the share of wall time that is *not*
   Blender's own render calls (target ≤ 10 %), for the whole job (start-up included)
   and per frame in steady state (request round trip vs render calls).
2. **Scaling** from 1 to 2 workers on the same images.
3. **Annotation** time per image of the BOP writer on those frames (target ≤ 50 ms).
4. **Memory**: one worker's RSS after scene 20 and after scene ``--rss-scenes`` (200),
   target growth < 5 %, at ``--rss-resolution`` (small by default so 200 scenes fit a
   2-core machine; scene building, imports and purges — what could leak — are the same).

    .venv/bin/python bench/bench_render.py [--images 8] [--rss-scenes 200] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline.assets.ingest import collect_sources, ingest
from pipeline.assets.samples import write_samples
from pipeline.jobs import render_frames
from pipeline.planning.benchmark import plan_benchmark


def make_catalog(root: Path) -> Path:
    src = root / "samples"
    write_samples(src)
    items, failures = collect_sources([src])
    ingest(items, root / "catalog", workers=1, failures=failures)
    return root / "catalog"


def plan_specs(catalog: Path, n_images: int, resolution, samples: int, denoiser="keep", seed: int = 0):
    """At least ``n_images`` specs (several objects, views and levels), cut to the count."""
    n_objects = 8
    per_object = -(-n_images // n_objects)
    views = max(1, -(-per_object // 4))
    overrides = {"views.n_views": views, "views.n_candidates": 100, "camera.resolution": list(resolution),
                 "render.samples": samples, "seed": seed}
    plan = plan_benchmark(catalog, overrides=overrides)
    if denoiser != "keep":
        for s in plan.specs:
            s.render.denoiser = denoiser
    # Interleave objects so any prefix mixes models (imports happen throughout).
    by_obj = {}
    for s in plan.specs:
        by_obj.setdefault(s.frame["scene_id"], []).append(s)
    order = [s for group in zip(*by_obj.values()) for s in group]
    order += [s for s in plan.specs if s not in order]
    return plan, [s.to_dict() for s in order[:n_images]]


def job_figures(summary) -> dict:
    n = summary.rendered
    render = summary.seconds["render"]
    frames = summary.frames[1:] if len(summary.frames) > 1 else summary.frames  # steady state
    rt = sum(f.seconds for f in frames)
    rr = sum(f.render for f in frames)
    return {
        "images": n,
        "wall_s": round(summary.wall_s, 2),
        "s_per_image_wall": round(summary.wall_s / n, 3),
        "render_call_s_per_image": round(render / n, 3),
        "non_render_share_job": round(1.0 - render / (summary.wall_s * summary.workers), 4),
        "non_render_share_steady_frame": round(1.0 - rr / rt, 4),
        "build_s_per_image": round(summary.seconds["build"] / n, 4),
        "write_s_per_image": round(summary.seconds["write"] / n, 4),
        "failures": [f.to_dict() for f in summary.failures],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=int, default=8)
    ap.add_argument("--resolution", default="640x480")
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--rss-scenes", type=int, default=200)
    ap.add_argument("--rss-resolution", default="160x120")
    ap.add_argument("--rss-samples", type=int, default=1)
    ap.add_argument("--skip", default="", help="comma list of parts to skip: throughput,scaling,annotation,rss")
    ap.add_argument("--json", help="write the figures here too")
    ap.add_argument("--work", help="working folder (default: a temporary one)")
    args = ap.parse_args(argv)
    skip = set(filter(None, args.skip.split(",")))
    res = [int(v) for v in args.resolution.split("x")]
    work = Path(args.work or tempfile.mkdtemp(prefix="pf_bench_render_"))
    figures = {"machine": {"cpus": os.cpu_count()}, "resolution": res, "samples": args.samples}
    t0 = time.perf_counter()
    catalog = make_catalog(work)
    print(f"catalog of samples ready in {time.perf_counter() - t0:.1f} s", flush=True)
    plan, specs = plan_specs(catalog, args.images, res, args.samples)
    figures["denoiser"] = specs[0]["render"]["denoiser"]

    if "throughput" not in skip:
        s1 = render_frames(specs, work / "raw1", workers=1, progress=False)
        figures["one_worker"] = job_figures(s1)
        print("1 worker :", json.dumps(figures["one_worker"]), flush=True)
        if "annotation" not in skip:
            from pipeline.bop.writer import write_benchmark_dataset

            keys = {tuple(s["frame"][k] for k in ("scene_id", "im_id")) for s in specs}
            plan.specs = [s for s in plan.specs if (s.frame["scene_id"], s.frame["im_id"]) in keys]
            rep = write_benchmark_dataset(plan, work / "raw1", work / "dataset")
            t = rep["timing_s"]
            n = max(1, t["images"])
            figures["annotation_ms_per_image"] = round(1000 * t["annotating"] / n, 2)
            figures["writer_ms_per_image"] = {k: round(1000 * t[k] / n, 2) for k in ("reading", "sensor", "writing")}
            print("annotation:", figures["annotation_ms_per_image"], "ms/image; writer:",
                  figures["writer_ms_per_image"], flush=True)
    if "scaling" not in skip:
        s2 = render_frames(specs, work / "raw2", workers=2, progress=False)
        figures["two_workers"] = job_figures(s2)
        print("2 workers:", json.dumps(figures["two_workers"]), flush=True)
        if "one_worker" in figures:
            figures["speedup_2_vs_1"] = round(figures["one_worker"]["wall_s"] / figures["two_workers"]["wall_s"], 3)
            print("speed-up 2 vs 1 workers:", figures["speedup_2_vs_1"], flush=True)
    if "rss" not in skip:
        rres = [int(v) for v in args.rss_resolution.split("x")]
        _, rss_specs = plan_specs(catalog, args.rss_scenes, rres, args.rss_samples, denoiser=None, seed=1)
        t0 = time.perf_counter()
        s3 = render_frames(rss_specs, work / "raw_rss", workers=1, progress=False)
        rss = [r[2] for r in s3.rss]
        at20, last = rss[min(19, len(rss) - 1)], rss[-1]
        figures["rss"] = {"scenes": len(rss), "resolution": rres, "samples": args.rss_samples,
                          "rss_mb_scene_1": rss[0], "rss_mb_scene_20": at20, f"rss_mb_scene_{len(rss)}": last,
                          "rss_mb_max": max(rss), "growth_20_to_last_pct": round(100 * (last - at20) / at20, 2),
                          "wall_s": round(time.perf_counter() - t0, 1), "failures": len(s3.failures)}
        print("memory   :", json.dumps(figures["rss"]), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
