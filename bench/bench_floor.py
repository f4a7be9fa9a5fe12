"""poseforge against the floor: plain Blender rendering the very same scenes.

1. ``poseforge render benchmark`` renders N images of the built-in sample catalog
   (textured GLBs, procedural supports, occluders, lights) at ``--resolution`` /
   ``--samples`` (OIDN as the template says), once with ``--depth ideal`` and once with
   ``--depth parametric`` (each a fresh process and output folder: plan, render, write).
2. The same specs are built by the executor and saved as ``.blend`` files with their
   RGB render settings (:meth:`blender_addon.executor.Executor.save_blend`, not timed).
3. A fresh process with nothing but ``bpy`` opens each ``.blend``, renders RGB and
   saves it; its pixels are compared with poseforge's ``rgb.png`` (they must be equal).
4. Printed: seconds per image end to end and peak RSS (poseforge's worker vs the bare
   process), and their ratios poseforge / floor (target ≤ 1.05 on the CPU, and peak RSS
   ≤ floor + 100 MB).
5. Ground-truth options on the same frames: what the executor's Cycles GT passes cost
   (depth/ids at 1 spp + one amodal pass per target) against Embree ray casting of the
   same meshes at pixel centres, and how far apart they are.

    .venv/bin/python bench/bench_floor.py [--images 3] [--device cpu] [--ground-truth cycles|raycast]
                                          [--json out.json]

The machine's load average is printed: figures taken while other jobs run are noisy.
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

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "bench")]

from bench_render import make_catalog

_SAVE_BLENDS = r"""
import json, sys
import bpy
sys.path.insert(0, {repo!r})
from blender_addon.executor import Executor
plan = json.load(open({plan!r}))
ex = Executor(threads={threads}, device={device!r})
for i, spec in enumerate(plan["specs"]):
    ex.save_blend(spec, {blends!r} + f"/{{i:04d}}.blend")
"""

_FLOOR = r"""
import json, os, resource, sys, time
t_start = time.perf_counter()
import bpy
import numpy as np
from PIL import Image
blends, refs, device = json.loads(sys.argv[1]), json.loads(sys.argv[2]), sys.argv[3]
out = {{"frames": []}}
for blend, ref in zip(blends, refs):
    t0 = time.perf_counter()
    bpy.ops.wm.open_mainfile(filepath=blend)
    sc = bpy.context.scene
    if device != "CPU":
        prefs = bpy.context.preferences.addons["cycles"].preferences
        prefs.compute_device_type = device
        prefs.refresh_devices()
        for d in prefs.devices:
            d.use = d.type == device
    t1 = time.perf_counter()
    bpy.ops.render.render(write_still=False)
    t2 = time.perf_counter()
    png = os.path.join({tmp!r}, "floor.png")
    bpy.data.images["Render Result"].save_render(png, scene=sc)
    with Image.open(png) as im:
        px = np.asarray(im.convert("RGB"))
    with Image.open(ref) as im:
        ref_px = np.asarray(im.convert("RGB"))
    diff = np.abs(px.astype(int) - ref_px.astype(int))
    out["frames"].append({{"open_s": t1 - t0, "render_s": t2 - t1, "equal": bool((diff == 0).all()),
                          "max_abs_diff": int(diff.max())}})
out["wall_s"] = time.perf_counter() - t_start
out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
print("@@floor " + json.dumps(out))
"""


def run_poseforge(catalog: Path, out: Path, args, depth: str) -> dict:
    argv = [sys.executable, "-m", "pipeline", "render", "benchmark", "--catalog", str(catalog), "--out", str(out),
            "--objects", args.objects, "--views", str(args.views), "--visibility", args.visibility,
            "--candidates", "100", "--resolution", args.resolution, "--samples", str(args.samples),
            "--depth", depth, "--split", "all", "--device", args.device, "--ground-truth", args.ground_truth, "--quiet"]
    t0 = time.perf_counter()
    subprocess.run(argv, cwd=str(REPO), check=True)
    wall = time.perf_counter() - t0
    summary = json.loads((out / "render_summary.json").read_text())
    job = summary["render_job"]
    frames = job["slowest_frames"]
    return {"images": summary["images_rendered"], "wall_s": wall, "s_per_image": wall / max(1, summary["images_rendered"]),
            "peak_rss_mb": job.get("peak_rss_mb", 0.0), "rss_after_mb": job.get("worker_rss_mb", {}),
            "render_call_s": job["seconds"]["render"], "device": summary.get("render_device"),
            "writer_ms_per_image": {k: round(v / max(1, summary["images_written"]) * 1e3, 1)
                                    for k, v in (summary.get("overlap") or {}).get("timing_s", {}).items() if k != "images"},
            "slowest_frame_s": frames[0]["seconds"] if frames else None}


def gt_options(out: Path) -> dict:
    """Ground-truth cost of the Cycles passes the executor rendered (from the frames'
    meta) against Embree ray casting of the same specs at pixel centres, and how far
    apart their depth / ids / amodal masks are."""
    import numpy as np

    from pipeline.geometry.raycast import RaycastScene
    from pipeline.geometry.spec_geometry import object_mesh, raycast_scene_for_spec
    from pipeline.scene.raw_frame import read_raw_frame
    from pipeline.scene.scene_spec import SceneSpec

    cyc_gt = cyc_am = rgb = ray_s = 0.0
    dz_all, inst_bad, am_bad, n = [], 0, 0, 0
    for frame_dir in sorted((out / ".poseforge" / "raw").glob("*/*/*")):
        meta = json.loads((frame_dir / "meta.json").read_text())
        passes = meta["render_passes"]
        cyc_gt += passes.get("gt", 0.0)
        cyc_am += passes.get("amodal", 0.0)
        rgb += passes.get("rgb", 0.0)
        spec = SceneSpec.from_dict(json.loads((frame_dir / "spec.json").read_text()))
        cam = spec.camera
        K, T = np.asarray(cam.K), np.asarray(cam.T_world_cam)
        t0 = time.process_time()
        res = raycast_scene_for_spec(spec).render(K, T, cam.width, cam.height)
        amodal = {o.instance_id: RaycastScene([object_mesh(o)], [np.asarray(o.T_world_object)], [o.instance_id])
                  .render(K, T, cam.width, cam.height).depth > 0 for o in spec.targets}
        ray_s += time.process_time() - t0
        frame = read_raw_frame(frame_dir, rgb=False)
        same = (frame.instance == res.instance) & (frame.depth > 0)  # edge pixels that differ are counted apart
        dz_all.append(np.abs(frame.depth[same] - res.depth[same]).astype(np.float64) * 1e3)
        inst_bad += int((frame.instance != res.instance).sum())
        am_bad += sum(int((frame.amodal[k] != v).sum()) for k, v in amodal.items() if k in frame.amodal)
        n += 1
    n = max(1, n)
    dz = np.concatenate(dz_all) if dz_all else np.zeros(1)
    return {"images": n, "cycles_gt_s": (cyc_gt + cyc_am) / n, "cycles_depth_ids_s": cyc_gt / n,
            "cycles_amodal_s": cyc_am / n, "rgb_s": rgb / n,
            "cycles_share_of_frame": (cyc_gt + cyc_am) / max(1e-9, cyc_gt + cyc_am + rgb), "raycast_s": ray_s / n,
            "median_depth_diff_mm": float(np.median(dz)), "max_depth_diff_mm": float(dz.max()), "instance_mismatch_px": inst_bad, "amodal_mismatch_px": am_bad}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=int, default=3, help="images per run (views x visibility levels of one object)")
    ap.add_argument("--resolution", default="640x480")
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--device", default="cpu", help="poseforge --device (the floor renders on the same backend)")
    ap.add_argument("--ground-truth", choices=("cycles", "raycast"), default="cycles",
                    help="poseforge --ground-truth (raycast: no GT renders in the worker)")
    ap.add_argument("--work", help="working folder (default: a temporary one)")
    ap.add_argument("--json", help="write the figures here too")
    args = ap.parse_args(argv)
    levels = ["1", "0.75", "0.5", "0.25"]
    args.views = max(1, -(-args.images // len(levels)))
    args.visibility = ",".join(levels[: min(len(levels), args.images)])
    work = Path(args.work or tempfile.mkdtemp(prefix="pf_bench_floor_"))
    catalog = make_catalog(work) if not (work / "catalog" / "catalog.json").is_file() else work / "catalog"
    ids = sorted(json.loads((catalog / "catalog.json").read_text())["records"])
    args.objects = ids[0]
    print(f"load average at start: {os.getloadavg()}; {os.cpu_count()} CPUs; {args.images} images at "
          f"{args.resolution}, {args.samples} spp, device {args.device}, object {args.objects}")

    figures = {"load_start": os.getloadavg()}
    for depth in ("ideal", "parametric"):
        figures[depth] = run_poseforge(catalog, work / f"pf_{depth}", args, depth)
    # The scenes as .blend files (the same specs; threads as poseforge's single worker used).
    plan_path = work / "pf_ideal" / ".poseforge" / "plan.json"
    plan = json.loads(plan_path.read_text())
    blends = work / "blends"
    blends.mkdir(exist_ok=True)
    from pipeline.jobs.backends import default_threads

    threads = default_threads(1)
    code = _SAVE_BLENDS.format(repo=str(REPO), plan=str(plan_path), threads=threads, device=args.device, blends=str(blends))
    subprocess.run([sys.executable, "-c", code], cwd=str(REPO), check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    blend_files = [str(blends / f"{i:04d}.blend") for i in range(len(plan["specs"]))]
    refs = []
    for s in plan["specs"]:
        f = s["frame"]
        refs.append(str(work / "pf_ideal" / ".poseforge" / "raw" / f["split"] / f"{int(f['scene_id']):06d}"
                        / f"{int(f['im_id']):06d}" / "rgb.png"))
    backend = (figures["ideal"]["device"] or {}).get("backend", "CPU")
    with tempfile.TemporaryDirectory(dir="/dev/shm" if os.path.isdir("/dev/shm") else None) as tmp:
        res = subprocess.run([sys.executable, "-c", _FLOOR.format(tmp=tmp), json.dumps(blend_files), json.dumps(refs),
                              backend], cwd=str(REPO), capture_output=True, text=True, check=True)
    floor = json.loads(next(line for line in res.stdout.splitlines() if line.startswith("@@floor "))[8:])
    n = len(floor["frames"])
    floor["s_per_image"] = floor["wall_s"] / n
    floor["render_s_per_image"] = sum(f["render_s"] for f in floor["frames"]) / n
    figures["floor"] = floor
    figures["load_end"] = os.getloadavg()

    equal = all(f["equal"] for f in floor["frames"])
    print(f"pixels equal to poseforge's rgb.png: {equal} "
          f"(max |diff| {max(f['max_abs_diff'] for f in floor['frames'])} over {n} images)")
    print(f"floor (plain bpy, fresh process): {floor['s_per_image']:.2f} s/image end to end "
          f"(render calls {floor['render_s_per_image']:.2f}), peak RSS {floor['peak_rss_mb']:.0f} MB")
    for depth in ("ideal", "parametric"):
        p = figures[depth]
        print(f"poseforge --depth {depth:<10}: {p['s_per_image']:.2f} s/image end to end "
              f"(plan + render + write, {p['images']} images), worker peak RSS {p['peak_rss_mb']:.0f} MB; "
              f"ratio wall {p['s_per_image'] / floor['s_per_image']:.3f}, "
              f"peak RSS {p['peak_rss_mb'] / max(1.0, floor['peak_rss_mb']):.3f} "
              f"(+{p['peak_rss_mb'] - floor['peak_rss_mb']:.0f} MB); writer per image {p['writer_ms_per_image']} ms")
    if backend != "CPU":
        print(f"images per second on {backend}: poseforge {1.0 / figures['ideal']['s_per_image']:.2f}, "
              f"floor {1.0 / floor['s_per_image']:.2f}")
    figures["ground_truth"] = gt_options(work / "pf_ideal")
    g = figures["ground_truth"]
    print(f"ground truth per image: Cycles passes {g['cycles_gt_s']:.3f} s (depth/ids {g['cycles_depth_ids_s']:.3f} + "
          f"amodal {g['cycles_amodal_s']:.3f}; RGB render {g['rgb_s']:.2f} s, GT = {g['cycles_share_of_frame']:.1%} of the "
          f"frame) vs Embree ray casting {g['raycast_s']:.3f} s on one core; depth |diff| median {g['median_depth_diff_mm']:.5f} / max {g['max_depth_diff_mm']:.4f} mm "
          f"(pixels with the same id), "
          f"instance mismatches {g['instance_mismatch_px']} px, amodal mismatches {g['amodal_mismatch_px']} px")
    print(f"load average at end: {figures['load_end']}")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))
    return 0 if equal else 1


if __name__ == "__main__":
    sys.exit(main())
