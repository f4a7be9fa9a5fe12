"""BOP scenewise dataset writer for benchmark renders: :func:`write_benchmark_dataset`.

Layout written under ``out_dir`` (BOP's, plus ObjaversePose extras)::

    camera.json                      # BOP: fx, fy, cx, cy, width, height, depth_scale
    models/models_info.json          # BOP models_info (mm, symmetries included)
    models/obj_XXXXXX.ply            # the catalog's model.ply (canonical frame, mm)
    models/shape_points/obj_XXXXXX.npy   # (2048, 3) float32, canonical frame, METRES
    camera_plans/obj_XXXXXX.json     # the object's camera ring: every candidate
                                     # (directions, elevation/azimuth, positions in the
                                     # canonical frame) and kept_indices (view k =
                                     # kept_indices[k]); see pipeline.planning.cameras
    <split>/<scene:06d>/rgb/<im:06d>.png
    <split>/<scene:06d>/depth/<im:06d>.png       # SENSOR depth, uint16 × depth_scale mm
    <split>/<scene:06d>/depth_gt/<im:06d>.png    # ground-truth depth, same encoding
    <split>/<scene:06d>/mask/<im:06d>_<k:06d>.png        # amodal mask of GT instance k
    <split>/<scene:06d>/mask_visib/<im:06d>_<k:06d>.png  # visible mask (0 / 255)
    <split>/<scene:06d>/scene_gt.json        # cam_R_m2c, cam_t_m2c (mm), obj_id
    <split>/<scene:06d>/scene_camera.json    # cam_K, depth_scale, cam_R_w2c, cam_t_w2c (mm)
    <split>/<scene:06d>/scene_gt_info.json   # bbox_obj, bbox_visib, px_count_*, visib_fract
    <split>/<scene:06d>/scene_objaversepose.json   # sidecar, see below
    <split>/<scene:06d>/.poseforge_scene.json      # completion marker (written last)
    test_targets_bop19.json          # [{scene_id, im_id, obj_id, inst_count}]
    dataset.json                     # protocol, parameters, seed, versions, software
    report.json, report.md           # what was written, what failed, missed visibility

Masks and visibility come from ground truth only; ``depth/`` holds what the chosen
depth model (:func:`pipeline.sensors.get_depth_model`) measures and ``depth_gt/`` the
ground truth. Depth beyond 65535 × depth_scale mm is written as 0 (and counted in the
report). ``cam_R_w2c`` / ``cam_t_w2c`` map world → camera (mm), BOP's convention.

Sidecar ``scene_objaversepose.json`` (read by the evaluation)::

    {"<im_id>": [{"obj_id": int, "catalog_id": str, "category": str | null,
                  "symmetry": str (pipeline.core.symmetry label), "size": [3] metres
                  (canonical extents), "occlusion_level": float (1 - target visibility),
                  "visib_fract_measured": float (= scene_gt_info visib_fract),
                  "shape_points_file": str — path relative to the DATASET ROOT
                  (out_dir) of a (2048, 3) float32 .npy, canonical frame, metres}, ...]}

with one entry per GT instance, in ``scene_gt`` order.

Resume: a scene whose marker holds the same digest (its specs and the writer's
settings) is skipped; a scene marked with another digest is deleted and rewritten; a
scene with missing raw frames is written with the frames it has but not marked, so a
later run (after re-rendering) completes it. Every file is written atomically.
"""
from __future__ import annotations

import filecmp
import hashlib
import json
import platform
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..annotation import InstanceGT, cached_shape_points, frame_ground_truth
from ..core.errors import InputError, PoseforgeError
from ..core.frames import M_TO_MM, invert_transform, pose_to_bop
from ..core.io_utils import atomic_path, dumps_json, read_json, sha256_file, write_bytes, write_json
from ..geometry.spec_geometry import load_canonical_mesh
from ..planning.plan import RecipePlan
from ..scene.frame_key import raw_frame_dir, scene_folder_name
from ..scene.raw_frame import is_complete, read_raw_frame, rgb_png_bytes
from ..scene.scene_spec import SceneSpec
from ..sensors import get_depth_model
from . import schema
from .png import encode_png_fast
from .schema import SIDECAR_FILE
from .targets import targets_for_scene

MARKER_FILE = ".poseforge_scene.json"
SHAPE_POINTS_DIR = "models/shape_points"


def model_filename(obj_id: int) -> str:
    return f"obj_{int(obj_id):06d}.ply"


def camera_plan_relpath(obj_id: int) -> str:
    """Path of a model's camera ring (all candidates, kept indices) relative to the root."""
    return f"camera_plans/obj_{int(obj_id):06d}.json"


def shape_points_relpath(obj_id: int) -> str:
    """Path of a model's shape points relative to the dataset root."""
    return f"{SHAPE_POINTS_DIR}/obj_{int(obj_id):06d}.npy"


def encode_png(arr: np.ndarray) -> bytes:
    """PNG bytes of ``(h, w)`` uint8/uint16 or ``(h, w, 3)`` uint8 RGB (the fast fixed-filter
    encoder of :mod:`.png`: ≈ 4x cheaper than OpenCV's, same pixels)."""
    try:
        return encode_png_fast(arr)
    except ValueError as e:
        raise PoseforgeError(f"PNG encoding failed: {e}") from None


def depth_to_png_units(depth_m: np.ndarray, depth_scale_mm: float) -> tuple:
    """``(h, w)`` metres → ``(uint16 (h, w), n_overflow)``: value × depth_scale = mm;
    depths that do not fit 16 bits become 0 (invalid)."""
    units = np.rint(np.asarray(depth_m, dtype=np.float64) * M_TO_MM / depth_scale_mm)
    over = units > 65535
    units[over | ~np.isfinite(units) | (units < 0)] = 0
    return units.astype(np.uint16), int(over.sum())


def _scene_digest(specs: list, settings: dict) -> str:
    h = hashlib.sha256()
    h.update(dumps_json(settings, indent=None).encode())
    for s in specs:
        h.update(dumps_json(s.to_dict(), indent=None).encode())
    return h.hexdigest()


def _copy_atomic(src: Path, dst: Path) -> None:
    with atomic_path(dst) as tmp:
        shutil.copyfile(src, tmp)


def write_models(plan: RecipePlan, out_dir: Path) -> dict[int, str]:
    """``models/``: PLYs (mm) copied from the catalog, ``models_info.json`` and the
    shape points (cached per model file content: an edited model gets new ones).
    Returns obj_id → problem for models that could not be written."""
    problems: dict[int, str] = {}
    info: dict[str, dict] = {}
    for o in sorted(plan.objects, key=lambda o: int(o["obj_id"])):
        obj_id = int(o["obj_id"])
        info[str(obj_id)] = o["models_info"]
        dst = out_dir / "models" / model_filename(obj_id)
        try:
            src = Path(o["ply_path"])
            if not dst.is_file() or not filecmp.cmp(src, dst, shallow=False):  # content, not size: an
                _copy_atomic(src, dst)                                          # annotate keeps the size
            cached_shape_points(lambda glb=o["glb_path"]: load_canonical_mesh(str(glb)), out_dir / shape_points_relpath(obj_id),
                                source_key=sha256_file(o["glb_path"]))
        except (OSError, PoseforgeError) as e:
            problems[obj_id] = str(e)
    write_json(out_dir / "models" / schema.MODELS_INFO_FILE, info)
    for o in plan.objects:
        cams = plan.camera_plans.get(o["catalog_id"])
        if cams is not None:
            write_json(out_dir / camera_plan_relpath(o["obj_id"]),
                       {"catalog_id": o["catalog_id"], "obj_id": int(o["obj_id"]), **cams}, indent=None)
    return problems


def bop_gt_entries(gt: InstanceGT) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(scene_gt entry, scene_gt_info entry)`` of one ground-truth instance: its pose
    converted to BOP's mm (:func:`pipeline.core.frames.pose_to_bop`), its counts and boxes."""
    R, t_mm = pose_to_bop(gt.R, gt.t)
    return (schema.scene_gt_entry(R, t_mm, gt.obj_id),
            schema.gt_info_entry(gt.bbox_obj, gt.bbox_visib, gt.px_count_all, gt.px_count_valid, gt.px_count_visib,
                                 gt.visib_fract))


def _camera_json(plan: RecipePlan, depth_scale_mm: float) -> dict[str, Any]:
    cam = plan.specs[0].camera
    return schema.camera_entry(cam.K, cam.width, cam.height, depth_scale_mm)


def _frame_rng(spec: SceneSpec) -> np.random.Generator:
    f = spec.frame
    return np.random.default_rng(np.random.SeedSequence([int(spec.render.seed), int(f["scene_id"]), int(f["im_id"]), 11]))


def write_scene(plan: RecipePlan, specs: list[SceneSpec], raw_root: Path, scene_dir: Path, out_dir: Path, depth_model, depth_scale_mm: float,
                tolerance: float | None, timings: dict) -> dict:
    """Ground truth of one scene's raw frames, written as one BOP scene folder; returns
    its report entry."""
    scene_gt, scene_camera, scene_info, sidecar = {}, {}, {}, {}
    missing, failed, missed_levels, overflow = [], [], [], 0
    renderers, devices = set(), set()
    levels: dict = {}  # target visibility → measured values
    objects = {int(o["obj_id"]): o for o in plan.objects}
    for spec in specs:
        im_id = int(spec.frame["im_id"])
        raw = raw_frame_dir(raw_root, spec)
        if not is_complete(raw):
            missing.append(spec.key)
            continue
        try:
            t0 = time.perf_counter()
            rgb_png = rgb_png_bytes(raw)  # copied as is: no decode + encode of the pixels
            frame = read_raw_frame(raw, rgb=rgb_png is None)
            t1 = time.perf_counter()
            sensor = np.asarray(depth_model.simulate(frame, spec, _frame_rng(spec)), dtype=np.float32)
            d_units, n_over = depth_to_png_units(sensor, depth_scale_mm)
            t2 = time.perf_counter()
            # px_count_valid counts what the depth image holds (BOP): depth beyond the
            # PNG range is written as 0, so it is invalid there too.
            gts = frame_ground_truth(frame, spec, sensor_depth=np.where(d_units > 0, sensor, np.float32(0.0)))
            t3 = time.perf_counter()
            name = f"{im_id:06d}"
            if rgb_png is None and frame.rgb is not None:
                rgb_png = encode_png(np.asarray(frame.rgb, dtype=np.uint8))
            if rgb_png is not None:
                write_bytes(scene_dir / "rgb" / f"{name}.png", rgb_png)
            g_units, g_over = depth_to_png_units(frame.depth, depth_scale_mm)
            overflow += n_over + g_over
            write_bytes(scene_dir / "depth" / f"{name}.png", encode_png(d_units))
            write_bytes(scene_dir / "depth_gt" / f"{name}.png", encode_png(g_units))
            for k, gt in enumerate(gts):
                write_bytes(scene_dir / "mask" / f"{name}_{k:06d}.png", encode_png(gt.mask.astype(np.uint8) * 255))
                write_bytes(scene_dir / "mask_visib" / f"{name}_{k:06d}.png",
                            encode_png(gt.mask_visib.astype(np.uint8) * 255))
            t4 = time.perf_counter()
        except (PoseforgeError, OSError, ValueError, KeyError) as e:
            failed.append({"key": spec.key, "reason": str(e)})
            continue
        renderers.add(str(frame.meta.get("blender_version") and f"Blender {frame.meta['blender_version']}"
                          or frame.meta.get("renderer", "unknown")))
        device = frame.meta.get("render_device") or {}
        devices.add(" ".join([str(device.get("type", "unknown")), *map(str, device.get("devices", []))]))
        timings["reading"] += t1 - t0
        timings["sensor"] += t2 - t1
        timings["annotating"] += t3 - t2
        timings["writing"] += t4 - t3
        timings["images"] += 1
        T_cam_world = invert_transform(np.asarray(spec.camera.T_world_cam))
        scene_camera[str(im_id)] = schema.scene_camera_entry(spec.camera.K, depth_scale_mm, T_cam_world[:3, :3],
                                                             T_cam_world[:3, 3] * M_TO_MM)
        entries_gt = [bop_gt_entries(gt) for gt in gts]
        scene_gt[str(im_id)] = [e for e, _ in entries_gt]
        scene_info[str(im_id)] = [info for _, info in entries_gt]
        tags = spec.frame.get("tags", {})
        entries = []
        for gt in gts:
            o = objects[gt.obj_id]  # every target model of a plan is one of its objects
            entries.append(schema.sidecar_entry(
                gt.obj_id, gt.catalog_id or o["catalog_id"], o["category"], o["symmetry"], o["size"],
                # DR frames plan no occluder (no occlusion_level tag): their planned occlusion is none
                tags.get("occlusion_level", 0.0), gt.visib_fract, shape_points_relpath(gt.obj_id)))
            target = tags.get("visibility_target")
            if target is not None:
                levels.setdefault(f"{float(target):.4g}", []).append(round(float(gt.visib_fract), 6))
            if target is not None and tolerance is not None and abs(gt.visib_fract - float(target)) > tolerance:
                missed_levels.append({"key": spec.key, "obj_id": int(gt.obj_id), "target": float(target),
                                      "measured": float(gt.visib_fract), "planned": float(tags["visibility_planned"])})
        sidecar[str(im_id)] = entries
    write_json(scene_dir / schema.SCENE_CAMERA_FILE, scene_camera)
    write_json(scene_dir / schema.SCENE_GT_FILE, scene_gt)
    write_json(scene_dir / schema.SCENE_GT_INFO_FILE, scene_info)
    write_json(scene_dir / SIDECAR_FILE, sidecar)
    return {"images": len(scene_gt), "expected": len(specs), "missing": missing, "failed": failed,
            "missed_visibility": missed_levels, "depth_overflow_px": overflow, "renderers": sorted(renderers),
            "render_devices": sorted(devices), "measured_visibility": levels}


def _test_targets(out_dir: Path, split: str, scene_ids: list) -> list:
    """BOP19 targets (instances with visib_fract >= 0.1) of the scenes written so far."""
    targets = []
    for sid in sorted(scene_ids):
        scene_dir = out_dir / split / scene_folder_name(sid)
        if not (scene_dir / schema.SCENE_GT_FILE).is_file():
            continue
        targets.extend(targets_for_scene(sid, read_json(scene_dir / schema.SCENE_GT_FILE),
                                         read_json(scene_dir / schema.SCENE_GT_INFO_FILE)))
    return targets


def _software() -> dict:
    import trimesh

    return {"python": platform.python_version(), "numpy": np.__version__, "trimesh": trimesh.__version__,
            "platform": platform.platform()}


def _renderer_versions(renderers: list) -> dict:
    """``{"blender": [...], "cycles": [...]}`` from renderer names like ``Blender 5.0.1``
    (Cycles ships inside Blender: its version is Blender's)."""
    blender = sorted(r.split(" ", 1)[1] for r in renderers if r.startswith("Blender "))
    return {"blender": blender, "cycles": blender}


def report_markdown(report: dict, title: str = "benchmark") -> str:
    lines = [f"# poseforge {title} dataset report", "",
             f"- protocol: {report['protocol']}",
             f"- images written: {report['images_written']} of {report['images_planned']} planned "
             f"({report['scenes_complete']} of {report['scenes']} scenes complete, {report['scenes_skipped']} skipped as already written)",
             f"- depth model: {report['depth_model']}, depth_scale {report['depth_scale_mm']} mm/unit", ""]
    if report.get("unreviewed_models"):
        lines += [f"**Warning: {len(report['unreviewed_models'])} of the rendered models are not reviewed** (canonical "
                  "frame or symmetry provenance still `auto`): their ground truth is only as right as the automatic "
                  "proposal. Review them with `poseforge annotate`; `--require-reviewed` refuses to render them.", ""]
    sections = [
        ("Models not reviewed (provenance auto)", report.get("unreviewed_models", []),
         lambda u: f"{u['catalog_id']} (obj {u['obj_id']}): {', '.join(u['fields'])} auto"),
        ("Objects that could not be planned", report["planning_failures"], lambda f: f"{f['catalog_id']}: {f['reason']}"),
        ("Models that could not be written", report["model_failures"], lambda f: f"obj {f['obj_id']}: {f['reason']}"),
        ("Frames not rendered (no raw frame)", report["missing_frames"], lambda k: k),
        ("Frames that failed to annotate or write", report["failed_frames"], lambda f: f"{f['key']}: {f['reason']}"),
        ("Render failures reported by the executor", report["render_failures"], lambda f: f"{f.get('key')}: {f.get('reason')}"),
        ("Unreachable visibility targets (planning)", report["unreachable_visibility"],
         lambda u: f"{u['key']}: target {u['target']:.2f}, best planned {u['planned']:.3f}"),
        ("Visibility outside tolerance (measured in the renders)", report["missed_visibility"],
         lambda u: f"{u['key']} obj {u['obj_id']}: target {u['target']:.2f}, measured {u['measured']:.3f}"),
    ]
    for title, items, fmt in sections:
        lines.append(f"## {title}: {len(items)}")
        lines.extend(f"- {fmt(i)}" for i in items[:200])
        if len(items) > 200:
            lines.append(f"- ... and {len(items) - 200} more (see report.json)")
        lines.append("")
    if report.get("visibility_by_level"):
        lines += ["## Measured visibility per level (BOP visib_fract of the written masks)", "",
                  "| target | images | mean | min | max | within tolerance |", "|---|---|---|---|---|---|"]
        for level, v in report["visibility_by_level"].items():
            lines.append(f"| {float(level):.2f} | {v['images']} | {v['mean']:.3f} | {v['min']:.3f} | {v['max']:.3f} "
                         f"| {v['within_tolerance']} |")
        lines.append("")
    t = report["timing_s"]
    if t.get("images"):
        n = t["images"]
        lines.append(f"Per image: reading {t['reading'] / n * 1e3:.1f} ms, sensor {t['sensor'] / n * 1e3:.1f} ms, "
                     f"annotating {t['annotating'] / n * 1e3:.1f} ms, writing {t['writing'] / n * 1e3:.1f} ms.")
    return "\n".join(lines) + "\n"


class WriterSettings:
    """How a dataset's frames become files: the depth ``model`` (object) and its
    ``model_name``, ``depth_profile``, ``scale`` (mm per depth unit), the visibility
    ``tolerance`` of the report (``None``: the recipe plans no visibility levels), and
    ``settings`` (what a scene's resume digest covers): the writer's arguments, else the
    plan's recipe (``output``, ``visibility.tolerance``)."""

    def __init__(self, plan: RecipePlan, depth_model: str | object | None = None, depth_profile=None,
                 depth_scale_mm: float | None = None):
        output = plan.recipe.output
        if depth_model is None:
            depth_model = output.depth_model
        if depth_profile is None:
            depth_profile = output.depth_profile
        self.model = get_depth_model(depth_model, depth_profile) if isinstance(depth_model, str) else depth_model
        self.model_name = getattr(self.model, "name", type(self.model).__name__)
        self.scale = float(depth_scale_mm or output.depth_scale_mm)
        self.tolerance = plan.recipe.visibility_tolerance
        self.depth_profile = (depth_profile if isinstance(depth_profile, (dict, str, type(None)))
                              else str(depth_profile))
        self.settings = {"depth_model": self.model_name, "depth_profile": self.depth_profile,
                         "depth_scale_mm": self.scale, "writer": 1}


@dataclass
class SceneWrites:
    """What writing the scene folders did: ``scene_reports`` (scene id → its report),
    ``skipped`` (scenes already written, resumed), ``timings`` (s per stage, ``images``)."""

    scene_reports: dict[int, dict] = field(default_factory=dict)
    skipped: int = 0
    timings: dict[str, float] = field(default_factory=lambda: {"reading": 0.0, "sensor": 0.0, "annotating": 0.0,
                                                               "writing": 0.0, "images": 0})

    def to_dict(self) -> dict:
        """``{"timing_s", "scene_reports"}`` (what :mod:`pipeline.jobs.scene_writer` merges)."""
        return {"timing_s": self.timings, "scene_reports": {str(k): v for k, v in sorted(self.scene_reports.items())}}


def _check_plan(plan: RecipePlan) -> None:
    if not plan.specs:
        raise InputError("the benchmark plan has no scene specs (empty catalog or every object failed)")


def _write_scene_folders(plan: RecipePlan, raw_root: Path, out_dir: Path, ws: WriterSettings,
                         progress: Callable[[int, int], None] | None) -> SceneWrites:
    """Every scene folder of ``plan`` (resumed where its marker holds the same digest)."""
    done = SceneWrites()
    scenes = plan.scenes()
    for n_done, (sid, specs) in enumerate(sorted(scenes.items()), start=1):
        scene_dir = out_dir / plan.split / scene_folder_name(sid)
        digest = _scene_digest(specs, ws.settings)
        marker = scene_dir / MARKER_FILE
        if marker.is_file():
            try:
                m = json.loads(marker.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                m = {}
            if m.get("digest") == digest:
                done.scene_reports[sid] = m["report"]
                done.skipped += 1
                if progress:
                    progress(n_done, len(scenes))
                continue
            # Written from other specs or settings: start the scene afresh, so no image of
            # the old plan stays behind.
            shutil.rmtree(scene_dir)
        rep = write_scene(plan, specs, raw_root, scene_dir, out_dir, ws.model, ws.scale, ws.tolerance, done.timings)
        done.scene_reports[sid] = rep
        if not rep["missing"] and not rep["failed"]:
            write_json(marker, {"digest": digest, "report": rep})
        elif marker.exists():
            marker.unlink()
        if progress:
            progress(n_done, len(scenes))
    return done


def write_scenes(plan: RecipePlan, raw_root: str | Path, out_dir: str | Path, depth_model: str | object | None = None,
                 depth_profile=None, depth_scale_mm: float | None = None,
                 progress: Callable[[int, int], None] | None = None) -> dict:
    """The scene folders of ``plan`` alone (no models, root files or report; arguments as
    :func:`write_benchmark_dataset`): what :mod:`pipeline.jobs.scene_writer` runs beside
    the renderers. Returns ``{"timing_s", "scene_reports"}``; the scenes get their
    completion markers, so the full writer later skips them."""
    raw_root, out_dir = Path(raw_root), Path(out_dir)
    ws = WriterSettings(plan, depth_model, depth_profile, depth_scale_mm)
    _check_plan(plan)
    out_dir.mkdir(parents=True, exist_ok=True)
    return _write_scene_folders(plan, raw_root, out_dir, ws, progress).to_dict()


def write_benchmark_dataset(
    plan: RecipePlan,
    raw_root: str | Path,
    out_dir: str | Path,
    depth_model: str | object | None = None,
    depth_profile=None,
    depth_scale_mm: float | None = None,
    render_failures: list | None = None,
    progress: Callable[[int, int], None] | None = None,
    report_title: str = "benchmark",
) -> dict:
    """Ground truth of the raw frames of a :class:`~pipeline.planning.plan.RecipePlan`,
    written as the BOP dataset (layout in the module docstring). Returns the report dict
    (also written as ``report.json`` / ``report.md``).

    ``raw_root``: where the executor wrote ``raw_frame_dir(raw_root, spec)`` for each
    spec; ``depth_model``: a name of :data:`pipeline.sensors.DEPTH_MODELS` or a model
    object (default: the recipe's ``output.depth_model``);
    ``depth_profile``: its sensor profile; ``depth_scale_mm``: mm per depth unit
    (default: the recipe's ``output.depth_scale_mm``); ``render_failures``:
    ``[{"key", "reason"}]`` from the executor, copied into the report; ``progress``:
    called as ``progress(scenes_done, scenes_total)``; ``report_title``: the kind of
    dataset named in ``report.md``'s heading. :func:`write_scenes` writes scene folders
    alone (beside the renderers).

    Scenes already written with the same specs and settings are skipped (resume); the
    report still covers the whole dataset.
    """
    written = write_dataset_files(plan, raw_root, out_dir, depth_model, depth_profile, depth_scale_mm, progress)
    write_json(Path(out_dir) / schema.DATASET_FILE, written.dataset)
    report = written.report(render_failures)
    write_report(out_dir, report, report_markdown(report, report_title))
    return report


@dataclass
class DatasetFiles:
    """A written dataset but its ``dataset.json`` and report (see
    :func:`write_dataset_files`): ``dataset`` is the ``dataset.json`` content to write
    (a writer may add its own keys first); :meth:`report` builds the report dict;
    ``model_problems``: obj_id → why its model could not be written."""

    plan: RecipePlan
    ws: WriterSettings
    scenes: SceneWrites
    model_problems: dict[int, str]
    dataset: dict[str, Any] = field(init=False)

    def __post_init__(self) -> None:
        self.dataset = _dataset_json(self.plan, self.ws, self.scenes)

    def report(self, render_failures: list | None = None) -> dict[str, Any]:
        """The report (``report.json``): counts, failures, missed visibility, timings."""
        return _report(self.plan, self.ws, self.scenes, self.model_problems, self.dataset, render_failures)


def write_dataset_files(plan: RecipePlan, raw_root: str | Path, out_dir: str | Path,
                        depth_model: str | object | None = None, depth_profile=None,
                        depth_scale_mm: float | None = None,
                        progress: Callable[[int, int], None] | None = None) -> DatasetFiles:
    """Models, ``camera.json``, every scene folder and the BOP19 targets of ``plan``
    (arguments as :func:`write_benchmark_dataset`); ``dataset.json`` and the report are
    left to the caller (:func:`write_benchmark_dataset`, the DR writer), from the
    returned :class:`DatasetFiles`."""
    raw_root, out_dir = Path(raw_root), Path(out_dir)
    ws = WriterSettings(plan, depth_model, depth_profile, depth_scale_mm)
    _check_plan(plan)
    out_dir.mkdir(parents=True, exist_ok=True)
    model_problems = write_models(plan, out_dir)
    write_json(out_dir / schema.CAMERA_FILE, _camera_json(plan, ws.scale))
    scenes = _write_scene_folders(plan, raw_root, out_dir, ws, progress)
    write_json(out_dir / schema.TARGETS_FILE, _test_targets(out_dir, plan.split, list(plan.scenes())))
    return DatasetFiles(plan, ws, scenes, model_problems)


def write_report(out_dir: str | Path, report: dict, markdown: str) -> None:
    """``report.json`` and ``report.md`` (atomic)."""
    out_dir = Path(out_dir)
    write_json(out_dir / "report.json", report)
    with atomic_path(out_dir / "report.md") as tmp:
        tmp.write_text(markdown, encoding="utf-8")


def _dataset_json(plan: RecipePlan, ws: WriterSettings, scenes: SceneWrites) -> dict[str, Any]:
    """``dataset.json``: protocol, parameters, depth, objects, versions, software, the
    models nobody reviewed and what a re-render needs."""
    reports = scenes.scene_reports.values()
    dataset: dict[str, Any] = {
        "protocol": plan.metadata.protocol,
        "format": "bop-scenewise",
        "split": plan.split,
        "seed": plan.metadata.seed,
        "parameters": plan.template,
        "depth": {"model": ws.model_name, "profile": ws.depth_profile, "depth_scale_mm": ws.scale,
                  "sensor_depth_dir": "depth", "ground_truth_depth_dir": "depth_gt"},
        "sidecar": SIDECAR_FILE,
        "shape_points": {"dir": SHAPE_POINTS_DIR, "n": 2048, "frame": "canonical", "unit": "m"},
        "objects": [{k: o[k] for k in ("catalog_id", "obj_id", "scene_ids", "category", "symmetry", "size", "diameter")}
                    for o in plan.objects],
        "versions": {"poseforge": __version__, "plan": plan.metadata.poseforge_version,
                     "scene_spec": plan.specs[0].spec_version},
        "software": {**_software(), "renderers": sorted({r for rep in reports for r in rep.get("renderers", [])})},
        # "<backend> <device names>" of the frames (meta render_device), e.g. "OPTIX NVIDIA H100", "CPU AMD EPYC"
        "render_device": sorted({d for rep in reports for d in rep.get("render_devices", [])}),
        # Models whose canonical frame or symmetry nobody reviewed (provenance still auto).
        "unreviewed_models": {"count": len(plan.metadata.unreviewed_models),
                              "models": list(plan.metadata.unreviewed_models)},
        # What `render benchmark --from-dataset` needs to re-render this set elsewhere:
        # template (name, sha256), CLI overrides, seed, selection, assets (sha256 of every
        # source and model file), occluder pools (pipeline.planning.benchmark).
        "reproduce": plan.metadata.reproduction,
    }
    dataset["versions"].update(_renderer_versions(dataset["software"]["renderers"]))
    return dataset


def _report(plan: RecipePlan, ws: WriterSettings, scenes: SceneWrites, model_problems: dict[int, str],
            dataset: dict[str, Any], render_failures: list | None) -> dict[str, Any]:
    """The report dict of a written dataset (see :func:`write_benchmark_dataset`)."""
    reps = list(scenes.scene_reports.values())
    report: dict[str, Any] = {
        "protocol": plan.metadata.protocol,
        "created_unix": time.time(),
        "scenes": len(plan.scenes()),
        "scenes_complete": sum(1 for r in reps if not r["missing"] and not r["failed"]),
        "scenes_skipped": scenes.skipped,
        "images_planned": len(plan.specs),
        "images_written": sum(r["images"] for r in reps),
        "depth_model": ws.model_name,
        "depth_scale_mm": ws.scale,
        "planning_failures": list(plan.failures),
        "unreviewed_models": dataset["unreviewed_models"]["models"],
        "model_failures": [{"obj_id": k, "reason": v} for k, v in sorted(model_problems.items())],
        "missing_frames": [k for r in reps for k in r["missing"]],
        "failed_frames": [f for r in reps for f in r["failed"]],
        "render_failures": list(render_failures or []),
        "unreachable_visibility": list(plan.metadata.unreachable),
        "missed_visibility": [m for r in reps for m in r["missed_visibility"]],
        "depth_overflow_px": sum(r["depth_overflow_px"] for r in reps),
        "timing_s": scenes.timings,
        "scene_reports": {str(k): v for k, v in sorted(scenes.scene_reports.items())},
    }
    by_level: dict = {}
    for r in reps:
        for level, values in r["measured_visibility"].items():
            by_level.setdefault(level, []).extend(values)
    report["visibility_by_level"] = {
        level: {"images": len(v), "mean": float(np.mean(v)), "min": float(np.min(v)), "max": float(np.max(v)),
                "within_tolerance": None if ws.tolerance is None
                else int(np.sum(np.abs(np.asarray(v) - float(level)) <= ws.tolerance))}
        for level, v in sorted(by_level.items(), key=lambda kv: -float(kv[0]))}
    return report
