"""Depth-model benchmark (RealSense D415 profile): prints figures, saves a plot.

* parametric: ms per 640x480 frame, with and without the ray-cast occlusion shadows, on
  a tabletop spec (support + 3 objects) — the same geometry every frame (the views of
  one scene: the ray-cast scene is kept) and a new one every frame (a benchmark recipe's
  views, each with its own occluder) — on the views of a real benchmark plan (a catalog
  mesh, an occluder per view; issue 18's target: <= 40 ms per image) and on a "comb" (a
  wall behind 12 thin bars: ~25 % of the pixels in shadow, the worst case for the
  shadow rays);
* active stereo: the extra cost per frame — two IR renders (640x360, the D415's half
  mode) and the matching/registration — against the RGB render of the same spec;
* RMS depth error against distance on a fronto-parallel wall, both models against the
  formula σ_z = z² σ_d / (f B), saved as ``bench/out/depth_rms_vs_distance.png``.

Run: ``.venv/bin/python bench/bench_depth.py`` (needs the bpy wheel for active stereo).
"""
import itertools
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

from pipeline.core.frames import look_at_opencv
from pipeline.geometry.spec_geometry import raycast_scene_for_spec
from pipeline.scene.raw_frame import RawFrame, read_raw_frame
from pipeline.scene.scene_spec import SceneSpec
from pipeline.sensors import get_depth_model

OUT = REPO / "bench" / "out"
W, H = 640, 480


def median_ms(fn, n=20):
    """Median wall time of ``fn()`` in ms (after one warm-up call); on a shared machine
    :data:`LAST_MIN_MS` (the fastest run) shows the unloaded cost."""
    global LAST_MIN_MS
    fn()
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    LAST_MIN_MS = 1000.0 * float(np.min(times))
    return 1000.0 * float(np.median(times))


LAST_MIN_MS = 0.0


def tabletop_spec(samples=16) -> dict:
    from spec_fixtures import make_spec

    d = make_spec(width=W, height=H, fx=600.0, fy=600.0, cx=319.5, cy=239.5, samples=samples, denoiser=None)
    d["passes"] = ["rgb", "depth", "instance"]
    return d


def wall_spec_dict(z: float, width=W, height=H, f=600.0) -> dict:
    return {
        "spec_version": 1, "frame": {"split": "bench", "scene_id": 1, "im_id": int(z * 1000)},
        "camera": {"K": [[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]], "width": width, "height": height,
                   "T_world_cam": look_at_opencv((0, 0, 0), (0, 0, -1)).tolist(), "clip_end": 50.0},
        "objects": [{"instance_id": 1, "role": "target", "source": "primitive", "shape": "box", "size": [20, 20, 0.02],
                     "T_world_object": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, -z - 0.01], [0, 0, 0, 1]],
                     "material": {"kind": "principled", "params": {"base_color": [0.7, 0.7, 0.7], "roughness": 0.8}}}],
        "lights": [{"kind": "point", "T_world_light": [[1, 0, 0, 0.3], [0, 1, 0, 0.5], [0, 0, 1, 0], [0, 0, 0, 1]],
                    "power": 20.0, "size": 0.05}],
        "world": {"color": [0.2, 0.2, 0.2], "strength": 0.5},
        "render": {"samples": 2, "denoiser": None, "seed": 0, "max_bounces": 2},
        "passes": ["depth", "instance"],
    }


def gt_frame(spec: SceneSpec) -> RawFrame:
    c = spec.camera
    res = raycast_scene_for_spec(spec).render(c.K, c.T_world_cam, c.width, c.height)
    return RawFrame(rgb=None, depth=res.depth.astype(np.float32), instance=res.instance)


def comb_spec(n_bars=12) -> dict:
    """A wall 1.2 m away behind ``n_bars`` thin bars (4-8 mm, 0.5-0.65 m): thin shadows."""
    from pipeline.core.frames import make_transform
    from pipeline.core.symmetry import axis_rotation

    d = wall_spec_dict(1.2)
    for i in range(n_bars):
        x = -0.4 + 0.8 * i / (n_bars - 1)
        d["objects"].append({"instance_id": 10 + i, "role": "occluder", "source": "primitive",
                             "shape": "box" if i % 2 else "cylinder", "size": [0.004 + 0.002 * (i % 3), 0.6, 0.004 + 0.002 * (i % 3)],
                             "T_world_object": make_transform(axis_rotation([0, 0, 1], 0.1 * (i % 5 - 2)), [x, 0.0, -0.5 - 0.05 * (i % 4)]).tolist()})
    return d


def bench_parametric():
    model = get_depth_model("parametric")
    no_shadow = get_depth_model("parametric", model.profile, shadows=False)
    rng = np.random.default_rng(0)
    spec = SceneSpec.from_dict(tabletop_spec())
    frame = gt_frame(spec)
    # A second spec, its occluder 1 mm away: alternating makes every frame's geometry new.
    moved = SceneSpec.from_dict(tabletop_spec())
    moved.objects[2].T_world_object[0][3] += 0.001
    alternate = itertools.cycle([spec, moved])
    full = median_ms(lambda: model.simulate(frame, spec, rng), n=40)
    full_min = LAST_MIN_MS
    new_geometry = median_ms(lambda: model.simulate(frame, next(alternate), rng), n=40)
    new_min = LAST_MIN_MS
    bare = median_ms(lambda: no_shadow.simulate(frame, spec, rng), n=40)
    bare_min = LAST_MIN_MS
    build = median_ms(lambda: raycast_scene_for_spec(spec), n=10)
    valid = (model.simulate(frame, spec, rng) > 0)[frame.depth > 0].mean()
    print(f"parametric 640x480 tabletop: {full:.1f} ms/frame median ({full_min:.1f} fastest) with shadows, "
          f"{new_geometry:.1f} ms ({new_min:.1f}) with new geometry every frame (ray-cast scene build {build:.1f} ms), "
          f"{bare:.1f} ms ({bare_min:.1f}) without shadows; valid {100 * valid:.1f} % of surface pixels")
    bench_benchmark_views(model, rng)
    comb = SceneSpec.from_dict(comb_spec())
    comb_frame = gt_frame(comb)
    thin = median_ms(lambda: model.simulate(comb_frame, comb, rng), n=20)
    thin_min = LAST_MIN_MS
    shadowed = model.shadow_mask(comb_frame.depth, comb).mean()
    print(f"parametric 640x480 comb (12 thin bars, {100 * shadowed:.0f} % of the pixels in shadow): {thin:.1f} ms/frame "
          f"median ({thin_min:.1f} fastest) with shadows")


def bench_benchmark_views(model, rng) -> None:
    """The parametric model on the 640x480 views of a benchmark plan (one catalog mesh,
    each view its own occluder: new geometry every frame), cycled; median of 48."""
    from benchmark_fixtures import make_catalog

    from pipeline.planning.benchmark import plan_benchmark

    with tempfile.TemporaryDirectory(prefix="pf_bench_depth_") as tmp:
        plan = plan_benchmark(make_catalog(Path(tmp) / "cat", ("lpart",)),
                              overrides={"views.n_views": 6, "views.n_candidates": 60, "camera.resolution": [W, H]})
        views = itertools.cycle([(gt_frame(s), s) for s in plan.specs])
        ms = median_ms(lambda: model.simulate(*next(views), rng), n=48)
    print(f"parametric 640x480 benchmark views ({len(plan.specs)} views of a catalog mesh, an occluder per view): "
          f"{ms:.1f} ms/frame median ({LAST_MIN_MS:.1f} fastest) with shadows (target <= 40 ms per image)")


def bench_active_stereo(executor, tmp: Path):
    model = get_depth_model("active-stereo", samples=8, pattern_dir=tmp)
    spec = SceneSpec.from_dict(tabletop_spec(samples=16))
    spec.ir = model.ir_spec(spec)
    spec.passes.append("ir")
    timings = []
    for i in range(3):
        meta = executor.execute(spec.to_dict(), tmp / f"frame{i}")
        timings.append(meta["render_passes"])
    frame = read_raw_frame(tmp / "frame0")
    rng = np.random.default_rng(0)
    match = median_ms(lambda: model.simulate(frame, spec, rng), n=5)
    rgb = np.median([t["rgb"] for t in timings])
    ir = np.median([t["ir"] for t in timings])
    depth = model.simulate(frame, spec, rng)
    ok = (depth > 0) & (frame.depth > 0)
    err = np.abs(depth[ok] - frame.depth[ok])
    print(f"active stereo: RGB render 640x480 @16 spp {rgb:.2f} s; IR pair 2x 640x360 @8 spp {ir:.2f} s "
          f"({100 * ir / rgb:.0f} % of the RGB render); SGM + refinement + registration {match:.0f} ms; "
          f"extra per frame {ir + match / 1000:.2f} s")
    print(f"active stereo tabletop: valid {100 * ok.sum() / (frame.depth > 0).sum():.1f} % of surface pixels, "
          f"median |error| {1000 * np.median(err):.1f} mm")


def bench_rms_curve(executor, tmp: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    param = get_depth_model("parametric")
    p = param.profile
    p.fx_ir * p.baseline_m
    fine = dict(p.data, depth=dict(p["depth"], unit_m=0.0001))
    param_fine = get_depth_model("parametric", fine)
    z_par = np.array([0.45, 0.6, 0.8, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0])
    rms_par, rms_par_mm = [], []
    for z in z_par:
        spec = SceneSpec.from_dict(wall_spec_dict(z))
        frame = gt_frame(spec)
        for m, out in ((param_fine, rms_par), (param, rms_par_mm)):
            d = m.simulate(frame, spec, np.random.default_rng(0))
            v = d > 0
            out.append(float(np.sqrt(np.mean((d[v] - frame.depth[v]) ** 2))))
    act = get_depth_model("active-stereo", samples=8, pattern_dir=tmp)
    z_act = np.array([0.5, 0.75, 1.0, 1.5, 2.0, 3.0])
    rms_act, valid_act = [], []
    for z in z_act:
        spec = SceneSpec.from_dict(wall_spec_dict(z, 320, 240, 300.0))
        spec.ir = act.ir_spec(spec)
        spec.passes.append("ir")
        executor.execute(spec.to_dict(), tmp / f"wall_{z}")
        frame = read_raw_frame(tmp / f"wall_{z}")
        d = act.simulate(frame, spec, np.random.default_rng(0))
        v = d > 0
        rms_act.append(float(np.sqrt(np.mean((d[v] - frame.depth[v]) ** 2))))
        valid_act.append(float(v.mean()))
    formula = lambda z, sd, f: z ** 2 * sd / (f * p.baseline_m)
    zz = np.linspace(0.4, 4.0, 100)
    f_half = p.fx_ir * act.ir_scale
    sd_act = np.median(np.array(rms_act) * f_half * p.baseline_m / z_act ** 2)
    print("RMS vs distance (parametric, 0.1 mm output): " + ", ".join(
        f"{z:.2f} m: {1000 * r:.2f} mm (formula {1000 * formula(z, 0.08, p.fx_ir):.2f})" for z, r in zip(z_par, rms_par)))
    print("RMS vs distance (parametric, 1 mm output): " + ", ".join(
        f"{z:.2f} m: {1000 * r:.2f} mm" for z, r in zip(z_par, rms_par_mm)))
    print("RMS vs distance (active stereo, IR 640x360): " + ", ".join(
        f"{z:.2f} m: {1000 * r:.2f} mm ({100 * v:.0f} % valid)" for z, r, v in zip(z_act, rms_act, valid_act)))
    print(f"active stereo effective disparity noise: {sd_act:.3f} px at 640x360 "
          f"(= {sd_act / act.ir_scale:.3f} px at 1280x720; profile σ_d = 0.08)")
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=120)
    ax.plot(zz, 1000 * formula(zz, 0.08, p.fx_ir), "k-", label="formula z²σd/(fB), σd=0.08 px, 1280x720")
    ax.plot(z_par, 1000 * np.array(rms_par), "o", label="parametric (0.1 mm output)")
    ax.plot(z_par, 1000 * np.array(rms_par_mm), "x", label="parametric (1 mm output)")
    ax.plot(zz, 1000 * formula(zz, sd_act, f_half), "C2--", label=f"formula, σd={sd_act:.2f} px, 640x360")
    ax.plot(z_act, 1000 * np.array(rms_act), "s", color="C2", label="active stereo (Blender IR + SGM)")
    ax.set_xlabel("distance z (m)")
    ax.set_ylabel("RMS depth error (mm)")
    ax.set_yscale("log")
    ax.set_title(f"{p.name}: depth noise on a fronto-parallel wall")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / "depth_rms_vs_distance.png"
    fig.tight_layout()
    fig.savefig(path)
    print(f"plot: {path}")


def main() -> int:
    bench_parametric()
    try:
        from blender_addon.executor import Executor
    except ImportError:
        print("bpy not available: active-stereo figures skipped")
        return 0
    executor = Executor(threads=2)
    with tempfile.TemporaryDirectory(prefix="pf_bench_depth_") as tmp:
        bench_active_stereo(executor, Path(tmp))
        bench_rms_curve(executor, Path(tmp))
    return 0


if __name__ == "__main__":
    sys.exit(main())
