"""poseforge against plain bpy on the same scenes, as interleaved A/B runs (issue 18).

For each recipe (``benchmark``: one object's views x visibility levels; ``dr``: one
object's scenes x views) and each setting (``near-free``: 128x96, 1 spp, no denoiser —
rendering nearly free, the CPU proxy of what a GPU exposes; ``full``: 640x480, 16 spp +
OIDN), every round runs, in an order that alternates between rounds so machine drift
cancels:

* **poseforge** end to end: ``poseforge render <recipe>`` in a fresh process and output
  folder (plan, render, annotate, write), once per ``--ground-truth`` method;
* **floor**: a fresh process with nothing but ``bpy`` rendering the very same scenes:
  it opens each scene's ``.blend`` (saved by the executor with its RGB settings, not
  timed) and renders its views, moving the camera and setting the view's lights, world
  and seed from the spec between renders (persistent data on, as a bare render loop
  would) on the device poseforge rendered RGB with; its pixels are compared with
  poseforge's ``rgb.png`` (equal on the CPU; on a GPU, rounding may differ).

Printed per run kind: seconds per image end to end and of the render stage alone (the
render job's wall time: no planning, writers overlapped), their ratios to the floor
(medians over rounds of the per-round ratio; and, immune to machine drift, the render
stage against poseforge's own RGB render calls plus the floor's per-image work besides
rendering — same scenes, same pixels, measured in the same run), the worker's CPU-side
seconds per image (everything but Blender's RGB render calls, plus the writer's
per-image work and the planning share), and the peak RSS per process kind — parent (the CLI:
planning and the job driver), worker (Blender), writer (scene writers), physics (DR drop
jobs) — read from ``/proc/<pid>/status`` ``VmHWM`` of the whole process tree while it
runs, against the floor process's own peak.

    .venv/bin/python bench/bench_floor_ab.py [--settings near-free,full] [--recipes benchmark,dr]
        [--rounds 2] [--ground-truth cycles,raycast] [--near-free-images 48,144] [--full-images 24]
        [--dr-scenes 1] [--device cpu|optix|...] [--plan-objects 1,4,8] [--plan-faces 100000]
        [--work DIR] [--json out.json]

``--plan-objects``: also the planning parent's peak RSS against the number of objects —
``plan_benchmark`` alone in a fresh process per count (the recipe's 500 candidate views,
``--near-free-images`` / 4 views x 4 visibility levels per object, 128x96), on the
sample catalog and, with ``--plan-faces N``, on a catalog of 8 large textured models
(>= N faces, 2048x2048 textures: the size of real scanned assets).

With two or more image counts per setting (``--near-free-images 48,144``, the default),
each round runs every kind at each count and the **marginal cost per image** is printed
too: (wall(N) − wall(n)) / (N − n), and its ratio to the floor's. What a run pays once
(process and Blender start, planning a DR scene, the final pass) cancels there; it is
printed apart, in seconds per run. On a GPU, rendering 40k images, the marginal cost is
what poseforge adds to every frame.

The load average is printed at start and end: on a shared machine (this one has 2 cores
and other jobs) wall times carry the neighbours' load; the A/B interleaving and the
per-round ratios are what to read.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "bench")]

from bench_render import make_catalog

#: The DR recipe's size per object (scene_templates/dr.yaml: 400 scenes x 100 views).
RECIPE_IMAGES, RECIPE_VIEWS = 40000, 100
SETTINGS = {"near-free": {"resolution": "128x96", "samples": 1, "denoiser": "none"},
            "full": {"resolution": "640x480", "samples": 16, "denoiser": "oidn"}}

_SAVE_BLENDS = r"""
import json, sys
import bpy
sys.path.insert(0, {repo!r})
from blender_addon.executor import Executor
specs = json.load(open({specs!r}))
ex = Executor(threads={threads})
for i, spec in specs:
    ex.save_blend(spec, {blends!r} + f"/{{i:04d}}.blend")
"""

#: The floor: plain bpy. A scene's first view opens its .blend; later views of the same
#: scene move the camera and set lights, world and seed (the pure conversions of
#: pipeline.core.frames give the matrices; nothing of the executor runs).
_FLOOR = r"""
import json, os, resource, sys, time
t_start = time.perf_counter()
import bpy
import numpy as np
from mathutils import Matrix
from PIL import Image
sys.path.insert(0, {repo!r})
from pipeline.core import frames
jobs, device = json.load(open(sys.argv[1])), sys.argv[2]
LIGHTS = {{"point": "POINT", "area": "AREA", "sun": "SUN", "spot": "SPOT"}}
out = {{"frames": []}}

def set_view(spec):
    sc = bpy.context.scene
    cam, c = spec["camera"], frames.blender_camera_from_K(spec["camera"]["K"], spec["camera"]["width"],
                                                         spec["camera"]["height"], 36.0)
    data = sc.camera.data
    for key in ("sensor_fit", "sensor_width", "lens", "shift_x", "shift_y"):
        setattr(data, key, c[key])
    data.clip_start, data.clip_end = cam["clip_start"], cam["clip_end"]
    sc.render.pixel_aspect_x, sc.render.pixel_aspect_y = c["pixel_aspect_x"], c["pixel_aspect_y"]
    sc.camera.matrix_world = Matrix(frames.opencv_camera_to_blender_matrix_world(cam["T_world_cam"]).tolist())
    for obj in [o for o in sc.objects if o.type == "LIGHT"]:
        d = obj.data
        bpy.data.objects.remove(obj, do_unlink=True)
        bpy.data.lights.remove(d)
    coll = bpy.data.collections["pf_scene"]
    for i, light in enumerate(spec["lights"]):
        d = bpy.data.lights.new(f"pf_light_{{i}}", LIGHTS[light["kind"]])
        d.energy, d.color = light["power"], light["color"][:3]
        if d.type == "SUN":
            d.angle = light["size"]
        elif d.type == "AREA":
            d.shape, d.size = "SQUARE", light["size"]
        else:
            d.shadow_soft_size = light["size"]
        obj = bpy.data.objects.new(f"pf_light_{{i}}", d)
        coll.objects.link(obj)
        obj.matrix_world = Matrix(frames.light_to_blender_matrix_world(light["T_world_light"]).tolist())
    bg = next(n for n in sc.world.node_tree.nodes if n.type == "BACKGROUND")
    bg.inputs["Color"].default_value = (*spec["world"]["color"][:3], 1.0)
    bg.inputs["Strength"].default_value = spec["world"]["strength"]
    sc.cycles.seed = spec["render"]["seed"]
    sc.view_settings.exposure = spec["render"]["exposure"]

for job in jobs:
    t0 = time.perf_counter()
    if job["blend"]:
        bpy.ops.wm.open_mainfile(filepath=job["blend"])
        bpy.context.scene.render.use_persistent_data = True
        if device != "CPU":  # the backend poseforge rendered RGB with
            prefs = bpy.context.preferences.addons["cycles"].preferences
            prefs.compute_device_type = device
            prefs.refresh_devices()
            for d in prefs.devices:
                d.use = d.type == device
            bpy.context.scene.cycles.device = "GPU"
    else:
        set_view(job["spec"])
    t1 = time.perf_counter()
    bpy.ops.render.render(write_still=False)
    t2 = time.perf_counter()
    png = os.path.join({tmp!r}, "floor.png")
    bpy.data.images["Render Result"].save_render(png, scene=bpy.context.scene)
    with Image.open(png) as im:
        px = np.asarray(im.convert("RGB"))
    with Image.open(job["ref"]) as im:
        ref = np.asarray(im.convert("RGB"))
    diff = np.abs(px.astype(int) - ref.astype(int))
    out["frames"].append({{"setup_s": t1 - t0, "render_s": t2 - t1, "equal": bool((diff == 0).all()),
                          "max_abs_diff": int(diff.max())}})
out["wall_s"] = time.perf_counter() - t_start
out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
print("@@floor " + json.dumps(out))
"""


# --- peak RSS of a process tree ------------------------------------------------------------
def _children(pid: int) -> list[int]:
    out = []
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as f:
                out += [int(c) for c in f.read().split()]
    except OSError:
        pass
    return out


def _status_hwm_mb(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def process_kind(cmdline: str, root: bool) -> str:
    """``parent`` | ``worker`` | ``physics`` | ``blender-job`` | ``writer`` | ``other``
    of one process of a poseforge run (its command line, NUL-separated parts joined by spaces)."""
    if root:
        return "parent"
    if "batch.py" in cmdline:
        return "worker" if " worker" in cmdline else "physics" if " physics" in cmdline else "blender-job"
    if "resource_tracker" in cmdline:
        return "other"
    if "multiprocessing" in cmdline:
        return "writer"
    return "other"


class TreePeakRSS:
    """Samples every process of the tree under ``pid`` each ``period_s`` and keeps each one's
    ``VmHWM`` (the kernel's own high-water mark, so sampling late loses nothing but the
    last growth of a process that exits between two samples); :meth:`peaks` → kind → MiB."""

    def __init__(self, pid: int, period_s: float = 0.05) -> None:
        self.pid, self.period_s = pid, period_s
        self.seen: dict[int, tuple[str, float]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            todo = [self.pid]
            while todo:
                pid = todo.pop()
                todo += _children(pid)
                hwm = _status_hwm_mb(pid)
                if hwm is None:
                    continue
                kind = self.seen.get(pid, (None, 0.0))[0]
                if kind is None:
                    try:
                        with open(f"/proc/{pid}/cmdline", "rb") as f:
                            kind = process_kind(f.read().replace(b"\0", b" ").decode(errors="replace"), pid == self.pid)
                    except OSError:
                        continue
                self.seen[pid] = (kind, max(hwm, self.seen.get(pid, (kind, 0.0))[1]))
            self._stop.wait(self.period_s)

    def stop(self) -> dict:
        self._stop.set()
        self._thread.join()
        return self.peaks()

    def peaks(self) -> dict:
        out: dict[str, float] = {}
        for kind, mb in self.seen.values():
            out[kind] = round(max(out.get(kind, 0.0), mb), 1)
        out.pop("other", None)
        return out


_PLAN = r"""
import json, sys
sys.path.insert(0, {repo!r})
from pipeline.planning.benchmark import plan_benchmark
plan = plan_benchmark({catalog!r}, overrides={overrides!r}, record_ids={ids!r})
hwm = next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmHWM:"))
print("@@plan " + json.dumps({{"images": len(plan.specs), "peak_rss_mb": hwm / 1024.0}}))
"""


def make_large_catalog(work: Path, faces: int, n: int = 8) -> Path:
    """A catalog of ``n`` large textured models (bench_ingest.large_mesh, >= ``faces``
    faces, a 2048x2048 texture each), ingested into ``work/large_<faces>/catalog``."""
    import numpy as np
    from bench_ingest import large_mesh
    from PIL import Image

    from pipeline.assets.ingest import collect_sources, ingest

    root = work / f"large_{faces}"
    if (root / "catalog" / "catalog.json").is_file():
        return root / "catalog"
    (root / "src").mkdir(parents=True, exist_ok=True)
    for i in range(n):
        mesh = large_mesh(faces, i)
        rng = np.random.default_rng(i)
        mesh.visual.material.image = Image.fromarray((rng.random((2048, 2048, 3)) * 255).astype(np.uint8))
        mesh.export(root / "src" / f"large_{i}.glb")
    items, failures = collect_sources([root / "src"])
    ingest(items, root / "catalog", workers=1, failures=failures)
    return root / "catalog"


def plan_peaks(catalog: Path, counts: list, views: int) -> dict:
    """Peak RSS (MiB) of a fresh process planning the first ``k`` objects of ``catalog``
    (the benchmark recipe; ``views`` views x 4 levels each), per ``k`` of ``counts``."""
    ids = sorted(json.loads((catalog / "catalog.json").read_text())["records"])
    overrides = {"views.n_views": views, "camera.resolution": [128, 96], "records.split": "all",
                 "visibility.levels": [1.0, 0.75, 0.5, 0.25]}
    out = {}
    for k in counts:
        code = _PLAN.format(repo=str(REPO), catalog=str(catalog), overrides=overrides, ids=ids[:k])
        t0 = time.perf_counter()
        res = subprocess.run([sys.executable, "-c", code], cwd=str(REPO), capture_output=True, text=True, check=True)
        fig = json.loads(next(line for line in res.stdout.splitlines() if line.startswith("@@plan "))[7:])
        out[k] = dict(fig, objects=min(k, len(ids)), wall_s=round(time.perf_counter() - t0, 1))
        print(f"  planning {out[k]['objects']} objects ({fig['images']} images): parent peak RSS "
              f"{fig['peak_rss_mb']:.0f} MB ({out[k]['wall_s']:.0f} s)", flush=True)
    return out


# --- runs --------------------------------------------------------------------------------
def poseforge_argv(recipe: str, catalog: Path, out: Path, setting: dict, gt: str, args, extra: dict) -> list:
    argv = [sys.executable, "-m", "pipeline", "render", recipe, "--catalog", str(catalog), "--out", str(out),
            "--objects", extra["object"], "--resolution", setting["resolution"], "--samples", str(setting["samples"]),
            "--denoiser", setting["denoiser"], "--ground-truth", gt, "--device", args.device, "--quiet"]
    n = setting["images"]
    if recipe == "benchmark":
        views = -(-n // 4)
        argv += ["--views", str(views), "--visibility", "1,0.75,0.5,0.25", "--candidates", "100", "--split", "all"]
    else:
        argv += ["--scenes", str(args.dr_scenes), "--views", str(-(-n // args.dr_scenes)),
                 "--textures-from", str(extra["textures"])]
        if extra.get("distractors"):
            argv += ["--distractors-from", str(extra["distractors"])]
    return argv


def run_poseforge(argv: list, out: Path) -> dict:
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, cwd=str(REPO), stdout=subprocess.DEVNULL)
    sampler = TreePeakRSS(proc.pid)
    code = proc.wait()
    wall = time.perf_counter() - t0
    peaks = sampler.stop()
    if code != 0:
        raise SystemExit(f"poseforge run failed ({code}): {' '.join(argv)}")
    summary = json.loads((out / "render_summary.json").read_text())
    job = summary["render_job"]
    n = max(1, summary["images_rendered"])
    metas = [json.loads(p.read_text()) for p in sorted((out / ".poseforge" / "raw").glob("*/*/*/meta.json"))]
    rgb = sum(m["render_passes"].get("rgb", 0.0) for m in metas)
    total = sum(m["timings"]["total"] for m in metas)
    writer = (summary.get("overlap") or {}).get("timing_s", {})
    writer_s = sum(v for k, v in writer.items() if k != "images")
    if job.get("peak_rss_mb"):  # the worker's own figure (getrusage): the sampler may miss a short-lived one
        peaks["worker"] = max(peaks.get("worker", 0.0), float(job["peak_rss_mb"]))
    return {
        "images": summary["images_rendered"], "wall_s": wall, "s_per_image": wall / n,
        "render_stage_s_per_image": summary["wall_s"]["rendering"] / n,
        "render_wall_s": summary["wall_s"]["rendering"],
        "planning_s_per_image": summary["wall_s"]["planning"] / n,
        "rgb_render_s_per_image": rgb / n,
        # what the worker does per image besides the RGB render calls (build, GT, reading, writing)
        "worker_cpu_side_s_per_image": (total - rgb) / n,
        "writer_s_per_image": writer_s / max(1, writer.get("images", n)),
        "gt_s_per_image": {k: sum(m["render_passes"].get(k, 0.0) for m in metas) / n
                           for k in ("gt", "amodal", "gt_raycast")},
        "scenes_reused": sum(bool(m.get("scene_reused")) for m in metas),
        "peak_rss_mb": peaks,
    }


def save_floor_scenes(out: Path, work: Path, tag: str, threads: int) -> list:
    """The floor's jobs for the frames of a poseforge run: a ``.blend`` for each spec that
    starts a scene (its static content differs from the previous spec's), the spec for the
    others, and poseforge's ``rgb.png`` of each."""
    from pipeline.scene.scene_spec import SceneSpec, static_content_key

    raw = out / ".poseforge" / "raw"
    frames_dirs = sorted(p.parent for p in raw.glob("*/*/*/meta.json"))
    blends = work / f"blends_{tag}"
    blends.mkdir(exist_ok=True)
    jobs, to_save, prev = [], [], None
    for i, d in enumerate(frames_dirs):
        spec = json.loads((d / "spec.json").read_text())
        key = static_content_key(SceneSpec.from_dict(spec))
        blend = str(blends / f"{i:04d}.blend") if key != prev else None
        if blend:
            to_save.append((i, spec))
        jobs.append({"blend": blend, "spec": spec, "ref": str(d / "rgb.png")})
        prev = key
    specs_path = blends / "specs.json"
    specs_path.write_text(json.dumps(to_save))
    code = _SAVE_BLENDS.format(repo=str(REPO), specs=str(specs_path), threads=threads, blends=str(blends))
    subprocess.run([sys.executable, "-c", code], cwd=str(REPO), check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    jobs_path = blends / "jobs.json"
    jobs_path.write_text(json.dumps(jobs))
    backend = (json.loads((out / "render_summary.json").read_text()).get("render_device") or {}).get("backend", "CPU")
    return [jobs_path, len(jobs), backend]


def run_floor(jobs_path: Path, n: int, backend: str = "CPU") -> dict:
    with tempfile.TemporaryDirectory(dir="/dev/shm" if os.path.isdir("/dev/shm") else None) as tmp:
        t0 = time.perf_counter()
        res = subprocess.run([sys.executable, "-c", _FLOOR.format(repo=str(REPO), tmp=tmp), str(jobs_path), backend],
                             cwd=str(REPO), capture_output=True, text=True, check=True)
        wall = time.perf_counter() - t0
    floor = json.loads(next(line for line in res.stdout.splitlines() if line.startswith("@@floor "))[8:])
    return {"images": n, "wall_s": wall, "s_per_image": wall / n,
            "render_s_per_image": sum(f["render_s"] for f in floor["frames"]) / n,
            "equal": all(f["equal"] for f in floor["frames"]),
            "max_abs_diff": max(f["max_abs_diff"] for f in floor["frames"]),
            "peak_rss_mb": {"floor": round(floor["peak_rss_mb"], 1)}}


def _fmt_rss(p: dict) -> str:
    return ", ".join(f"{k} {v:.0f}" for k, v in sorted(p.items()))


def run_case(recipe: str, setting_name: str, args, extra: dict, work: Path) -> dict:
    """Every round runs each kind at each image count of the setting (orders alternate
    between rounds); one summary per count, and the marginal cost per image when there
    are two or more counts."""
    counts = args.near_free_images if setting_name == "near-free" else args.full_images
    kinds = [f"poseforge-{gt}" for gt in args.ground_truth] + ["floor"]
    rounds: dict[int, list] = {n: [] for n in counts}
    jobs: dict[int, list] = {}
    for r in range(args.rounds):
        for n in counts if r % 2 == 0 else counts[::-1]:
            setting = dict(SETTINGS[setting_name], images=n)
            order = kinds if r % 2 == 0 else kinds[::-1]
            res = {}
            for kind in order:
                if kind == "floor":
                    if n in jobs:  # (else the floor goes last: its scenes come from poseforge's run)
                        res[kind] = run_floor(*jobs[n])
                    continue
                out = work / f"{recipe}_{setting_name}_{n}_{kind}_r{r}"
                if out.exists():
                    import shutil

                    shutil.rmtree(out)
                gt = kind.split("-", 1)[1]
                res[kind] = run_poseforge(poseforge_argv(recipe, extra["catalog"], out, setting, gt, args, extra), out)
                if n not in jobs:
                    from pipeline.jobs.backends import default_threads

                    jobs[n] = save_floor_scenes(out, work, f"{recipe}_{setting_name}_{n}", default_threads(1))
            if "floor" not in res:
                res["floor"] = run_floor(*jobs[n])
            rounds[n].append(res)
            line = "; ".join(f"{k} {v['s_per_image']:.3f} s/img" for k, v in res.items())
            print(f"  [{recipe} {setting_name} {n} images, round {r + 1}] {line}  (load {os.getloadavg()[0]:.1f})",
                  flush=True)
    out = {n: summarize(recipe, setting_name, dict(SETTINGS[setting_name], images=n), rounds[n], kinds,
                        args.dr_scenes) for n in counts}
    if len(counts) > 1:
        out["marginal"] = summarize_marginal(recipe, setting_name, rounds, kinds)
    return out


def summarize_marginal(recipe: str, setting_name: str, rounds: dict, kinds: list) -> dict:
    """What one more image costs, from the smallest and largest image counts of the same
    rounds: (wall(N) - wall(n)) / (N - n) per kind, so the costs paid once per run (process
    start, Blender start, planning a scene, the final pass) cancel out; the per-round ratio
    to the floor's marginal, medians over rounds. A GPU keeps paying only this part."""
    n, big = min(rounds), max(rounds)
    med = statistics.median

    def per_image(kind: str, key: str) -> list:
        return [(b[kind][key] - a[kind][key]) / (big - n) for a, b in zip(rounds[n], rounds[big])]

    def fixed(kind: str) -> float:
        return med([a[kind]["wall_s"] - n * m for a, m in zip(rounds[n], per_image(kind, "wall_s"))])

    floor = per_image("floor", "wall_s")
    print(f"{recipe}, {setting_name}: marginal cost per image ({n} → {big} images, {len(floor)} rounds): "
          f"floor (plain bpy) {med(floor):.4f} s/img, {fixed('floor'):.2f} s once per run")
    out = {"images": [n, big], "floor_s_per_image": med(floor), "floor_fixed_s": fixed("floor")}
    for kind in kinds[:-1]:
        pf = per_image(kind, "wall_s")
        stage = per_image(kind, "render_wall_s")
        ratio = med([p / f for p, f in zip(pf, floor)])
        out[kind] = {"s_per_image": med(pf), "ratio": ratio, "render_stage_s_per_image": med(stage),
                     "fixed_s": fixed(kind)}
        print(f"  {kind}: {med(pf):.4f} s/img end to end, ratio {ratio:.2f} (render stage {med(stage):.4f} s/img); "
              f"{fixed(kind):.2f} s once per run")
    return out


def summarize(recipe, setting_name, setting, rounds, kinds, scenes: int = 1) -> dict:
    med = lambda xs: statistics.median(xs)
    floor = [r["floor"] for r in rounds]
    print(f"{recipe}, {setting_name} ({setting['resolution']}, {setting['samples']} spp, denoiser "
          f"{setting['denoiser']}, {floor[0]['images']} images, {len(rounds)} rounds):")
    print(f"  floor (plain bpy): {med([f['s_per_image'] for f in floor]):.3f} s/img end to end "
          f"(render calls {med([f['render_s_per_image'] for f in floor]):.3f}); pixels equal to poseforge's: "
          f"{all(f['equal'] for f in floor)} (max |diff| {max(f['max_abs_diff'] for f in floor)}); "
          f"peak RSS {med([f['peak_rss_mb']['floor'] for f in floor]):.0f} MB")
    out = {"setting": setting, "rounds": rounds, "floor_s_per_image": med([f["s_per_image"] for f in floor])}
    for kind in kinds[:-1]:
        runs = [r[kind] for r in rounds]
        ratio = med([r[kind]["s_per_image"] / r["floor"]["s_per_image"] for r in rounds])
        ratio_render = med([r[kind]["render_stage_s_per_image"] / r["floor"]["s_per_image"] for r in rounds])
        peaks = {k: max(r["peak_rss_mb"].get(k, 0.0) for r in runs) for k in set().union(*(r["peak_rss_mb"] for r in runs))}
        floor_peak = max(f["peak_rss_mb"]["floor"] for f in floor)
        cpu_side = med([r["worker_cpu_side_s_per_image"] + r["writer_s_per_image"] for r in runs])
        out[kind] = {"ratio_end_to_end": ratio, "ratio_render_stage": ratio_render, "peak_rss_mb": peaks,
                     "cpu_side_s_per_image": cpu_side}
        # Drift-free: poseforge's own render calls stand for the floor's (same scenes, same
        # pixels), plus what the floor does besides rendering (open, set the view, save).
        floor_other = med([f["s_per_image"] - f["render_s_per_image"] for f in floor])
        same_run = med([r["render_stage_s_per_image"] / (r["rgb_render_s_per_image"] + floor_other) for r in runs])
        out[kind]["ratio_render_stage_same_run"] = same_run
        print(f"  {kind}: {med([r['s_per_image'] for r in runs]):.3f} s/img end to end, ratio {ratio:.2f}; "
              f"render stage {med([r['render_stage_s_per_image'] for r in runs]):.3f} s/img, ratio {ratio_render:.2f} "
              f"(drift-free, against its own render calls + the floor's {floor_other:.3f} s/img besides rendering: "
              f"{same_run:.2f}); planning {med([r['planning_s_per_image'] for r in runs]):.3f} s/img")
        gt = {k: med([r["gt_s_per_image"][k] for r in runs]) for k in runs[0]["gt_s_per_image"]}
        print(f"    per image: RGB render calls {med([r['rgb_render_s_per_image'] for r in runs]):.3f} s, worker besides "
              f"RGB {med([r['worker_cpu_side_s_per_image'] for r in runs]):.3f} s (GT: "
              + ", ".join(f"{k} {v:.3f}" for k, v in gt.items() if v) + f"), writer {med([r['writer_s_per_image'] for r in runs]):.3f} s"
              f" -> CPU-side {cpu_side:.3f} s (+ planning); scenes kept for the next view: "
              f"{runs[0]['scenes_reused']} of {runs[0]['images']}")
        print(f"    peak RSS MB: {_fmt_rss(peaks)} (floor {floor_peak:.0f}; largest "
              f"+{max(peaks.values()) - floor_peak:.0f} MB)")
        if recipe == "dr":
            # the recipe's 400 scenes x 100 views: planning per scene spread over 100 views
            per_scene = med([r["planning_s_per_image"] for r in runs]) * runs[0]["images"] / scenes
            per_image = med([r["render_stage_s_per_image"] for r in runs]) + per_scene / RECIPE_VIEWS
            out[kind]["recipe_40k_hours_this_machine"] = RECIPE_IMAGES * per_image / 3600.0
            print(f"    40k-image recipe on this machine: {RECIPE_IMAGES * per_image / 3600.0:.1f} h (render stage "
                  f"+ planning {per_scene:.1f} s per scene / {RECIPE_VIEWS} views); CPU-side work per image "
                  f"{cpu_side + per_scene / RECIPE_VIEWS:.3f} s")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--settings", default="near-free,full")
    ap.add_argument("--recipes", default="benchmark,dr")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--ground-truth", default="cycles,raycast", help="poseforge --ground-truth methods to run")
    ap.add_argument("--near-free-images", default="48,144",
                    help="image counts (two or more: the marginal cost per image is printed too)")
    ap.add_argument("--full-images", default="24")
    ap.add_argument("--dr-scenes", type=int, default=1, help="DR scenes (the images are split over them)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--work", help="working folder (default: a temporary one)")
    ap.add_argument("--plan-objects", default="", help="also planning's peak RSS for these object counts, e.g. 1,4,8")
    ap.add_argument("--plan-faces", type=int, default=0,
                    help="--plan-objects on large textured models of this many faces too (0: samples only)")
    ap.add_argument("--json", help="write the figures here too")
    args = ap.parse_args(argv)
    args.ground_truth = [g for g in args.ground_truth.split(",") if g]
    args.near_free_images = [int(n) for n in args.near_free_images.split(",") if n]
    args.full_images = [int(n) for n in args.full_images.split(",") if n]
    work = Path(args.work or tempfile.mkdtemp(prefix="pf_bench_floor_ab_"))
    work.mkdir(parents=True, exist_ok=True)
    catalog = work / "catalog" if (work / "catalog" / "catalog.json").is_file() else make_catalog(work)
    ids = sorted(json.loads((catalog / "catalog.json").read_text())["records"])
    extra = {"catalog": catalog, "object": ids[0]}
    recipes = [r for r in args.recipes.split(",") if r]
    if "dr" in recipes:
        from pipeline.assets.dr_samples import write_bop_models, write_texture_library
        from pipeline.core.errors import InputError

        extra["textures"] = write_texture_library(work / "textures")
        try:
            extra["distractors"] = write_bop_models(work / "bop")
        except InputError:
            extra["distractors"] = None
    print(f"load average at start: {os.getloadavg()}; {os.cpu_count()} CPUs (shared with other jobs); "
          f"object {extra['object']}; work folder {work}", flush=True)
    figures = {"load_start": os.getloadavg(), "cpus": os.cpu_count()}
    for setting in [s for s in args.settings.split(",") if s and args.rounds > 0]:  # (--rounds 0: planning alone)
        for recipe in recipes:
            figures[f"{recipe}/{setting}"] = run_case(recipe, setting, args, extra, work)
    counts = [int(c) for c in args.plan_objects.split(",") if c]
    if counts:
        views = -(-max(args.near_free_images) // 4)
        print(f"planning alone (benchmark recipe, 500 candidates, {views} views x 4 levels per object, 128x96):")
        print(" sample catalog (textured, <= 1.3k faces):")
        figures["plan_peak_rss/samples"] = plan_peaks(catalog, counts, views)
        if args.plan_faces:
            large = make_large_catalog(work, args.plan_faces)
            print(f" large models (>= {args.plan_faces} faces, 2048x2048 textures):")
            figures[f"plan_peak_rss/large_{args.plan_faces}"] = plan_peaks(large, counts, views)
    figures["load_end"] = os.getloadavg()
    print(f"load average at end: {figures['load_end']}")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
