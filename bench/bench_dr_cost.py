"""Cost of a DR fine-tuning set at the recipe's size (prints figures; no assertions).

Plans real ``render dr`` scenes of the built-in sample catalog with every ingredient
(baked texture variants, BOP distractors from pybullet_data meshes, CC-Textures-layout
floor and walls, physics placement, view selection) at ``--resolution`` (640x480) and
``--samples`` (16, OIDN as the template says), renders them with one single-threaded
worker (one core) and annotates them. Figures are **CPU seconds** (the worker's
and the physics jobs' user + system time, the planner's own process time): on a
shared machine wall time says more about the neighbours than about poseforge, and a
single-threaded process's CPU time is its wall time on an idle core. Then it projects:

* images per hour per core (RGB + ground-truth passes + annotation + planning share);
* the wall time of the recipe's 40k-image set (400 scenes x 100 views, one object) on
  ``--cores`` cores (one pinned worker per core);
* on N Ray workers of one core each (linear: frames are independent; planning and
  writing are per scene and parallel too);
* on one GPU, from the measured split: the ground-truth passes (depth/instance, one
  amodal render per target) always run on the CPU (executor rule), so a GPU only
  shortens the RGB pass. ``--gpu-rgb-s`` is the assumed RGB seconds per frame on the
  GPU (default 0.15 s: 640x480, 16 spp + OIDN on an H100-class card; an assumption,
  not measured here — pass a figure measured with ``render dr --device optix``).

    .venv/bin/python bench/bench_dr_cost.py [--scenes 2] [--views 3] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline.assets.catalog import Catalog
from pipeline.assets.dr_samples import write_bop_models, write_texture_library
from pipeline.bop.dr_writer import write_dr_dataset
from pipeline.core.errors import InputError
from pipeline.core.io_utils import read_json
from pipeline.jobs import render_frames
from pipeline.planning.dr import TEXTURED_MODELS_DIR, plan_dr

RECIPE_IMAGES, RECIPE_SCENES = 40000, 400


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=2)
    ap.add_argument("--views", type=int, default=3)
    ap.add_argument("--resolution", default="640x480")
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--cores", type=int, default=2)
    ap.add_argument("--ray-workers", type=int, nargs="*", default=[8, 32, 128])
    ap.add_argument("--gpu-rgb-s", type=float, default=0.15)
    ap.add_argument("--json")
    args = ap.parse_args()
    w, h = (int(v) for v in args.resolution.split("x"))
    from bench_render import make_catalog

    with tempfile.TemporaryDirectory(prefix="pf_bench_dr_") as tmp:
        root = Path(tmp)
        catalog = make_catalog(root)
        rec = next(iter(Catalog.load(catalog)))
        tex = write_texture_library(root / "textures")
        try:
            bop = write_bop_models(root / "bop")
        except InputError:
            bop = None
        out = root / "ds"
        t0, c0, k0 = time.perf_counter(), time.process_time(), _children_cpu()
        plan = plan_dr(catalog, out / TEXTURED_MODELS_DIR, record_ids=[rec.id], textures_from=tex, distractors_from=bop,
                       overrides={"scenes_per_object": args.scenes, "views.n_views": args.views,
                                  "camera.resolution": [w, h], "render.samples": args.samples})
        t_plan_wall = time.perf_counter() - t0
        t_plan = (time.process_time() - c0) + (_children_cpu() - k0)  # planner + physics jobs
        # planning = per-object variant pool (once) + per-scene layout, physics, cameras
        physics_s = sum(s.get("seconds") or 0.0 for s in plan.metadata.placement.scenes if s)
        raw = out / ".poseforge" / "raw"
        t0, k0 = time.perf_counter(), _children_cpu()
        summary = render_frames([s.to_dict() for s in plan.specs], raw, workers=1, threads=1, progress=False)
        t_render = time.perf_counter() - t0
        cpu_render = _children_cpu() - k0  # the worker (exited): start-up included
        passes = {"rgb": [], "gt": [], "amodal": []}
        for meta in sorted(raw.rglob("meta.json")):
            rp = read_json(meta).get("render_passes", {})
            for k in passes:
                passes[k].append(float(rp.get(k, 0.0)))
        t0 = time.process_time()
        write_dr_dataset(plan, raw, out)
        t_write = time.process_time() - t0
    n = summary.rendered
    s_frame = cpu_render / n  # CPU per frame, worker start-up spread over the frames
    # the per-pass split: each pass's share of the worker's wall time per request, applied to the CPU total
    wall = sum(f.seconds for f in summary.frames)
    rgb = s_frame * sum(passes["rgb"]) / wall if wall else 0.0
    gt_cpu = s_frame * (sum(passes["gt"]) + sum(passes["amodal"])) / wall if wall else 0.0
    other = max(0.0, s_frame - rgb - gt_cpu)
    plan_per_scene = t_plan / args.scenes
    annotate = t_write / n
    per_image_core = s_frame + annotate + plan_per_scene / 100.0  # a recipe scene has 100 views
    figures = {
        "resolution": [w, h], "samples": args.samples, "images_measured": n,
        "s_per_image_one_core": {"frame": round(s_frame, 3), "rgb_pass": round(rgb, 3), "gt_passes_cpu": round(gt_cpu, 3),
                                 "build_and_write": round(other, 3), "annotate": round(annotate, 3),
                                 "planning_share": round(plan_per_scene / 100.0, 4)},
        "planning_s_per_scene": round(plan_per_scene, 2), "physics_s_per_scene": round(physics_s / args.scenes, 2),
        "render_wall_s": round(t_render, 1), "plan_wall_s": round(t_plan_wall, 1),
        "images_per_hour_per_core": round(3600.0 / per_image_core, 1),
        "recipe_40k_hours": {
            f"{args.cores}_cores": round(RECIPE_IMAGES * per_image_core / args.cores / 3600.0, 1),
            **{f"ray_{k}_workers": round(RECIPE_IMAGES * per_image_core / k / 3600.0, 2) for k in args.ray_workers},
            # one GPU for RGB, the machine's cores for ground truth, annotation and planning
            f"one_gpu_plus_{args.cores}_cores": round(RECIPE_IMAGES * max(
                args.gpu_rgb_s, (gt_cpu + other + annotate + plan_per_scene / 100.0) / args.cores) / 3600.0, 1),
        },
        "assumptions": {"gpu_rgb_s_per_frame": args.gpu_rgb_s,
                        "ray": "one single-threaded worker per core, frames independent (linear)"},
    }
    print(json.dumps(figures, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
