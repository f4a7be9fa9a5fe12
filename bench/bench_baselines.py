"""Speed of the CPU baselines (prints figures; no assertions).

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_baselines.py [--quick] [--dataset D]

On a ray-cast benchmark of the test objects (L bracket, mug, crate on a support plane,
``--views`` views × 4 visibility levels, 320 × 240 px; or any poseforge ``--dataset``),
each baseline runs through :func:`pipeline.adapters.run_method` as ``poseforge predict``
does, and the script prints per query: CPU ms (``time.process_time``, one thread, so the
figure holds on a shared machine), wall ms, and the one-off per-object set-up (model-icp:
ray-cast templates; generated-model: the anchor alignment) separately.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from pipeline.adapters import iter_pair_queries, iter_queries, make_method
from pipeline.adapters.model_icp import load_model
from pipeline.bop.reader import BopDataset


def _timed(fn, items):
    c0, w0 = time.process_time(), time.perf_counter()
    for it in items:
        fn(it)
    n = max(len(items), 1)
    return 1e3 * (time.process_time() - c0) / n, 1e3 * (time.perf_counter() - w0) / n


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dataset", default=None, help="a poseforge benchmark (default: build a ray-cast one)")
    ap.add_argument("--views", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="one view per object, 160 x 120")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        if args.dataset:
            root = Path(args.dataset)
        else:
            from benchmark_fixtures import make_dataset

            res = (160, 120) if args.quick else (320, 240)
            root = make_dataset(Path(tmp), names=("lpart", "mug", "crate"), n_views=1 if args.quick else args.views,
                                resolution=res)[3]
        ds = BopDataset(root)
        cat = list(iter_queries(ds, mode="category-level"))
        model = list(iter_queries(ds, mode="model-based"))
        ref = list(iter_queries(ds, mode="reference-based"))
        pairs = iter_pair_queries(ds)
        w, h = ds.image_size(cat[0].scene_id, cat[0].im_id)
        print(f"dataset: {len(cat)} images ({len(ref)} reference-based queries, {len(pairs)} pairs), {w}x{h} px")
        print(f"{'baseline':32s} {'CPU ms/query':>13s} {'wall ms/query':>14s}")
        with make_method("depth-box") as m:
            cpu, wall = _timed(m.predict, cat)
        print(f"{'depth-box (category-level)':32s} {cpu:13.1f} {wall:14.1f}")
        c0 = time.process_time()
        for oid in sorted(ds.models_info):
            load_model(str(ds.model_path(oid)), 0.001, 60)
        setup = 1e3 * (time.process_time() - c0) / max(len(ds.models_info), 1)
        with make_method("model-icp") as m:
            for q in model:  # warm the template cache: set-up is reported on its own line
                m.model_for(q.instances[0]["model_path"], 0.001)
            cpu, wall = _timed(m.predict, model)
        print(f"{'model-icp (model-based)':32s} {cpu:13.1f} {wall:14.1f}")
        print(f"{'  + templates, once per object':32s} {setup:13.1f}")
        with make_method("depth-icp-relative") as m:
            cpu, wall = _timed(m.predict, ref)
            print(f"{'depth-icp-relative (reference)':32s} {cpu:13.1f} {wall:14.1f}")
            if pairs:
                cpu, wall = _timed(m.predict_pair, pairs)
                print(f"{'depth-icp-relative (pairs)':32s} {cpu:13.1f} {wall:14.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
