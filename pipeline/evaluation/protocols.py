"""Evaluation protocols: ``objaversepose``, ``bop19`` and ``relative-rotation``.

Each ``evaluate_*`` function takes a :class:`~pipeline.bop.reader.BopDataset` and one
method's results and returns a typed result (:mod:`.results`; ``to_dict()`` is the JSON
``poseforge eval`` writes): ``summary`` (the numbers tables print), ``per_category`` (or
per object), ``curves`` (data for plots) and ``instances`` (one record per scored
instance, for re-analysis).

Conventions (stated once, here):

* ObjaversePose: every GT instance of the split is a target; a target without a
  prediction has IoU 0 and NaN errors, which count as failures everywhere and are left
  out of mean / median errors (``coverage`` says how many had one). IoU success counts
  ``IoU >= tau`` (``strict``: ``>``) at 0.25 / 0.50 / 0.75, per occlusion level (the
  sidecar's target occlusion rounded to 0 / 25 / 50 / 75 %) and per category.
  A prediction without a size fails every IoU threshold (IoU 0) unless
  ``oracle_size``, which gives it the GT size and counts it (``n_sizes_from_gt``;
  :func:`~pipeline.evaluation.run.evaluate_files` then marks the row "[GT size]").
  Predictions that match no target (no GT instance of their obj_id left in their
  image, an image not in the split, an excluded anchor) are counted in
  ``n_unassigned_predictions``. ``exclude``: ``(scene_id, im_id, inst)`` targets left
  out (the anchors of the reference-based modes).
  Acc@15° / 30° are computed per category, then averaged (RelPose++ / 3DAHV). ADD-S and
  ADD use the GT's 2048 shape points (metres); AUC up to 0.1 m, FoundationPose
  convention (VOC alongside).
* Relative rotation: with ``expected`` (the canonical pair list) every listed pair is
  a target — a missing answer fails every Acc threshold and is left out of the mean
  error (``coverage`` says how many had one) — and pairs outside the list are counted
  (``n_pairs_not_in_list``), not scored; without it the given pairs are scored.
* BOP19: bop_toolkit's protocol -- targets from ``test_targets_bop19.json`` (made from
  ``scene_gt_info.json`` when absent), the top ``inst_count`` estimates per target
  group by score, greedy matching (:func:`~pipeline.evaluation.matching.match_bop19`),
  recall over all targets, MSSD thresholds × diameter, MSPD errors × 640 / width.
"""
from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..bop.reader import OCCLUSION_LEVELS, BopDataset, GtInstance, occlusion_bin
from ..bop.results import BopEstimate
from ..bop.schema import MODELS_INFO_FILE, TARGETS_FILE, VISIB_FRACT
from ..bop.targets import VISIB_MIN, make_targets
from ..core.errors import InputError
from ..core.frames import M_TO_MM
from ..core.symmetry import SymmetryError, parse_symmetry
from ..metrics import (
    MSPD_THRESHOLDS,
    MSSD_THRESHOLDS,
    VSD_DELTA_MM,
    VSD_TAUS,
    VSD_THRESHOLDS,
    ModelRenderer,
    add_batch,
    adds_batch,
    auc,
    chamfer,
    depth_to_distance,
    iou_3d_symmetric_batch,
    mspd_batch,
    mssd_batch,
    n_deg_m_cm,
    per_category_mean,
    rotation_error_batch,
    symmetry_transforms,
    translation_error_batch,
    vsd_from_distances,
)
from .matching import assign_nearest, match_bop19
from .predictions import Prediction, RelativePair
from .results import (
    BopCurves,
    BopResult,
    BopScores,
    BopSummary,
    InstanceScore,
    IouBlock,
    ObjaversePoseBlock,
    ObjaversePoseCurves,
    ObjaversePoseResult,
    ObjaversePoseSummary,
    PairScore,
    RelativeRotationBlock,
    RelativeRotationCurves,
    RelativeRotationResult,
    RelativeRotationSummary,
    RotationSummary,
    TargetId,
)

PROTOCOLS = ("objaversepose", "bop19", "relative-rotation")
IOU_THRESHOLDS = (0.25, 0.5, 0.75)
ACC_THRESHOLDS_DEG = (15.0, 30.0)
NDEG_MCM = ((5, 5), (10, 5), (10, 10))
CURVE_IOU = np.round(np.linspace(0.0, 1.0, 101), 4)


def level_key(level: float) -> str:
    return f"{int(round(level * 100))}%"


def _T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``(4, 4)`` transform of ``R (3, 3)``, ``t (3,)``."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def _nanmean(x: ArrayLike) -> float:
    a = np.asarray(x, dtype=np.float64)
    a = a[np.isfinite(a)]
    return float(a.mean()) if len(a) else float("nan")


def _nanmedian(x: ArrayLike) -> float:
    a = np.asarray(x, dtype=np.float64)
    a = a[np.isfinite(a)]
    return float(np.median(a)) if len(a) else float("nan")


def _rotation_summary(errors: ArrayLike, categories: Sequence[str]) -> RotationSummary:
    """Mean / median error (instances with a prediction) and Acc@15°/30° (per category,
    then averaged; missing predictions fail). ``errors: (n,)`` degrees, NaN = missing;
    ``categories: (n,)``."""
    errs = np.asarray(errors, dtype=np.float64)
    acc = []
    for thr in ACC_THRESHOLDS_DEG:
        hits = (errs < thr).astype(np.float64)
        avg, _ = per_category_mean(hits.tolist(), categories)
        acc.append(avg)
    return RotationSummary(_nanmean(errs), _nanmedian(errs), *acc)


def _label(ds: BopDataset, scene_id: int, gt: GtInstance) -> str:
    """The sidecar symmetry label of a GT instance, normalized; errors name the sidecar."""
    try:
        return str(parse_symmetry(gt.extra.get("symmetry", "none")))
    except SymmetryError as e:
        raise InputError(f"instance {gt.index}: {e}", ds.scene_dir(scene_id) / "scene_objaversepose.json") from None


def _object_symmetry(ds: BopDataset, scene_id: int, gt: GtInstance) -> str | dict:
    """The GT's symmetry: the sidecar label when present, else the BOP model_info."""
    if gt.extra.get("symmetry") is not None:
        return _label(ds, scene_id, gt)
    return ds.model_info(gt.obj_id)


@dataclass(frozen=True)
class _Target(TargetId):
    """One ObjaversePose target (a GT instance of the split) and the prediction assigned
    to it. ``size_g: (3,)`` m, the sidecar's; ``occlusion_level``: the sidecar's, binned."""

    gt: GtInstance
    size_g: np.ndarray
    pred: Prediction | None


def evaluate_objaversepose(ds: BopDataset, predictions: list[Prediction], progress: Callable[[], None] | None = None,
                           oracle_size: bool = False, exclude: set[tuple[int, int, int]] | None = None,
                           ) -> ObjaversePoseResult:
    """ObjaversePose protocol for category-level predictions (pose, size, optional shape);
    ``oracle_size`` and ``exclude`` (``(scene_id, im_id, inst)``) as in the module docstring.

    Staged like bop_toolkit: targets and their assigned predictions
    (:func:`_objaversepose_targets`), errors per target (:func:`_objaversepose_errors`),
    then scores (:func:`_objaversepose_scores`)."""
    exclude = exclude or set()
    records, used = _objaversepose_targets(ds, predictions, exclude, progress)
    errors = _objaversepose_errors(ds, records, oracle_size)
    return _objaversepose_scores(records, errors, predictions, n_unassigned=len(predictions) - used,
                                oracle_size=oracle_size, n_excluded=len(exclude))


def _objaversepose_targets(ds: BopDataset, predictions: list[Prediction], exclude: set[tuple[int, int, int]],
                          progress: Callable[[], None] | None = None) -> tuple[list[_Target], int]:
    """Every GT instance of the split not in ``exclude`` as a target, with the prediction
    assigned to it per image and object (nearest translation, score order, a given
    ``inst`` kept); returns the targets and how many predictions were assigned."""
    if not ds.has_sidecar():
        raise InputError("no scene_objaversepose.json: not an ObjaversePose dataset (use --protocol bop19)", ds.split_dir)
    by_image: dict[tuple[int, int], list[Prediction]] = defaultdict(list)
    for p in predictions:
        by_image[(p.scene_id, p.im_id)].append(p)
    records: list[_Target] = []
    used = 0
    for scene_id in ds.scene_ids():
        for im_id in ds.image_ids(scene_id):
            gts = [g for g in ds.gt(scene_id, im_id) if (scene_id, im_id, g.index) not in exclude]
            assigned = _assign_predictions(gts, by_image.pop((scene_id, im_id), []))
            used += len(assigned)
            for g in gts:
                size = g.extra.get("size")
                if size is None:
                    raise InputError(f"image {im_id} instance {g.index}: sidecar entry without size", ds.scene_dir(scene_id))
                records.append(_Target(
                    scene_id=scene_id, im_id=im_id, inst=g.index, obj_id=g.obj_id,
                    category=g.extra.get("category") or f"obj_{g.obj_id:06d}",
                    symmetry=_label(ds, scene_id, g),
                    occlusion_level=occlusion_bin(g.extra.get("occlusion_level", 0.0)),
                    gt=g, size_g=np.asarray(size, dtype=np.float64), pred=assigned.get(g.index),
                ))
            if progress:
                progress()
    return records, used


def _assign_predictions(gts: list[GtInstance], preds: list[Prediction]) -> dict[int, Prediction]:
    """GT index → the prediction of one image assigned to it (per object:
    :func:`~pipeline.evaluation.matching.assign_nearest` on translation distance, m)."""
    assigned: dict[int, Prediction] = {}
    by_index = {g.index: g for g in gts}
    for obj_id in sorted({g.obj_id for g in gts}):
        g_idx = [g.index for g in gts if g.obj_id == obj_id]
        p_obj = [p for p in preds if p.obj_id == obj_id]
        if not p_obj:
            continue
        dist = np.array([[np.linalg.norm(p.t - by_index[j].t / M_TO_MM) for j in g_idx] for p in p_obj])
        fixed = [g_idx.index(p.inst) if p.inst in g_idx else None for p in p_obj]
        match = assign_nearest(dist, [p.score for p in p_obj], fixed)
        for p, m in zip(p_obj, match):
            if m >= 0:
                assigned[g_idx[m]] = p
    return assigned


@dataclass
class _ObjaversePoseErrors:
    """Errors of ``n`` ObjaversePose targets (target order), before any threshold:
    ``iou (n,)`` (0 without a prediction or a size), ``rot_deg (n,)``, ``trans_m (n,)``
    (NaN without a prediction), ``adds_m``, ``add_m (n,)`` (inf without a prediction or
    shape points), ``chamfer_l2_m``, ``chamfer_sq_m2 (n,)`` (NaN without predicted shape
    points), ``has (n,) bool`` (a prediction was assigned); ``n_without_size``: assigned
    predictions without a size, ``n_sizes_from_gt``: of those, given the GT size."""

    iou: np.ndarray
    rot_deg: np.ndarray
    trans_m: np.ndarray
    adds_m: np.ndarray
    add_m: np.ndarray
    chamfer_l2_m: np.ndarray
    chamfer_sq_m2: np.ndarray
    has: np.ndarray
    n_without_size: int = 0
    n_sizes_from_gt: int = 0


def _objaversepose_errors(ds: BopDataset, records: list[_Target], oracle_size: bool = False) -> _ObjaversePoseErrors:
    """The errors of every target's assigned prediction, batched by symmetry label (IoU,
    rotation, translation) and by shape-point file (ADD-S, ADD, Chamfer)."""
    n = len(records)
    err = _ObjaversePoseErrors(
        iou=np.zeros(n), rot_deg=np.full(n, np.nan), trans_m=np.full(n, np.nan), adds_m=np.full(n, np.inf),
        add_m=np.full(n, np.inf), chamfer_l2_m=np.full(n, np.nan), chamfer_sq_m2=np.full(n, np.nan),
        has=np.array([r.pred is not None for r in records], bool))
    groups: dict[str, list[int]] = defaultdict(list)
    for i, r in enumerate(records):
        if r.pred is not None:
            groups[r.symmetry].append(i)
    predicted = {i: r.pred for i, r in enumerate(records) if r.pred is not None}
    for label, idx in groups.items():
        R_e = np.array([predicted[i].R for i in idx])
        t_e = np.array([predicted[i].t for i in idx])
        R_g = np.array([records[i].gt.R for i in idx])
        t_g = np.array([records[i].gt.t / M_TO_MM for i in idx])
        size_g = np.array([records[i].size_g for i in idx])
        size_list, sized_list = [], []
        for i in idx:
            s = predicted[i].size
            if s is None:
                err.n_without_size += 1
                if oracle_size:
                    err.n_sizes_from_gt += 1
                    s = records[i].size_g
            sized_list.append(s is not None)
            size_list.append(records[i].size_g if s is None else s)  # placeholder where unsized: IoU set to 0 below
        size_e, sized = np.array(size_list), np.array(sized_list)
        box_iou = iou_3d_symmetric_batch(size_e, np.array([_T(R, t) for R, t in zip(R_e, t_e)]), size_g,
                                         np.array([_T(R, t) for R, t in zip(R_g, t_g)]), label)
        err.iou[idx] = np.where(sized, box_iou, 0.0)  # no size, no box: a failure at every threshold
        err.rot_deg[idx] = rotation_error_batch(R_e, R_g, label)
        err.trans_m[idx] = translation_error_batch(t_e, t_g)
    by_shape: dict[str, list[int]] = defaultdict(list)
    for i, r in enumerate(records):
        f = r.gt.extra.get("shape_points_file")
        if r.pred is not None and f:
            by_shape[f].append(i)
    for f, idx in by_shape.items():
        pts = ds.shape_points(f)
        pose_args = (np.array([predicted[i].R for i in idx]), np.array([predicted[i].t for i in idx]),
                     np.array([records[i].gt.R for i in idx]), np.array([records[i].gt.t / M_TO_MM for i in idx]), pts)
        err.adds_m[idx] = adds_batch(*pose_args)
        err.add_m[idx] = add_batch(*pose_args)
        for i in idx:
            sp = predicted[i].shape_points
            if sp is not None:
                err.chamfer_l2_m[i] = chamfer(sp, pts, "foundationpose")
                err.chamfer_sq_m2[i] = chamfer(sp, pts, "pytorch3d")
    return err


def _iou_block(iou: np.ndarray, mask: np.ndarray) -> IouBlock:
    """IoU success rates (``>=`` and strict ``>``) of the targets in ``mask``; ``iou (n,)``."""
    rates = {}
    sel = iou[mask]
    for thr in IOU_THRESHOLDS:
        rates[f"iou{int(thr * 100)}"] = float(np.mean(sel >= thr)) if len(sel) else float("nan")
        rates[f"iou{int(thr * 100)}_strict"] = float(np.mean(sel > thr)) if len(sel) else float("nan")
    return IouBlock(**rates, n=int(mask.sum()))


def _iou_blocks(iou: np.ndarray, levels: np.ndarray, mask: np.ndarray) -> dict[str, IouBlock]:
    """``{"all": ..., "0%": ..., "25%": ...}`` of the targets in ``mask``; ``levels (n,)``:
    binned occlusion levels."""
    return {"all": _iou_block(iou, mask),
            **{level_key(lv): _iou_block(iou, mask & (levels == lv)) for lv in OCCLUSION_LEVELS}}


def _pose_fields(err: _ObjaversePoseErrors, cats: np.ndarray, mask: np.ndarray) -> dict:
    """The keyword arguments of an :class:`ObjaversePoseBlock` but ``iou``, over the
    targets in ``mask``; ``cats (n,)``: their categories."""
    rot, trans = err.rot_deg, err.trans_m
    ndeg = {f"acc_{n_deg}deg{m_cm}cm": float(np.mean(n_deg_m_cm(rot[mask], trans[mask], n_deg, m_cm)))
            if mask.any() else float("nan") for n_deg, m_cm in NDEG_MCM}
    adds = np.where(np.isfinite(err.adds_m[mask]), err.adds_m[mask], np.nan)
    add = np.where(np.isfinite(err.add_m[mask]), err.add_m[mask], np.nan)
    return {
        "rotation": _rotation_summary(rot[mask], cats[mask].tolist()),
        "mean_trans_err_cm": _nanmean(trans[mask] * 100.0), **ndeg,
        "adds_auc": auc(adds, 0.1, "foundationpose"), "adds_auc_voc": auc(adds, 0.1, "voc"),
        "add_auc": auc(add, 0.1, "foundationpose"),
        "chamfer_l2_mean_m": _nanmean(err.chamfer_l2_m[mask]), "chamfer_sq_sum_m2": _nanmean(err.chamfer_sq_m2[mask]),
        "coverage": float(np.mean(err.has[mask])) if mask.any() else float("nan"),
    }


def _objaversepose_scores(records: list[_Target], err: _ObjaversePoseErrors, predictions: list[Prediction],
                         n_unassigned: int, oracle_size: bool, n_excluded: int) -> ObjaversePoseResult:
    """Summary, per-category blocks, curves and per-instance records from the errors
    ``err`` of ``records`` (thresholds: :data:`IOU_THRESHOLDS`, :data:`NDEG_MCM`,
    :data:`ACC_THRESHOLDS_DEG`; AUCs up to 0.1 m)."""
    n = len(records)
    iou, rot, trans = err.iou, err.rot_deg, err.trans_m
    cats = np.asarray([r.category for r in records])
    levels = np.array([r.occlusion_level for r in records])
    all_mask = np.ones(n, bool)
    times: dict[tuple[int, int], float] = {(p.scene_id, p.im_id): p.time for p in predictions if p.time >= 0}
    summary = ObjaversePoseSummary(iou=_iou_blocks(iou, levels, all_mask), **_pose_fields(err, cats, all_mask),
                                   mean_time_per_image_s=float(np.mean(list(times.values()))) if times else None)
    per_category = {}
    for c in sorted(set(cats.tolist())):
        m = cats == c
        per_category[c] = ObjaversePoseBlock(iou=_iou_blocks(iou, levels, m), **_pose_fields(err, cats, m))
    curves = ObjaversePoseCurves(
        iou_thresholds=CURVE_IOU.tolist(),
        iou_success={
            level_key(lv): [float(np.mean(iou[levels == lv] >= t)) if (levels == lv).any() else None for t in CURVE_IOU]
            for lv in OCCLUSION_LEVELS
        },
        rotation_errors_deg=rot.tolist(),
    )
    adds_m, add_m = err.adds_m, err.add_m
    instances = [
        InstanceScore(
            **r.target_fields(), has_prediction=bool(err.has[i]),
            iou=float(iou[i]), rot_err_deg=float(rot[i]), trans_err_m=float(trans[i]),
            adds_m=float(adds_m[i]) if np.isfinite(adds_m[i]) else None,
            add_m=float(add_m[i]) if np.isfinite(add_m[i]) else None,
            chamfer_l2_m=float(err.chamfer_l2_m[i]), chamfer_sq_m2=float(err.chamfer_sq_m2[i]))
        for i, r in enumerate(records)
    ]
    return ObjaversePoseResult(
        summary=summary, per_category=per_category, curves=curves, instances=instances, n_targets=n,
        n_predictions=len(predictions), n_unassigned_predictions=n_unassigned, n_without_size=err.n_without_size,
        n_sizes_from_gt=err.n_sizes_from_gt, oracle_size=bool(oracle_size), n_excluded_targets=n_excluded)


def evaluate_bop19(
    ds: BopDataset, estimates: list[BopEstimate], with_vsd: bool = True, max_step: float = 0.01,
    progress: Callable[[], None] | None = None, vsd_delta_mm: float = VSD_DELTA_MM,
) -> BopResult:
    """BOP19 protocol for a results CSV: AR_VSD, AR_MSSD, AR_MSPD, AR, plus ADD-S AUC.
    ``max_step``: rad, discretization of continuous symmetries; ``vsd_delta_mm``: VSD's
    misalignment tolerance δ (BOP19: 15 mm; bop_toolkit uses 5 mm for ITODD).

    Staged like bop_toolkit: per target group (image, object), the errors of every
    (estimate, GT) pair (:func:`_bop19_errors`), then per threshold the greedy matches
    counted as true positives (:func:`_count_true_positives`), then the scores
    (:func:`_bop19_scores`)."""
    groups = _bop19_target_groups(ds)
    by_key: dict[tuple[int, int, int], list[BopEstimate]] = defaultdict(list)
    for e in estimates:
        key = (e.scene_id, e.im_id, e.obj_id)
        if key in groups:
            by_key[key].append(e)
    n_taus, n_th = len(VSD_TAUS), len(VSD_THRESHOLDS)
    tp: dict[int, _TruePositives] = defaultdict(lambda: _TruePositives(
        np.zeros(len(MSSD_THRESHOLDS)), np.zeros(len(MSPD_THRESHOLDS)), np.zeros((n_taus, n_th))))
    adds_err: dict[int, list[float]] = defaultdict(list)
    vsd = _VsdRenders(ds, vsd_delta_mm) if with_vsd else None
    times: dict[tuple[int, int], float] = {}
    for (scene_id, im_id, obj_id), n_inst in sorted(groups.items()):
        acc = tp[obj_id]
        gts = [g for g in ds.gt(scene_id, im_id) if g.obj_id == obj_id]
        has_info = all(VISIB_FRACT in g.info for g in gts)
        valid = np.array([g.visib_fract >= VISIB_MIN if has_info else True for g in gts], bool)
        acc.n += n_inst
        ests = sorted(by_key.get((scene_id, im_id, obj_id), []), key=lambda e: -e.score)[:n_inst]
        if not ests or not gts:
            adds_err[obj_id].extend([np.inf] * int(valid.sum()))
            continue
        for e in ests:
            times[(scene_id, im_id)] = e.time
        errors = _bop19_errors(ds, scene_id, im_id, obj_id, ests, gts, max_step, vsd)
        scores = [e.score for e in ests]
        _count_true_positives(acc, errors, scores, valid)
        m = match_bop19(errors.adds_m, scores, np.inf)
        per_gt = np.full(len(gts), np.inf)
        for i, j in enumerate(m):
            if j >= 0:
                per_gt[j] = errors.adds_m[i, j]
        adds_err[obj_id].extend(per_gt[valid].tolist())
        if progress:
            progress()
    return _bop19_scores(tp, adds_err, times, n_estimates=len(estimates), with_vsd=with_vsd)


def _bop19_target_groups(ds: BopDataset) -> dict[tuple[int, int, int], int]:
    """``(scene_id, im_id, obj_id)`` → ``inst_count`` of the BOP19 targets (the
    dataset's target list, else made from ``scene_gt_info``)."""
    groups: dict[tuple[int, int, int], int] = {}
    for tg in ds.targets() or make_targets(ds):
        try:
            groups[(int(tg["scene_id"]), int(tg["im_id"]), int(tg["obj_id"]))] = int(tg.get("inst_count", 1))
        except (KeyError, ValueError, TypeError):
            raise InputError(f"bad target entry {tg!r}", ds.root / TARGETS_FILE) from None
    return groups


@dataclass(frozen=True)
class _Bop19Errors:
    """Errors of every (estimate, GT) pair of one target group, estimates by score:
    ``mssd (n_e, n_g)`` relative to the diameter, ``mspd (n_e, n_g)`` px at 640 px
    width, ``adds_m (n_e, n_g)`` m, ``vsd (n_e, n_g, n_taus)`` per VSD tau (``None``
    without VSD)."""

    mssd: np.ndarray
    mspd: np.ndarray
    adds_m: np.ndarray
    vsd: np.ndarray | None


class _VsdRenders:
    """What VSD reads across target groups: one ray-cast renderer per object and the
    distance image of the last test image (groups come image by image)."""

    def __init__(self, ds: BopDataset, delta_mm: float):
        self.ds, self.delta_mm = ds, float(delta_mm)
        self.renderers: dict[int, ModelRenderer] = {}
        self.test_dist: dict[tuple[int, int], np.ndarray] = {}

    def renderer(self, obj_id: int) -> ModelRenderer:
        if obj_id not in self.renderers:
            self.renderers[obj_id] = ModelRenderer(self.ds.model(obj_id))
        return self.renderers[obj_id]

    def test_distance(self, scene_id: int, im_id: int, K: np.ndarray, width: int, height: int) -> np.ndarray:
        """Distance image ``(h, w)`` mm of the test depth; its size must be the camera's."""
        key = (scene_id, im_id)
        if key not in self.test_dist:
            self.test_dist.clear()
            self.test_dist[key] = depth_to_distance(self.ds.depth_mm(scene_id, im_id), K)
        d_test = self.test_dist[key]
        if d_test.shape != (height, width):
            raise InputError(f"depth image {im_id} is {d_test.shape[1]}x{d_test.shape[0]}, camera says {width}x{height}",
                             self.ds.scene_dir(scene_id))
        return d_test

    def errors(self, scene_id: int, im_id: int, obj_id: int, ests: list[BopEstimate], gts: list[GtInstance],
               K: np.ndarray, width: int, height: int, diameter: float) -> np.ndarray:
        """VSD ``(n_e, n_g, n_taus)`` of every (estimate, GT) pair, over the union of
        their rendered boxes (1 where neither is in the image)."""
        rend = self.renderer(obj_id)
        d_test = self.test_distance(scene_id, im_id, K, width, height)

        def render(R: np.ndarray, t: np.ndarray) -> tuple[tuple[int, int, int, int] | None, np.ndarray]:
            roi = rend.roi(K, R, t, width, height)
            if roi is None:
                return None, np.zeros((height, width))
            return roi, depth_to_distance(rend.depth(K, R, t, width, height, roi), K)

        r_est = [render(e.R, e.t) for e in ests]
        r_gt = [render(g.R, g.t) for g in gts]
        e_vsd = np.ones((len(ests), len(gts), len(VSD_TAUS)))
        for i, (roi_e, d_e) in enumerate(r_est):
            for j, (roi_g, d_g) in enumerate(r_gt):
                boxes = [r for r in (roi_e, roi_g) if r is not None]
                if not boxes:
                    continue
                x0, y0 = min(b[0] for b in boxes), min(b[1] for b in boxes)
                x1, y1 = max(b[2] for b in boxes), max(b[3] for b in boxes)
                c = (slice(y0, y1), slice(x0, x1))
                e_vsd[i, j] = vsd_from_distances(d_test[c], d_e[c], d_g[c], self.delta_mm, VSD_TAUS, diameter)
        return e_vsd


def _bop19_errors(ds: BopDataset, scene_id: int, im_id: int, obj_id: int, ests: list[BopEstimate],
                  gts: list[GtInstance], max_step: float, vsd: _VsdRenders | None) -> _Bop19Errors:
    """MSSD, MSPD, ADD-S (and VSD with ``vsd``) of every (estimate, GT) pair of one
    target group (poses in mm; symmetries discretized at ``max_step`` rad)."""
    info = ds.model_info(obj_id)
    if "diameter" not in info:
        raise InputError(f"obj_id {obj_id} has no diameter", ds.models_dir / MODELS_INFO_FILE)
    diameter = float(info["diameter"])
    pts = ds.model_points(obj_id)
    syms = symmetry_transforms(info, max_step)
    K = ds.camera_K(scene_id, im_id)
    width, height = ds.image_size(scene_id, im_id)
    n_e, n_g = len(ests), len(gts)
    R_e = np.repeat(np.array([e.R for e in ests]), n_g, axis=0)
    t_e = np.repeat(np.array([e.t for e in ests]), n_g, axis=0)
    R_g = np.tile(np.array([g.R for g in gts]), (n_e, 1, 1))
    t_g = np.tile(np.array([g.t for g in gts]), (n_e, 1))
    return _Bop19Errors(
        mssd=mssd_batch(R_e, t_e, R_g, t_g, pts, syms).reshape(n_e, n_g) / diameter,
        mspd=mspd_batch(R_e, t_e, R_g, t_g, K, pts, syms).reshape(n_e, n_g) * (640.0 / width),
        adds_m=adds_batch(R_e, t_e, R_g, t_g, pts).reshape(n_e, n_g) / M_TO_MM,
        vsd=None if vsd is None else vsd.errors(scene_id, im_id, obj_id, ests, gts, K, width, height, diameter))


def _count_true_positives(acc: _TruePositives, errors: _Bop19Errors, scores: list[float], valid: np.ndarray) -> None:
    """Add one group's true positives to ``acc``: per threshold, the GT instances that a
    greedy match (:func:`~pipeline.evaluation.matching.match_bop19`) pairs with an
    estimate, counted where ``valid (n_g,) bool`` (visible enough)."""
    for i, thr in enumerate(MSSD_THRESHOLDS):
        m = match_bop19(errors.mssd, scores, thr)
        acc.mssd[i] += np.count_nonzero((m >= 0) & valid[np.maximum(m, 0)])
    for i, thr in enumerate(MSPD_THRESHOLDS):
        m = match_bop19(errors.mspd, scores, thr)
        acc.mspd[i] += np.count_nonzero((m >= 0) & valid[np.maximum(m, 0)])
    if errors.vsd is not None:
        for ti in range(len(VSD_TAUS)):
            for hi, thr in enumerate(VSD_THRESHOLDS):
                m = match_bop19(errors.vsd[:, :, ti], scores, thr)
                acc.vsd[ti, hi] += np.count_nonzero((m >= 0) & valid[np.maximum(m, 0)])


def _bop_scores_fields(blocks: list[_TruePositives], with_vsd: bool) -> dict:
    """The keyword arguments of :class:`BopScores` but ``adds_auc``: recalls per
    threshold and their means over the targets of ``blocks``."""
    n = sum(b.n for b in blocks)
    if n == 0:
        return {"ar": float("nan"), "ar_vsd": float("nan"), "ar_mssd": float("nan"), "ar_mspd": float("nan"),
                "n_targets": 0}
    # true-positive counts: integers held as floats, so the sum is exact in any order
    mssd_rec = np.sum([b.mssd for b in blocks], axis=0) / n
    mspd_rec = np.sum([b.mspd for b in blocks], axis=0) / n
    vsd_rec = np.sum([b.vsd for b in blocks], axis=0) / n
    out = {"ar_mssd": float(mssd_rec.mean()), "ar_mspd": float(mspd_rec.mean()), "n_targets": int(n),
           "recall_mssd": mssd_rec.tolist(), "recall_mspd": mspd_rec.tolist()}
    if with_vsd:
        out["ar_vsd"] = float(vsd_rec.mean())
        out["recall_vsd"] = vsd_rec.tolist()
        out["ar"] = float((out["ar_vsd"] + out["ar_mssd"] + out["ar_mspd"]) / 3.0)
    else:
        out["ar_vsd"] = float("nan")
        out["ar"] = float("nan")
    return out


def _bop19_scores(tp: dict[int, _TruePositives], adds_err: dict[int, list[float]],
                  times: dict[tuple[int, int], float], n_estimates: int, with_vsd: bool) -> BopResult:
    """Summary and per-object scores from the true positives ``tp`` and the matched
    ADD-S errors (m, inf = missed) of each object."""
    all_adds = np.concatenate([np.asarray(v, dtype=np.float64) for v in adds_err.values()]) if adds_err else np.zeros(0)
    all_adds = np.where(np.isfinite(all_adds), all_adds, np.nan)
    valid_times = [t for t in times.values() if t >= 0]
    summary = BopSummary(**_bop_scores_fields(list(tp.values()), with_vsd), adds_auc=auc(all_adds, 0.1, "foundationpose"),
                         adds_auc_voc=auc(all_adds, 0.1, "voc"),
                         mean_time_per_image_s=float(np.mean(valid_times)) if valid_times else None)
    per_object = {}
    for obj_id in sorted(tp):
        a = np.asarray(adds_err.get(obj_id, []), dtype=np.float64)
        per_object[f"obj_{obj_id:06d}"] = BopScores(**_bop_scores_fields([tp[obj_id]], with_vsd),
                                                    adds_auc=auc(np.where(np.isfinite(a), a, np.nan), 0.1, "foundationpose"))
    return BopResult(summary=summary, per_category=per_object,
                     curves=BopCurves(MSSD_THRESHOLDS.tolist(), MSPD_THRESHOLDS.tolist()),
                     n_targets=summary.n_targets, n_estimates=n_estimates, vsd=with_vsd)


@dataclass
class _TruePositives:
    """BOP19 true-positive counts of one object: per MSSD / MSPD threshold, per VSD
    ``(tau, threshold)``; ``n``: targets (GT instances to find)."""

    mssd: np.ndarray
    mspd: np.ndarray
    vsd: np.ndarray
    n: int = 0


def evaluate_relative_rotation(ds: BopDataset, pairs: list[RelativePair],
                               expected: list[tuple[int, int, int, int]] | None = None) -> RelativeRotationResult:
    """Relative-rotation protocol: symmetry-aware error of ``R_rel`` against
    ``R_query R_ref^T``, i.e. ``rotation_error(R_rel R_ref, R_query, symmetry)``.
    ``expected``: the pair list ``[(scene_id, obj_id, ref_im_id, query_im_id)]`` every
    method is scored on (missing pairs fail, others are counted, not scored)."""
    errs: list[float] = []
    cats: list[str] = []
    recs: list[PairScore] = []
    not_listed = 0
    keyed: list[tuple[tuple[int, int, int, int], RelativePair | None]] = [
        ((p.scene_id, p.obj_id, p.ref_im_id, p.query_im_id), p) for p in pairs]
    if expected is not None:
        given = dict(keyed)
        not_listed = len(set(given) - set(expected))
        keyed = [(k, given.get(k)) for k in expected]  # None: no answer, a failure
    times = [p.time for _, p in keyed if p is not None and p.time >= 0]
    for (scene_id, obj_id, ref_im_id, query_im_id), p in keyed:
        inst = p.inst if p is not None else None
        gr = _pick_instance(ds, scene_id, ref_im_id, obj_id, inst)
        gq = _pick_instance(ds, scene_id, query_im_id, obj_id, inst)
        sym = _object_symmetry(ds, scene_id, gq)
        e = float("nan") if p is None else float(rotation_error_batch((p.R @ gr.R)[None], gq.R[None], sym)[0])
        cat = gq.extra.get("category") or f"obj_{obj_id:06d}"
        errs.append(e)
        cats.append(cat)
        recs.append(PairScore(scene_id, obj_id, ref_im_id, query_im_id, cat, e))
    summary = RelativeRotationSummary(
        rotation=_rotation_summary(errs, cats), n_pairs=len(keyed),
        coverage=float(np.mean(np.isfinite(errs))) if errs else float("nan"),
        mean_time_per_pair_s=float(np.mean(times)) if times else None)
    per_category = {}
    for c in sorted(set(cats)):
        m = np.asarray(cats) == c
        per_category[c] = RelativeRotationBlock(rotation=_rotation_summary(np.asarray(errs)[m], np.asarray(cats)[m].tolist()),
                                                n_pairs=int(m.sum()))
    return RelativeRotationResult(summary=summary, per_category=per_category,
                                  curves=RelativeRotationCurves(errs), instances=recs,
                                  pair_list="canonical" if expected else "file", n_pairs_not_in_list=not_listed)


def _pick_instance(ds: BopDataset, scene_id: int, im_id: int, obj_id: int, inst: int | None) -> GtInstance:
    gts = ds.gt(scene_id, im_id)
    if inst is not None:
        if not 0 <= inst < len(gts) or gts[inst].obj_id != obj_id:
            raise InputError(f"scene {scene_id} image {im_id}: no instance {inst} of obj_id {obj_id}", ds.scene_dir(scene_id))
        return gts[inst]
    cand = [g for g in gts if g.obj_id == obj_id]
    if len(cand) != 1:
        raise InputError(
            f"scene {scene_id} image {im_id}: obj_id {obj_id} has {len(cand)} instances; give 'inst' in the pair",
            ds.scene_dir(scene_id),
        )
    return cand[0]
