"""Ground truth by Cycles passes against Embree ray casting, on the written datasets.

The same benchmark (the 8 built-in samples) and the same DR set are rendered twice with
``poseforge render`` — ``--ground-truth cycles`` and ``--ground-truth raycast`` — and the
BOP files compared: ``depth_gt`` (max and median |Δ| on pixels both cover, pixels only
one covers), ``mask`` / ``mask_visib`` (pixels differing), ``scene_gt_info`` (px_count_*
and visib_fract), ``poseforge validate`` on each (worst IoU, worst depth median), and the
ground-truth seconds per image from the frames' meta (Cycles: its GT render calls;
raycast: the casting thread, which runs beside the RGB render) with the frame totals.

    .venv/bin/python bench/bench_gt_methods.py [--resolution 640x480] [--samples 1] [--json out.json]

RGB settings do not change ground truth (1 spp without a denoiser keeps the run short;
with ``--samples 16`` the ray casting hides behind a longer RGB render).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "bench")]

from bench_render import make_catalog

METHODS = ("cycles", "raycast")


def render(kind: str, catalog: Path, out: Path, method: str, args) -> float:
    common = ["--resolution", args.resolution, "--samples", str(args.samples), "--denoiser", "none",
              "--depth", "ideal", "--device", "cpu", "--ground-truth", method, "--quiet"]
    extra = (["--views", str(args.views), "--visibility", args.visibility, "--candidates", "100", "--split", "all"]
             if kind == "benchmark" else
             ["--objects", args.dr_objects, "--scenes", str(args.dr_scenes), "--views", str(args.dr_views)])
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "pipeline", "render", kind, "--catalog", str(catalog), "--out", str(out),
                    *extra, *common], cwd=str(REPO), check=True)
    return time.perf_counter() - t0


def _png(p: Path) -> np.ndarray:
    from PIL import Image

    with Image.open(p) as im:
        return np.asarray(im)


def compare(a: Path, b: Path, split: str) -> dict:
    """Pixel and record differences between two written datasets of the same plan."""
    dz, only_one, mask_px, visib_px, masks, px_all = [], 0, 0, 0, 0, 0
    d_counts = {"px_count_all": [], "px_count_valid": [], "px_count_visib": [], "visib_fract": []}
    for scene in sorted((a / split).iterdir()):
        other = b / split / scene.name
        cams = json.loads((scene / "scene_camera.json").read_text())
        for p in sorted((scene / "depth_gt").glob("*.png")):
            scale = cams[str(int(p.stem))]["depth_scale"]
            da, db = _png(p).astype(np.float64) * scale, _png(other / "depth_gt" / p.name).astype(np.float64) * scale
            both = (da > 0) & (db > 0)
            dz.append(np.abs(da[both] - db[both]))
            only_one += int(((da > 0) != (db > 0)).sum())
            px_all += da.size
        for sub, counter in (("mask", "mask"), ("mask_visib", "visib")):
            for p in sorted((scene / sub).glob("*.png")):
                n = int((((_png(p) > 0)) != (_png(other / sub / p.name) > 0)).sum())
                if counter == "mask":
                    mask_px, masks = mask_px + n, masks + 1
                else:
                    visib_px += n
        ia, ib = (json.loads((s / "scene_gt_info.json").read_text()) for s in (scene, other))
        for im, entries in ia.items():
            for ea, eb in zip(entries, ib[im]):
                for k in d_counts:
                    d_counts[k].append(abs(float(ea[k]) - float(eb[k])))
    dz_all = np.concatenate(dz) if dz else np.zeros(1)
    return {"images_px": px_all, "depth_max_diff_mm": float(dz_all.max()), "depth_median_diff_mm": float(np.median(dz_all)),
            "depth_px_covered_by_one": only_one, "masks": masks, "mask_px_differing": mask_px,
            "mask_visib_px_differing": visib_px,
            **{f"max_diff_{k}": float(max(v)) if v else 0.0 for k, v in d_counts.items()},
            "instances_with_px_count_visib_diff": int(sum(v > 0 for v in d_counts["px_count_visib"])),
            "instances": len(d_counts["visib_fract"])}


def compare_raw(a: Path, b: Path) -> dict:
    """The raw frames (``gt.exr``: float depth and instance ids; ``amodal/``): depth on
    pixels both give the same instance, pixels whose id differs, amodal pixels differing."""
    from pipeline.scene.raw_frame import read_raw_frame

    dz, inst_bad, am_bad, n, far = [], 0, 0, 0, []
    for fa in sorted((a / ".poseforge" / "raw").glob("*/*/*")):
        ra, rb = read_raw_frame(fa, rgb=False), read_raw_frame(b / ".poseforge" / "raw" / fa.relative_to(a / ".poseforge" / "raw"), rgb=False)
        same = (ra.instance == rb.instance) & (ra.depth > 0) & (rb.depth > 0)
        dz.append(np.abs(ra.depth[same].astype(np.float64) - rb.depth[same]) * 1e3)
        far += [f"{fa.name} id {int(ra.instance[y, x])} px ({x}, {y}): {abs(float(ra.depth[y, x]) - float(rb.depth[y, x])) * 1e3:.1f} mm"
                for y, x in zip(*np.nonzero(same & (np.abs(ra.depth - rb.depth) > 1e-3)))]
        inst_bad += int((ra.instance != rb.instance).sum())
        am_bad += sum(int((ra.amodal[k] != rb.amodal[k]).sum()) for k in ra.amodal)
        n += ra.depth.size
    d = np.concatenate(dz) if dz else np.zeros(1)
    return {"px": n, "same_id_depth_max_mm": float(d.max()), "same_id_depth_median_mm": float(np.median(d)),
            "same_id_depth_p999_mm": float(np.quantile(d, 0.999)), "id_mismatch_px": inst_bad, "amodal_mismatch_px": am_bad,
            "same_id_px_over_1mm": far}


def validate(out: Path) -> dict:
    from pipeline.bop.validate import validate_dataset

    rep = validate_dataset(out)
    s = rep.stats
    return {"ok": rep.ok, "errors": len(rep.errors), "min_iou": float(min(s.iou)) if s.iou else None,
            "max_depth_median_mm": float(max(s.depth_median_mm)) if s.depth_median_mm else None,
            "instances": s.instances}


def timings(out: Path) -> dict:
    gt, total, n = 0.0, 0.0, 0
    for meta_path in sorted((out / ".poseforge" / "raw").glob("*/*/*/meta.json")):
        meta = json.loads(meta_path.read_text())
        rp = meta["render_passes"]
        gt += rp.get("gt", 0.0) + rp.get("amodal", 0.0) + rp.get("gt_raycast", 0.0)
        total += meta["timings"]["total"]
        n += 1
    return {"frames": n, "gt_s_per_image": gt / max(1, n), "frame_s_per_image": total / max(1, n)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--resolution", default="640x480")
    ap.add_argument("--samples", type=int, default=1)
    ap.add_argument("--views", type=int, default=1, help="benchmark views per object (8 objects)")
    ap.add_argument("--visibility", default="1,0.5")
    ap.add_argument("--dr-objects", default=None, help="catalog ids of the DR set (default: the first two)")
    ap.add_argument("--dr-scenes", type=int, default=2)
    ap.add_argument("--dr-views", type=int, default=3)
    ap.add_argument("--kinds", default="benchmark,dr")
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    print(f"load average at start: {os.getloadavg()[0]:.2f}", flush=True)
    figures: dict = {}
    with tempfile.TemporaryDirectory(prefix="pf_gt_methods_") as tmp:
        work = Path(tmp)
        catalog = make_catalog(work)
        if args.dr_objects is None:
            from pipeline.assets.catalog import Catalog

            args.dr_objects = ",".join(sorted(Catalog.load(catalog).records)[:2])
        for kind in args.kinds.split(","):
            split = "test" if kind == "benchmark" else "train_pbr"
            outs = {m: work / f"{kind}_{m}" for m in METHODS}
            fig = {"wall_s": {m: render(kind, catalog, outs[m], m, args) for m in METHODS}}
            fig["timing"] = {m: timings(outs[m]) for m in METHODS}
            fig["validate"] = {m: validate(outs[m]) for m in METHODS}
            fig["diff"] = compare(outs["cycles"], outs["raycast"], split)
            fig["raw_diff"] = r = compare_raw(outs["cycles"], outs["raycast"])
            figures[kind] = fig
            t, d, v = fig["timing"], fig["diff"], fig["validate"]
            print(f"{kind}: {t['cycles']['frames']} images {args.resolution}; GT s/image cycles "
                  f"{t['cycles']['gt_s_per_image']:.3f} vs raycast {t['raycast']['gt_s_per_image']:.3f}; frame s/image "
                  f"{t['cycles']['frame_s_per_image']:.3f} vs {t['raycast']['frame_s_per_image']:.3f}", flush=True)
            print(f"  depth_gt: max |d| {d['depth_max_diff_mm']:.3f} mm, median {d['depth_median_diff_mm']:.4f} mm, "
                  f"{d['depth_px_covered_by_one']} of {d['images_px']} px covered by one only; masks: "
                  f"{d['mask_px_differing']} amodal / {d['mask_visib_px_differing']} visible px differ over "
                  f"{d['masks']} instances; px_count_all max diff {d['max_diff_px_count_all']:.0f}, px_count_visib "
                  f"{d['max_diff_px_count_visib']:.0f} ({d['instances_with_px_count_visib_diff']} instances), "
                  f"visib_fract {d['max_diff_visib_fract']:.5f}", flush=True)
            print(f"  raw frames: depth on same-id pixels max {r['same_id_depth_max_mm']:.4f} mm, median "
                  f"{r['same_id_depth_median_mm'] * 1e3:.2f} um, p99.9 {r['same_id_depth_p999_mm'] * 1e3:.1f} um; "
                  f"{r['id_mismatch_px']} of {r['px']} px with another id; {r['amodal_mismatch_px']} amodal px differ; "
                  f"same-id px off by > 1 mm: {r['same_id_px_over_1mm']}",
                  flush=True)
            print("  validate: " + "; ".join(f"{m} ok={v[m]['ok']} errors={v[m]['errors']} min IoU {v[m]['min_iou']:.4f} "
                                            f"max depth median {v[m]['max_depth_median_mm']:.4f} mm" for m in METHODS),
                  flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
