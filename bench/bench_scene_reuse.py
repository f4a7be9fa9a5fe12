"""Build once, render many: the per-view cost of DR views with the scene kept against
rebuilt, on the same specs, frame by frame (prints figures; no assertions).

Plans one real ``render dr`` scene of the built-in sample catalog (texture variants, BOP
distractors, CC-Textures-layout floor and walls) with ``--views`` views at
``--resolution`` / ``--samples``, then sends each view to two workers in turn — one
keeping the scene (the default), one building every spec from scratch
(``--no-scene-reuse``, no persistent data) — so machine drift hits both alike. Printed
per ground-truth method: median seconds per view (views 2..n) of the round trip, the
worker's CPU time, and the executor's build / RGB / ground-truth / write split; and
whether every file of every view is byte-identical between the two workers.

``--job-scenes S`` (S > 0): instead, plans S scenes of ``--views`` views and renders them
all through the job runner (``render_frames``, two local workers, the first ground-truth
method) as ``poseforge render dr`` does; prints how many views found their scene kept
(``scene_reused``: at best S x (views - 1)), how many scenes were spread over more than
one worker, whether each worker got each of its scenes' views in view order, and the
wall time.

    .venv/bin/python bench/bench_scene_reuse.py [--views 12] [--resolution 128x96] [--samples 1]
        [--ground-truth cycles,raycast] [--threads 1] [--job-scenes 0]
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "bench")]

from bench_render import make_catalog

from pipeline.jobs import WorkerProcess, worker_command


def plan_scene(root: Path, views: int, w: int, h: int, samples: int, denoiser, scenes: int = 1) -> list:
    from pipeline.assets.catalog import Catalog
    from pipeline.assets.dr_samples import write_bop_models, write_texture_library
    from pipeline.core.errors import InputError
    from pipeline.planning.dr import TEXTURED_MODELS_DIR, plan_dr

    catalog = make_catalog(root)
    rec = sorted(Catalog.load(catalog), key=lambda r: r.id)[0]
    tex = write_texture_library(root / "textures")
    try:
        bop = write_bop_models(root / "bop")
    except InputError:
        bop = None
    plan = plan_dr(catalog, root / "ds" / TEXTURED_MODELS_DIR, record_ids=[rec.id], textures_from=tex,
                   distractors_from=bop, overrides={"scenes_per_object": scenes, "views.n_views": views,
                                                    "camera.resolution": [w, h], "render.samples": samples})
    specs = [s.to_dict() for s in plan.specs]
    for s in specs:  # (an override of None would keep the template's OIDN)
        s["render"]["denoiser"] = denoiser
    return specs


def _files(d: Path) -> dict:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file() and p.name != "meta.json"}


def run_job(root: Path, specs: list, gt: str, threads: int) -> None:
    """All ``specs`` through the job runner on two local workers: scene reuse and affinity."""
    from pipeline.jobs import render_frames
    from pipeline.scene.frame_key import raw_frame_dir

    raw = root / "job_raw"
    summary = render_frames(specs, raw, workers=2, threads=threads, progress=False, ground_truth=gt)
    if not summary.ok:
        raise SystemExit(f"job failed: {[f.to_dict() for f in summary.failures]}")
    metas = {s["frame"]["scene_id"] * 10**6 + s["frame"]["im_id"]: json.loads((raw_frame_dir(raw, s) / "meta.json").read_text())
             for s in specs}
    workers_of: dict = {}
    order_ok = True
    for w in sorted({f.worker for f in summary.frames}):
        done = [f.key for f in summary.frames if f.worker == w]  # this worker's frames, in the order it rendered them
        for scene in {k.rsplit("/", 1)[0] for k in done}:
            views = [int(k.rsplit("/", 1)[1]) for k in done if k.rsplit("/", 1)[0] == scene]
            order_ok &= views == sorted(views)
            workers_of.setdefault(scene, set()).add(w)
    n_scenes = len(workers_of)
    views = len(specs) // max(1, n_scenes)
    print(f"job runner, 2 workers, {n_scenes} scenes x {views} views, --ground-truth {gt}: scene kept for "
          f"{sum(bool(m.get('scene_reused')) for m in metas.values())} of {len(specs)} views "
          f"(at best {len(specs) - n_scenes}); scenes spread over 2 workers: "
          f"{sum(len(w) > 1 for w in workers_of.values())} of {n_scenes}; views in view order on each worker: "
          f"{order_ok}; wall {summary.wall_s:.1f} s, build {summary.seconds['build']:.2f} s, "
          f"render {summary.seconds['render']:.2f} s in all")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, default=12)
    ap.add_argument("--resolution", default="128x96")
    ap.add_argument("--samples", type=int, default=1)
    ap.add_argument("--denoiser", default="none", help="OIDN or none")
    ap.add_argument("--ground-truth", default="cycles,raycast")
    ap.add_argument("--threads", type=int, default=1, help="Cycles threads per worker (1: the two share 2 cores)")
    ap.add_argument("--job-scenes", type=int, default=0, help="scenes to render through the job runner (0: the A/B)")
    args = ap.parse_args(argv)
    w, h = (int(v) for v in args.resolution.split("x"))
    with tempfile.TemporaryDirectory(prefix="pf_bench_reuse_") as tmp:
        root = Path(tmp)
        denoiser = None if args.denoiser.lower() == "none" else args.denoiser.upper()
        specs = plan_scene(root, args.views, w, h, args.samples, denoiser, max(1, args.job_scenes))
        if args.job_scenes:
            run_job(root, specs, args.ground_truth.split(",")[0], args.threads)
            return 0
        print(f"{len(specs)} views of one DR scene, {len(specs[0]['objects'])} objects, {w}x{h}, {args.samples} spp, "
              f"denoiser {denoiser}, {args.threads} Cycles thread(s) per worker")
        for gt in [g for g in args.ground_truth.split(",") if g]:
            workers = {mode: WorkerProcess(worker_command(threads=args.threads) + ["--ground-truth", gt]
                                           + (["--no-scene-reuse"] if mode == "scratch" else []),
                                           root / f"{gt}_{mode}.log") for mode in ("kept", "scratch")}
            rows: dict = {mode: [] for mode in workers}
            same = True
            try:
                for i, spec in enumerate(specs):
                    order = ("kept", "scratch") if i % 2 == 0 else ("scratch", "kept")
                    for mode in order:
                        answer = workers[mode].request(spec, root / gt / mode / f"{i}")
                        if not answer.get("ok"):
                            raise SystemExit(f"{gt} {mode} view {i}: {answer.get('error')}")
                        rows[mode].append(answer)
                    same &= _files(root / gt / "kept" / f"{i}") == _files(root / gt / "scratch" / f"{i}")
            finally:
                for wk in workers.values():
                    wk.close()
            print(f"--ground-truth {gt}: files of every view byte-identical kept vs scratch: {same}")
            for mode, answers in rows.items():
                steady = answers[1:]
                med = lambda f: statistics.median(f(a) for a in steady)
                split = {k: med(lambda a, k=k: a["meta"]["timings"][k]) for k in ("build", "write")}
                passes = {k: med(lambda a, k=k: a["meta"]["render_passes"].get(k, 0.0))
                          for k in ("rgb", "gt", "amodal", "gt_raycast")}
                print(f"  {mode:>7}: round trip {med(lambda a: a['seconds']):.3f} s, worker CPU {med(lambda a: a['cpu_s']):.3f} s"
                      f" per view; build {split['build']:.3f}, " + ", ".join(f"{k} {v:.3f}" for k, v in passes.items() if v)
                      + f", write {split['write']:.3f}; kept for the next view: "
                      f"{sum(bool(a['meta'].get('scene_reused')) for a in answers)} of {len(answers)}")
            print(json.dumps({mode: [a["meta"]["timings"] for a in answers[:2]] for mode, answers in rows.items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
