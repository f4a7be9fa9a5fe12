"""Benchmark of the pipeline half of ``render benchmark`` (no Blender; prints figures).

At the protocol's defaults (640x480, 500 candidates, 20 views, 4 visibility levels):

1. **Planning**: seconds per object (camera ring, lights, materials, occluder search by
   ray casting) and how close the planned visibility gets to each level.
2. **Annotation / writing**: milliseconds per image of the BOP writer, split into
   reading the raw frame, the depth model, annotation (target ≤ 50 ms) and writing
   PNG/JSON — on ray-cast raw frames of the same specs.
3. **Validation**: milliseconds per image of ``poseforge validate``.

    .venv/bin/python bench/bench_benchmark_pipeline.py [--objects 2] [--views 20]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from benchmark_fixtures import MODELS, make_catalog, raycast_raw_frame

from pipeline.bop.validate import validate_dataset
from pipeline.bop.writer import write_benchmark_dataset
from pipeline.planning.benchmark import plan_benchmark
from pipeline.scene.frame_key import raw_frame_dir


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--objects", type=int, default=2)
    ap.add_argument("--views", type=int, default=20)
    args = ap.parse_args()
    names = list(MODELS)[: args.objects]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cat = make_catalog(tmp / "cat", names)
        t0 = time.perf_counter()
        plan = plan_benchmark(cat, overrides={"views.n_views": args.views})
        t_plan = time.perf_counter() - t0
        err = np.array([abs(s.frame["tags"]["visibility_planned"] - s.frame["tags"]["visibility_target"])
                        for s in plan.specs])
        print(f"planning: {t_plan / len(names):.2f} s per object ({len(plan.specs) // len(names)} images each, "
              f"640x480); |planned - target| visibility: median {np.median(err):.4f}, max {err.max():.4f}; "
              f"unreachable {len(plan.metadata.unreachable)}")
        for s in plan.specs:
            raycast_raw_frame(s, raw_frame_dir(tmp / "raw", s))
        rep = write_benchmark_dataset(plan, tmp / "raw", tmp / "ds")
        t = rep["timing_s"]
        n = t["images"]
        print(f"writer per image: read {t['reading'] / n * 1e3:.1f} ms, depth model {t['sensor'] / n * 1e3:.1f} ms, "
              f"annotate {t['annotating'] / n * 1e3:.1f} ms (target <= 50), write {t['writing'] / n * 1e3:.1f} ms")
        t0 = time.perf_counter()
        v = validate_dataset(tmp / "ds")
        t_val = time.perf_counter() - t0
        print(f"validate: {t_val / n * 1e3:.1f} ms per image ({'OK' if v.ok else 'FAILED'}, {v.n_errors} errors)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
