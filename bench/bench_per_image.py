"""Per-image work of the dataset writer beside the renderers (no Blender; prints figures).

Reads ray-cast raw frames of real benchmark specs at 640x480 and times what one writer
process does per image — reading the raw frame, the depth model, annotation, PNG/JSON
writing — for the ``ideal`` and ``parametric`` depth models (target: ≤ 40 ms of one core
per image in all), then prints the top functions of a cProfile run.

    .venv/bin/python bench/bench_per_image.py [--views 6] [--profile parametric]
"""
from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from benchmark_fixtures import make_catalog, raycast_raw_frame

from pipeline.bop.writer import write_benchmark_dataset
from pipeline.planning.benchmark import plan_benchmark
from pipeline.scene.frame_key import raw_frame_dir


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--views", type=int, default=6)
    ap.add_argument("--profile", choices=("ideal", "parametric", "none"), default="parametric")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cat = make_catalog(tmp / "cat", ("lpart",))
        plan = plan_benchmark(cat, overrides={"views.n_views": args.views, "views.n_candidates": 60})
        for s in plan.specs:
            raycast_raw_frame(s, raw_frame_dir(tmp / "raw", s))
        print(f"{len(plan.specs)} images at {plan.specs[0].camera.width}x{plan.specs[0].camera.height}")
        for model in ("ideal", "parametric"):
            t0 = time.process_time()
            rep = write_benchmark_dataset(plan, tmp / "raw", tmp / f"ds_{model}", depth_model=model)
            cpu = time.process_time() - t0
            t = rep["timing_s"]
            n = t["images"]
            print(f"{model:>10}: read {t['reading'] / n * 1e3:.1f} ms, depth model {t['sensor'] / n * 1e3:.1f} ms, "
                  f"annotate {t['annotating'] / n * 1e3:.1f} ms, write {t['writing'] / n * 1e3:.1f} ms; "
                  f"per image {sum(t[k] for k in ('reading', 'sensor', 'annotating', 'writing')) / n * 1e3:.1f} ms "
                  f"(CPU time of the whole writer incl. models & report: {cpu / n * 1e3:.1f} ms; target <= 40)")
        if args.profile != "none":
            prof = cProfile.Profile()
            prof.enable()
            write_benchmark_dataset(plan, tmp / "raw", tmp / "ds_prof", depth_model=args.profile)
            prof.disable()
            out = io.StringIO()
            pstats.Stats(prof, stream=out).sort_stats("tottime").print_stats(18)
            print("\n".join(out.getvalue().splitlines()[:45]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
