"""``poseforge validate``: re-read a BOP dataset and check it against geometry.

Independent of how the dataset was written: only the files are read (JSON, PNGs, the
PLY models in mm), and the models are ray cast (:mod:`pipeline.geometry.raycast`) at each GT
pose with the image's ``cam_K``. Checks, per GT instance:

* the ray-cast silhouette reproduces the amodal mask (IoU ≥ ``iou_min``, for objects
  whose ``bbox_obj`` lies inside the image; others are reported, not failed);
* ground-truth depth (``depth_gt/``, else ``depth/``) equals the model's depth on the
  visible mask (median |Δ| < ``depth_tol_mm``);
* ``px_count_visib`` = visible-mask pixels, ``visib_fract`` = px_count_visib /
  px_count_all, the visible mask lies inside the amodal mask, ``px_count_all`` matches
  the uncut ray-cast silhouette, ``bbox_visib`` is the visible mask's box;
* every JSON field and file is present and typed right (``camera.json``,
  ``models_info.json``, models, ``scene_*.json``, the ObjaversePose sidecar and its
  shape-point files, ``test_targets_bop19.json``, ``dataset.json``);
* the models are the ones ``dataset.json`` records (``reproduce.assets``: each target's
  ``models/obj_XXXXXX.ply`` has the recorded sha256), so a re-render elsewhere
  (``render benchmark --from-dataset``) is confirmed to use the same models.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..bop import schema
from ..bop.schema import SIDECAR_FILE
from ..bop.targets import VISIB_MIN as TARGET_VISIB_MIN
from ..core.errors import InputError
from ..core.io_utils import read_json, sha256_file
from ..geometry.raycast import RaycastScene, render_model_depth

if TYPE_CHECKING:
    import trimesh

#: Folders of a dataset root that are not BOP splits (hidden folders are skipped too).
NOT_SPLITS = ("models", "camera_plans")
MAX_ERRORS_KEPT = 500


@dataclass
class ValidationStats:
    """What a validation run checked and measured. ``scenes``, ``images``,
    ``instances``: counts checked; ``iou``: amodal-mask IoU vs the ray-cast model per
    instance inside the image (unitless); ``depth_median_mm``: per instance, the median
    |GT depth − model depth| on the visible mask (mm); ``border_instances``: instances
    whose silhouette the image border cuts (reported, not IoU-checked).

    Read like the dict it replaces (``stats["iou"]``, ``stats.get("scenes", 0)``);
    :meth:`to_dict` is what ``--json`` writes."""

    scenes: int = 0
    images: int = 0
    instances: int = 0
    iou: list[float] = field(default_factory=list)
    depth_median_mm: list[float] = field(default_factory=list)
    border_instances: int = 0

    def __getitem__(self, key: str):
        if key not in self.__dataclass_fields__:
            raise KeyError(key)
        return getattr(self, key)

    def get(self, key: str, default=None):
        return getattr(self, key) if key in self.__dataclass_fields__ else default

    def to_dict(self) -> dict:
        return {"scenes": self.scenes, "images": self.images, "instances": self.instances, "iou": self.iou,
                "depth_median_mm": self.depth_median_mm, "border_instances": self.border_instances}


@dataclass
class ValidationReport:
    """``errors``: failed checks (one line each, naming the file); ``warnings``: facts
    worth knowing that are not failures; ``stats``: counts and measured figures."""

    root: str
    errors: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    stats: ValidationStats = field(default_factory=ValidationStats)
    n_errors: int = 0

    @property
    def ok(self) -> bool:
        return self.n_errors == 0

    def error(self, where, problem: str) -> None:
        self.n_errors += 1
        if len(self.errors) < MAX_ERRORS_KEPT:
            self.errors.append(f"{where}: {problem}")

    def to_dict(self) -> dict:
        return {"root": self.root, "ok": self.ok, "n_errors": self.n_errors, "errors": self.errors,
                "warnings": self.warnings, "stats": self.stats.to_dict()}

    def summary(self) -> str:
        s = self.stats
        lines = [f"poseforge validate {self.root}: {'OK' if self.ok else 'FAILED'}",
                 f"  {s.scenes} scenes, {s.images} images, {s.instances} instances checked"]
        if s.iou:
            lines.append(f"  amodal mask IoU vs ray cast: min {min(s.iou):.4f}, median {np.median(s.iou):.4f}")
        if s.depth_median_mm:
            lines.append(f"  GT depth vs model depth on visible masks: worst median |d| {max(s.depth_median_mm):.3f} mm")
        for w in self.warnings[:20]:
            lines.append(f"  warning: {w}")
        for e in self.errors[:50]:
            lines.append(f"  error: {e}")
        if self.n_errors > 50:
            lines.append(f"  ... {self.n_errors - 50} more errors (see --json)")
        return "\n".join(lines)


# --- typed field checks (the schema is pipeline.bop.schema) -------------------------------
def _check_fields(rep: ValidationReport, where, entry, entry_schema: schema.EntrySchema) -> bool:
    """Record every missing or mistyped field of ``entry`` against ``entry_schema``;
    ``True`` when there was none."""
    problems = entry_schema.problems(entry)
    for p in problems:
        rep.error(where, p)
    return not problems


def _read_json_checked(rep: ValidationReport, path: Path):
    try:
        return read_json(path)
    except InputError as e:
        rep.error(path, e.problem)
        return None


def _read_png(rep: ValidationReport, path: Path, dtype=None):
    import cv2

    if not path.is_file():
        rep.error(path, "file missing")
        return None
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        rep.error(path, "cannot be read as an image")
        return None
    if dtype is not None and img.dtype != dtype:
        rep.error(path, f"expected {np.dtype(dtype).name} pixels, got {img.dtype}")
        return None
    return img


def _bbox(mask: np.ndarray, offset=(0, 0)) -> list:
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return [-1, -1, -1, -1]
    return [int(xs.min()) + offset[0], int(ys.min()) + offset[1], int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)]


@dataclass(frozen=True)
class _CastModel:
    """A model ready to ray cast: its mesh (mm), Embree scene and vertices ``(n, 3)`` mm."""

    mesh: trimesh.Trimesh
    scene: RaycastScene
    vertices: np.ndarray


def _load_ply_mm(path: Path) -> trimesh.Trimesh:
    import trimesh

    try:
        mesh = trimesh.load_mesh(str(path), process=False)
    except Exception as e:  # trimesh raises many types for broken files
        raise InputError(f"cannot load model: {e}", path) from None
    if len(getattr(mesh, "faces", [])) == 0:
        raise InputError("model has no triangles", path)
    return mesh


def _uncut_silhouette(model: _CastModel, K: np.ndarray, R: np.ndarray, t: np.ndarray,
                      w: int, h: int) -> tuple[np.ndarray, int, list[int]]:
    """``(depth (h, w) mm, pixel count, [x, y, w, h] box)`` of ``model`` at pose ``R``,
    ``t`` (mm): depth inside the image, count and box of the uncut silhouette (a canvas
    padded by up to one image size per side). ``K (3, 3)`` px."""
    mesh, scene = model.mesh, model.scene
    P = model.vertices @ R.T + t
    if np.any(P[:, 2] <= 1e-6):
        d = render_model_depth(mesh, K, R, t, w, h, scene=scene)
        m = d > 0
        return d, int(m.sum()), _bbox(m)
    uv = P[:, :2] / P[:, 2:3] * np.array([K[0, 0], K[1, 1]]) + K[:2, 2]
    x0, y0 = int(np.floor(uv[:, 0].min())) - 2, int(np.floor(uv[:, 1].min())) - 2
    x1, y1 = int(np.ceil(uv[:, 0].max())) + 3, int(np.ceil(uv[:, 1].max())) + 3
    pl, pt = min(max(0, -x0), w), min(max(0, -y0), h)
    pr, pb = min(max(0, x1 - w), w), min(max(0, y1 - h), h)
    Kp = K.copy()
    Kp[0, 2] += pl
    Kp[1, 2] += pt
    d = render_model_depth(mesh, Kp, R, t, w + pl + pr, h + pt + pb, roi=(x0 + pl, y0 + pt, x1 + pl, y1 + pt), scene=scene)
    m = d > 0
    return d[pt:pt + h, pl:pl + w], int(m.sum()), _bbox(m, offset=(-pl, -pt))


# --- the validator ------------------------------------------------------------------------
def _check_rotation(rep, where, R_flat):
    R = np.asarray(R_flat, dtype=np.float64).reshape(3, 3)
    if not (np.allclose(R @ R.T, np.eye(3), atol=1e-5) and np.linalg.det(R) > 0):
        rep.error(where, "rotation is not orthonormal with det +1")


def _scene_dirs(root: Path, split: str | None) -> list[Path]:
    splits = [root / split] if split else [p for p in sorted(root.iterdir())
                                            if p.is_dir() and p.name not in NOT_SPLITS and not p.name.startswith(".")]
    out: list[Path] = []
    for sp in splits:
        if not sp.is_dir():
            continue
        out.extend(d for d in sorted(sp.iterdir()) if d.is_dir() and d.name.isdigit() and len(d.name) == 6)
    return out


def _check_recorded_assets(rep: ValidationReport, root: Path, dataset: dict) -> None:
    """The models a benchmark's ``dataset.json`` records (``reproduce.assets``, targets)
    are the ones in ``models/``: each ``obj_XXXXXX.ply`` has the recorded sha256, so a
    re-render (``render benchmark --from-dataset``) is confirmed to use the same models."""
    record = dataset.get("reproduce") if isinstance(dataset, dict) else None
    if not isinstance(record, dict):
        return
    for a in record.get("assets") or []:
        if not isinstance(a, dict) or a.get("role") != "target":
            continue
        if not schema.is_num(a.get("obj_id")):
            rep.error(root / schema.DATASET_FILE, f"recorded asset {a.get('catalog_id')!r} has no obj_id")
            continue
        ply = root / "models" / f"obj_{int(a['obj_id']):06d}.ply"
        want = (a.get("files_sha256") or {}).get("model.ply")
        if not ply.is_file():
            rep.error(ply, f"model of recorded asset {a.get('catalog_id')!r} missing")
        elif want != sha256_file(ply):
            rep.error(ply, f"sha256 differs from the one dataset.json records for {a.get('catalog_id')!r} "
                           f"({str(want)[:12]}…)")


@dataclass
class _DatasetChecks:
    """What the checks of every image share: the report and its stats, the dataset
    ``root``, its ray-cast ``meshes`` (by obj_id, mm) and ``models_info``, the verdict on
    each shape-point file checked so far (``shape_ok``), the BOP19 targets the GT holds
    (``seen_targets``, filled in) and the tolerances of :func:`validate_dataset`."""

    rep: ValidationReport
    root: Path
    meshes: dict[int, _CastModel]
    models_info: dict[str, Any]
    iou_min: float
    depth_tol_mm: float
    visib_tol: float
    shape_ok: dict[str, bool] = field(default_factory=dict)
    seen_targets: set[schema.Target] = field(default_factory=set)

    @property
    def stats(self) -> ValidationStats:
        return self.rep.stats


@dataclass(frozen=True)
class _ImageEntries:
    """One image's entries in its scene's four JSON files, as parsed (any type: checked here)."""

    gts: Any
    cam: Any
    infos: Any
    side: Any


def validate_dataset(root: str | Path, split: str | None = None, max_images_per_scene: int | None = None,
                     iou_min: float = 0.98, depth_tol_mm: float = 1.0, visib_tol: float = 1e-3) -> ValidationReport:
    """Check the dataset at ``root`` (see the module docstring). ``max_images_per_scene``
    limits the geometric checks to the first images of each scene (all JSON is still
    checked). Raises :class:`InputError` only when ``root`` is not a dataset at all."""
    root = Path(root)
    if not root.is_dir():
        raise InputError("dataset folder not found", root)
    rep = ValidationReport(str(root))
    stats = rep.stats

    camera = _read_json_checked(rep, root / schema.CAMERA_FILE)
    if camera is not None:
        _check_fields(rep, root / schema.CAMERA_FILE, camera, schema.CAMERA)
    dataset = _read_json_checked(rep, root / schema.DATASET_FILE)
    if dataset is not None:
        _check_fields(rep, root / schema.DATASET_FILE, dataset, schema.DATASET)
        for key in schema.DATASET_KEYS:
            if key not in dataset:
                rep.error(root / schema.DATASET_FILE, f"missing field {key!r}")
        _check_recorded_assets(rep, root, dataset)
    models_info = _read_json_checked(rep, root / "models" / schema.MODELS_INFO_FILE) or {}
    meshes: dict[int, _CastModel] = {}
    for key, info in models_info.items():
        where = root / "models" / schema.MODELS_INFO_FILE
        if not key.isdigit():
            rep.error(where, f"key {key!r} is not an obj_id")
            continue
        _check_fields(rep, f"{where} [{key}]", info, schema.MODEL_INFO)
        n_sym = schema.SYMMETRY_DISCRETE_LENGTH
        for s in info.get(schema.SYMMETRIES_DISCRETE, []):
            if not (isinstance(s, list) and len(s) == n_sym and all(schema.is_num(v) for v in s)):
                rep.error(f"{where} [{key}]", f"{schema.SYMMETRIES_DISCRETE} entries must be {n_sym} numbers")
        for s in info.get(schema.SYMMETRIES_CONTINUOUS, []):
            _check_fields(rep, f"{where} [{key}] {schema.SYMMETRIES_CONTINUOUS}", s, schema.CONTINUOUS_SYMMETRY)
        ply = root / "models" / f"obj_{int(key):06d}.ply"
        if not ply.is_file():
            rep.error(ply, "model file missing")
            continue
        try:
            mesh = _load_ply_mm(ply)
        except InputError as e:
            rep.error(ply, e.problem)
            continue
        ext = np.asarray(mesh.extents)
        sizes = [info.get(name) for name in schema.MODEL_SIZE_FIELDS]
        want = np.asarray(sizes, dtype=np.float64) if all(schema.is_num(v) for v in sizes) else None
        # (a missing or bad size field is reported above, not compared as 0)
        if want is not None and np.any(np.abs(ext - want) > 0.01 * max(1.0, want.max())):
            rep.error(ply, f"extents {np.round(ext, 2).tolist()} mm disagree with models_info size {want.tolist()}")
        meshes[int(key)] = _CastModel(mesh, RaycastScene([mesh]), np.asarray(mesh.vertices, dtype=np.float64))

    targets_path = root / schema.TARGETS_FILE
    targets = _read_json_checked(rep, targets_path)
    target_set: set[schema.Target] = set()
    if targets is not None:
        if not isinstance(targets, list):
            rep.error(targets_path, "must be a list")
        else:
            for i, t in enumerate(targets):
                if _check_fields(rep, f"{targets_path} [{i}]", t, schema.TARGET):
                    target_set.add(schema.Target.from_entry(t))

    checks = _DatasetChecks(rep, root, meshes, models_info, iou_min, depth_tol_mm, visib_tol)
    for sdir in _scene_dirs(root, split):
        stats.scenes += 1
        sid = int(sdir.name)
        files = {n: _read_json_checked(rep, sdir / n) for n in schema.SCENE_FILES}
        if any(v is None for v in files.values()):
            continue
        gt_all, cam_all, info_all, side_all = (files[n] for n in schema.SCENE_FILES)
        keys = set(gt_all)
        for name, data in ((schema.SCENE_CAMERA_FILE, cam_all), (schema.SCENE_GT_INFO_FILE, info_all),
                           (SIDECAR_FILE, side_all)):
            if set(data) != keys:
                rep.error(sdir / name, f"image ids differ from {schema.SCENE_GT_FILE} ({len(set(data) ^ keys)} differ)")
        if len(keys) > 1000:
            rep.error(sdir, f"{len(keys)} images in one scene folder (BOP allows at most 1000)")
        for n_img, im_key in enumerate(sorted(keys, key=lambda k: int(k) if k.isdigit() else -1)):
            if not im_key.isdigit():
                rep.error(sdir / schema.SCENE_GT_FILE, f"image key {im_key!r} is not an integer")
                continue
            im_id = int(im_key)
            geometric = max_images_per_scene is None or n_img < max_images_per_scene
            entries = _ImageEntries(gt_all.get(im_key), cam_all.get(im_key), info_all.get(im_key), side_all.get(im_key))
            _check_image(checks, sdir, sid, im_id, entries, geometric)
    seen_targets = checks.seen_targets
    if targets is not None and isinstance(targets, list) and target_set != seen_targets:
        rep.error(targets_path,
                  f"{len(target_set - seen_targets)} targets without GT, {len(seen_targets - target_set)} GT instances not listed")
    if stats.images == 0:
        rep.error(root, f"no images found (expected <split>/<scene:06d>/{schema.SCENE_GT_FILE})")
    return rep


def _check_image(checks: _DatasetChecks, sdir: Path, sid: int, im_id: int, entries: _ImageEntries,
                 geometric: bool) -> None:
    """Check one image's ``entries`` and, when ``geometric``, its masks and depth against
    the ray-cast models; adds its BOP19 targets to ``checks.seen_targets``."""
    rep, stats = checks.rep, checks.stats
    gts, cam, infos, side = entries.gts, entries.cam, entries.infos, entries.side
    name = f"{im_id:06d}"
    where = f"{sdir}/{schema.SCENE_GT_FILE} [{im_id}]"
    stats.images += 1
    if not isinstance(gts, list) or not isinstance(infos, list) or not isinstance(side, list):
        rep.error(where, "scene_gt, scene_gt_info and the sidecar entries must be lists")
        return
    if not (len(gts) == len(infos) == len(side)):
        rep.error(where, f"{len(gts)} GT, {len(infos)} gt_info and {len(side)} sidecar entries")
        return
    cam_where = f"{sdir}/{schema.SCENE_CAMERA_FILE} [{im_id}]"
    if not _check_fields(rep, cam_where, cam, schema.SCENE_CAMERA):
        return
    _check_rotation(rep, f"{cam_where} {schema.CAM_R_W2C}", cam[schema.CAM_R_W2C])
    K = schema.camera_K(cam)
    depth_scale = float(cam[schema.DEPTH_SCALE])
    if depth_scale <= 0:
        rep.error(cam_where, f"{schema.DEPTH_SCALE} must be positive")
        return
    rgb = sdir / "rgb" / f"{name}.png"
    if not rgb.is_file() and not (sdir / "rgb" / f"{name}.jpg").is_file():
        rep.error(rgb, "file missing")
    depth = _read_png(rep, sdir / "depth" / f"{name}.png", np.uint16)
    gt_depth_path = sdir / "depth_gt" / f"{name}.png"
    gt_depth = _read_png(rep, gt_depth_path, np.uint16) if gt_depth_path.is_file() else depth
    if gt_depth is None:
        return
    gt_depth_mm = gt_depth.astype(np.float64) * depth_scale
    counts: Counter[int] = Counter()
    for k, (gt, info_entry, side_entry) in enumerate(zip(gts, infos, side)):
        iw = f"{where} instance {k}"
        iw_info = f"{sdir}/{schema.SCENE_GT_INFO_FILE} [{im_id}] instance {k}"
        iw_side = f"{sdir}/{SIDECAR_FILE} [{im_id}] instance {k}"
        ok = _check_fields(rep, iw, gt, schema.SCENE_GT)
        ok &= _check_fields(rep, iw_info, info_entry, schema.SCENE_GT_INFO)
        ok &= _check_fields(rep, iw_side, side_entry, schema.SIDECAR)
        if not ok:
            continue
        # typed records of the checked entries: the field names are the schema's
        R, t, obj_id = schema.parse_scene_gt_entry(gt)
        info = schema.GtInfo.from_entry(info_entry)
        extra = schema.SidecarInstance.from_entry(side_entry)
        stats.instances += 1
        if float(info.visib_fract) >= TARGET_VISIB_MIN:  # BOP19 targets
            counts[obj_id] += 1
        if extra.obj_id != obj_id:
            rep.error(iw_side, f"obj_id {extra.obj_id} != scene_gt {obj_id}")
        if abs(extra.visib_fract_measured - info.visib_fract) > 1e-6:
            rep.error(iw_side, "visib_fract_measured differs from scene_gt_info")
        _check_shape_points(checks, extra.shape_points_file)
        if str(obj_id) not in checks.models_info:
            rep.error(iw, f"obj_id {obj_id} not in models/{schema.MODELS_INFO_FILE}")
        _check_rotation(rep, iw, R)
        mask = _read_png(rep, sdir / "mask" / f"{name}_{k:06d}.png", np.uint8)
        visib = _read_png(rep, sdir / "mask_visib" / f"{name}_{k:06d}.png", np.uint8)
        if mask is None or visib is None:
            continue
        mask, visib = mask > 127, visib > 127
        _check_masks(checks, iw_info, info, mask, visib)
        if geometric and obj_id in checks.meshes:
            model_depth = _check_against_model(checks, sdir / "mask" / f"{name}_{k:06d}.png", iw_info, info,
                                               checks.meshes[obj_id], K, R, t, mask, gt_depth_mm.shape[:2])
            _check_depth(checks, gt_depth_path, k, gt_depth_mm, visib, model_depth)
    for obj_id, n in counts.items():
        checks.seen_targets.add(schema.Target(sid, im_id, obj_id, n))


def _check_shape_points(checks: _DatasetChecks, sp: str) -> None:
    """A shape-point file (relative to the root) is a ``(2048, 3) float32`` array of
    finite numbers (checked once per file)."""
    if sp in checks.shape_ok:
        return
    try:
        arr = np.load(checks.root / sp)
        checks.shape_ok[sp] = arr.shape == (2048, 3) and arr.dtype == np.float32 and bool(np.all(np.isfinite(arr)))
    except (OSError, ValueError):
        checks.shape_ok[sp] = False
    if not checks.shape_ok[sp]:
        checks.rep.error(checks.root / sp, "shape points must be a (2048, 3) float32 .npy")


def _check_masks(checks: _DatasetChecks, iw_info: str, info: schema.GtInfo, mask: np.ndarray,
                 visib: np.ndarray) -> None:
    """``scene_gt_info`` counts and boxes of one instance against its amodal ``mask`` and
    visible mask ``visib`` (``(h, w) bool``)."""
    rep = checks.rep
    n_vis = int(visib.sum())
    if n_vis != info.px_count_visib:
        rep.error(iw_info, f"px_count_visib {info.px_count_visib} but mask_visib has {n_vis} pixels")
    if info.px_count_all < int(mask.sum()):
        rep.error(iw_info, f"px_count_all {info.px_count_all} < amodal mask pixels {int(mask.sum())}")
    want_fract = info.px_count_visib / info.px_count_all if info.px_count_all else 0.0
    if abs(info.visib_fract - want_fract) > checks.visib_tol:
        rep.error(iw_info, f"visib_fract {info.visib_fract:.4f} != px_count_visib / px_count_all = {want_fract:.4f}")
    outside = int((visib & ~mask).sum())
    if outside > max(2, 0.005 * n_vis):
        rep.error(iw_info, f"{outside} visible pixels outside the amodal mask")
    if info.bbox_visib != _bbox(visib):
        rep.error(iw_info, f"bbox_visib {info.bbox_visib} != visible mask box {_bbox(visib)}")
    if info.px_count_valid > int(mask.sum()):
        rep.error(iw_info, "px_count_valid exceeds the amodal mask")


def _check_against_model(checks: _DatasetChecks, mask_path: Path, iw_info: str, info: schema.GtInfo,
                         model: _CastModel, K: np.ndarray, R: np.ndarray, t: np.ndarray,
                         mask: np.ndarray, image_hw: tuple[int, ...]) -> np.ndarray:
    """The amodal ``mask (h, w) bool``, ``px_count_all`` and ``bbox_obj`` of one instance
    against the model ray cast at its GT pose (``R (3, 3)``, ``t (3,)`` mm, ``K (3, 3)``)
    in an image of ``image_hw`` = ``(h, w)`` px (the depth image's); returns the model's
    depth ``(h, w)`` mm (0 off the model)."""
    rep, stats = checks.rep, checks.stats
    h, w = image_hw
    model_depth, count_all, bbox_all = _uncut_silhouette(model, K, R, t, w, h)
    model_mask = model_depth > 0
    union = int((model_mask | mask).sum())
    iou = float((model_mask & mask).sum() / union) if union else 1.0
    bx = info.bbox_obj
    inside = bx[0] >= 0 and bx[1] >= 0 and bx[0] + bx[2] <= w and bx[1] + bx[3] <= h and count_all == model_mask.sum()
    if inside:
        stats.iou.append(iou)
        if iou < checks.iou_min:
            rep.error(mask_path, f"IoU {iou:.4f} with the model ray cast at the GT pose (< {checks.iou_min})")
        if abs(info.px_count_all - count_all) > max(3, 0.02 * count_all):
            rep.error(iw_info, f"px_count_all {info.px_count_all} but the model's silhouette has {count_all} pixels")
    else:
        stats.border_instances += 1
        if count_all and abs(info.px_count_all - count_all) > max(3, 0.03 * count_all):
            rep.error(iw_info, f"px_count_all {info.px_count_all} but the uncut model silhouette has {count_all} pixels")
    if any(abs(a - b) > 2 for a, b in zip(bx, bbox_all)) and bbox_all[0] != -1:
        rep.error(iw_info, f"bbox_obj {bx} differs from the model silhouette box {bbox_all}")
    return model_depth


def _check_depth(checks: _DatasetChecks, gt_depth_path: Path, k: int, gt_depth_mm: np.ndarray, visib: np.ndarray,
                 model_depth: np.ndarray) -> None:
    """Ground-truth depth ``(h, w)`` mm equals the model's depth ``(h, w)`` mm on instance
    ``k``'s visible mask ``visib`` (median |Δ| below the tolerance)."""
    on = visib & (model_depth > 0) & (gt_depth_mm > 0)
    if on.sum() >= 10:
        med = float(np.median(np.abs(gt_depth_mm[on] - model_depth[on])))
        checks.stats.depth_median_mm.append(med)
        if med >= checks.depth_tol_mm:
            checks.rep.error(gt_depth_path, f"instance {k}: median |GT depth - model depth| {med:.3f} mm on the "
                                            f"visible mask (>= {checks.depth_tol_mm})")
    elif int(visib.sum()) >= 10:
        checks.rep.error(gt_depth_path, f"instance {k}: no GT depth on its visible mask")
