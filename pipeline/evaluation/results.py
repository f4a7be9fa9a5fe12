"""Evaluation results as types: what the protocols return and the report reads.

One result type per protocol (:data:`EvaluationResult`):
:class:`ObjaversePoseResult`, :class:`BopResult`, :class:`RelativeRotationResult`. Each
holds a ``summary`` (the numbers tables print), ``per_category`` (per object for BOP19),
``curves`` (plot data) and, for the two category-level protocols, ``instances`` (one
record per scored target or pair, for re-analysis), plus counts. The small blocks
(:class:`IouBlock`, :class:`RotationSummary`, ...) are frozen.

``to_dict()`` gives the JSON ``poseforge eval`` writes in ``results.json`` /
``instances_<method>.json``: its keys, their order and the values' types (``float``,
``int``, ``None``, lists) are the file format, kept byte-identical (``tests/test_golden_eval.py``).
Units: errors in degrees (``_deg``), metres (``_m``, ``_m2``) or centimetres (``_cm``);
rates, recalls, AUCs and coverage are fractions in [0, 1]; NaN where nothing was scored.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

JsonDict = dict[str, Any]


@dataclass(frozen=True)
class IouBlock:
    """3D IoU success rates over a set of targets: ``iouNN`` = share with ``IoU >= NN/100``,
    ``iouNN_strict`` with ``IoU > NN/100`` (NaN when ``n == 0``); ``n``: targets."""

    iou25: float
    iou25_strict: float
    iou50: float
    iou50_strict: float
    iou75: float
    iou75_strict: float
    n: int

    def success(self, threshold: float) -> float:
        """The (non-strict) success rate at an IoU threshold of 0.25, 0.5 or 0.75."""
        return {0.25: self.iou25, 0.5: self.iou50, 0.75: self.iou75}[threshold]

    def to_dict(self) -> JsonDict:
        return {"iou25": self.iou25, "iou25_strict": self.iou25_strict, "iou50": self.iou50,
                "iou50_strict": self.iou50_strict, "iou75": self.iou75, "iou75_strict": self.iou75_strict, "n": self.n}


@dataclass(frozen=True)
class RotationSummary:
    """Mean / median rotation error in degrees (scored items only; NaN if none) and
    Acc@15° / 30° (fractions: per category, then averaged; missing answers fail)."""

    mean_rot_err_deg: float
    median_rot_err_deg: float
    acc_15deg: float
    acc_30deg: float

    def to_dict(self) -> JsonDict:
        return {"mean_rot_err_deg": self.mean_rot_err_deg, "median_rot_err_deg": self.median_rot_err_deg,
                "acc_15deg": self.acc_15deg, "acc_30deg": self.acc_30deg}


@dataclass(frozen=True, kw_only=True)
class ObjaversePoseBlock:
    """ObjaversePose scores of a set of targets (all, or one category).

    ``iou``: ``{"all" | "<occlusion>%": IouBlock}``; ``rotation``; ``mean_trans_err_cm``;
    ``acc_<n>deg<m>cm``: share within n° and m cm; ``adds_auc`` / ``add_auc``: AUC up to
    0.1 m (FoundationPose trapezoid), ``adds_auc_voc`` (VOC); Chamfer means in m / m²;
    ``coverage``: share of targets with a prediction."""

    iou: dict[str, IouBlock]
    rotation: RotationSummary
    mean_trans_err_cm: float
    acc_5deg5cm: float
    acc_10deg5cm: float
    acc_10deg10cm: float
    adds_auc: float
    adds_auc_voc: float
    add_auc: float
    chamfer_l2_mean_m: float
    chamfer_sq_sum_m2: float
    coverage: float

    def to_dict(self) -> JsonDict:
        return {"iou": {k: b.to_dict() for k, b in self.iou.items()}, **self.rotation.to_dict(),
                "mean_trans_err_cm": self.mean_trans_err_cm, "5deg5cm": self.acc_5deg5cm,
                "10deg5cm": self.acc_10deg5cm, "10deg10cm": self.acc_10deg10cm, "adds_auc": self.adds_auc,
                "adds_auc_voc": self.adds_auc_voc, "add_auc": self.add_auc, "chamfer_l2_mean_m": self.chamfer_l2_mean_m,
                "chamfer_sq_sum_m2": self.chamfer_sq_sum_m2, "coverage": self.coverage}


@dataclass(frozen=True, kw_only=True)
class ObjaversePoseSummary(ObjaversePoseBlock):
    """The block of all targets, with the mean time per image (s; ``None``: no times given)."""

    mean_time_per_image_s: float | None

    def to_dict(self) -> JsonDict:
        return {**super().to_dict(), "mean_time_per_image_s": self.mean_time_per_image_s}


@dataclass(frozen=True)
class ObjaversePoseCurves:
    """``iou_thresholds: (101,)`` 0..1; ``iou_success``: ``{"<occlusion>%": (101,)}``
    success rate per threshold (``None`` entries: no target at that level);
    ``rotation_errors_deg: (n_targets,)`` (NaN: no prediction)."""

    iou_thresholds: list[float]
    iou_success: dict[str, list[float | None]]
    rotation_errors_deg: list[float]

    def to_dict(self) -> JsonDict:
        return {"iou_thresholds": self.iou_thresholds, "iou_success": self.iou_success,
                "rotation_errors_deg": self.rotation_errors_deg}


@dataclass(frozen=True)
class TargetId:
    """Which ObjaversePose target: GT instance ``inst`` of image ``im_id`` in scene
    ``scene_id``, its category and symmetry label, ``occlusion_level`` 0 / 0.25 / 0.5 / 0.75."""

    scene_id: int
    im_id: int
    inst: int
    obj_id: int
    category: str
    symmetry: str
    occlusion_level: float

    def target_fields(self) -> dict[str, Any]:
        """The identity fields alone (to build another record of the same target)."""
        return {"scene_id": self.scene_id, "im_id": self.im_id, "inst": self.inst, "obj_id": self.obj_id,
                "category": self.category, "symmetry": self.symmetry, "occlusion_level": self.occlusion_level}


@dataclass(frozen=True)
class InstanceScore(TargetId):
    """One scored ObjaversePose target: errors NaN (``adds_m`` / ``add_m``: ``None``)
    without a prediction or shape points; ``trans_err_m``, ``adds_m``, ``add_m``,
    ``chamfer_l2_m`` in metres, ``chamfer_sq_m2`` m²."""

    has_prediction: bool
    iou: float
    rot_err_deg: float
    trans_err_m: float
    adds_m: float | None
    add_m: float | None
    chamfer_l2_m: float
    chamfer_sq_m2: float

    def to_dict(self) -> JsonDict:
        return {**self.target_fields(), "has_prediction": self.has_prediction, "iou": self.iou, "rot_err_deg": self.rot_err_deg,
                "trans_err_m": self.trans_err_m, "adds_m": self.adds_m, "add_m": self.add_m,
                "chamfer_l2_m": self.chamfer_l2_m, "chamfer_sq_m2": self.chamfer_sq_m2}


@dataclass(frozen=True)
class ObjaversePoseResult:
    """The ObjaversePose protocol's result (conventions: :mod:`.protocols`).

    ``query_mode`` / ``query_mode_stated``: the mode a predictions file states
    (:func:`~pipeline.evaluation.run.evaluate_file` sets them; the JSON has a
    ``query_mode`` key, possibly ``null``, only when the result came from a predictions
    file, not from a BOP CSV)."""

    protocol: ClassVar[str] = "objaversepose"
    summary: ObjaversePoseSummary
    per_category: dict[str, ObjaversePoseBlock]
    curves: ObjaversePoseCurves
    instances: list[InstanceScore]
    n_targets: int
    n_predictions: int
    n_unassigned_predictions: int
    n_without_size: int
    n_sizes_from_gt: int
    oracle_size: bool
    n_excluded_targets: int
    query_mode: str | None = None
    query_mode_stated: bool = False

    def to_dict(self, instances: bool = True) -> JsonDict:
        """The JSON of ``results.json`` (``instances=False``: without the per-target records)."""
        out: JsonDict = {"protocol": self.protocol, "summary": self.summary.to_dict(),
                         "per_category": {c: b.to_dict() for c, b in self.per_category.items()},
                         "curves": self.curves.to_dict()}
        if instances:
            out["instances"] = [r.to_dict() for r in self.instances]
        out.update({"n_targets": self.n_targets, "n_predictions": self.n_predictions,
                    "n_unassigned_predictions": self.n_unassigned_predictions, "n_without_size": self.n_without_size,
                    "n_sizes_from_gt": self.n_sizes_from_gt, "oracle_size": self.oracle_size,
                    "n_excluded_targets": self.n_excluded_targets})
        if self.query_mode_stated:
            out["query_mode"] = self.query_mode
        return out


@dataclass(frozen=True, kw_only=True)
class BopScores:
    """BOP19 average recalls (fractions) of a set of targets: ``ar`` = mean of ``ar_vsd``,
    ``ar_mssd``, ``ar_mspd`` (NaN without VSD or without targets); ``recall_*``: recall
    per threshold (``recall_vsd: (n_taus, n_thresholds)``; ``None`` without targets, or
    without VSD); ``adds_auc``: ADD-S AUC up to 0.1 m; ``n_targets``: GT instances to find."""

    ar: float
    ar_vsd: float
    ar_mssd: float
    ar_mspd: float
    n_targets: int
    recall_mssd: list[float] | None = None
    recall_mspd: list[float] | None = None
    recall_vsd: list[list[float]] | None = None
    adds_auc: float

    def to_dict(self) -> JsonDict:
        if self.recall_mssd is None:  # no targets
            out: JsonDict = {"AR": self.ar, "AR_VSD": self.ar_vsd, "AR_MSSD": self.ar_mssd, "AR_MSPD": self.ar_mspd,
                             "n_targets": self.n_targets}
        else:
            out = {"AR_MSSD": self.ar_mssd, "AR_MSPD": self.ar_mspd, "n_targets": self.n_targets,
                   "recall_mssd": self.recall_mssd, "recall_mspd": self.recall_mspd, "AR_VSD": self.ar_vsd}
            if self.recall_vsd is not None:
                out["recall_vsd"] = self.recall_vsd
            out["AR"] = self.ar
        out["adds_auc"] = self.adds_auc
        return out


@dataclass(frozen=True, kw_only=True)
class BopSummary(BopScores):
    """The scores of all targets, with the VOC ADD-S AUC and the mean time per image (s)."""

    adds_auc_voc: float
    mean_time_per_image_s: float | None

    def to_dict(self) -> JsonDict:
        return {**super().to_dict(), "adds_auc_voc": self.adds_auc_voc, "mean_time_per_image_s": self.mean_time_per_image_s}


@dataclass(frozen=True)
class BopCurves:
    """The MSSD thresholds (× diameter) and MSPD thresholds (px at 640 wide)."""

    mssd_thresholds: list[float]
    mspd_thresholds: list[float]

    def to_dict(self) -> JsonDict:
        return {"mssd_thresholds": self.mssd_thresholds, "mspd_thresholds": self.mspd_thresholds}


@dataclass(frozen=True)
class BopResult:
    """The BOP19 protocol's result: ``per_category`` is per object (``"obj_000001"``);
    ``n_estimates``: rows of the results file; ``vsd``: whether VSD was computed."""

    protocol: ClassVar[str] = "bop19"
    summary: BopSummary
    per_category: dict[str, BopScores]
    curves: BopCurves
    n_targets: int
    n_estimates: int
    vsd: bool

    def to_dict(self, instances: bool = True) -> JsonDict:
        """The JSON of ``results.json`` (BOP19 keeps no per-target records)."""
        return {"protocol": self.protocol, "summary": self.summary.to_dict(),
                "per_category": {o: b.to_dict() for o, b in self.per_category.items()}, "curves": self.curves.to_dict(),
                "n_targets": self.n_targets, "n_estimates": self.n_estimates, "vsd": self.vsd}


@dataclass(frozen=True, kw_only=True)
class RelativeRotationBlock:
    """Relative-rotation scores of a set of pairs (one category)."""

    rotation: RotationSummary
    n_pairs: int

    def to_dict(self) -> JsonDict:
        return {**self.rotation.to_dict(), "n_pairs": self.n_pairs}


@dataclass(frozen=True, kw_only=True)
class RelativeRotationSummary(RelativeRotationBlock):
    """All pairs: with ``coverage`` (share answered) and the mean time per pair (s)."""

    coverage: float
    mean_time_per_pair_s: float | None

    def to_dict(self) -> JsonDict:
        return {**super().to_dict(), "coverage": self.coverage, "mean_time_per_pair_s": self.mean_time_per_pair_s}


@dataclass(frozen=True)
class PairScore:
    """One scored pair; ``rot_err_deg`` NaN when the method gave no answer."""

    scene_id: int
    obj_id: int
    ref_im_id: int
    query_im_id: int
    category: str
    rot_err_deg: float

    def to_dict(self) -> JsonDict:
        return {"scene_id": self.scene_id, "obj_id": self.obj_id, "ref_im_id": self.ref_im_id,
                "query_im_id": self.query_im_id, "category": self.category, "rot_err_deg": self.rot_err_deg}


@dataclass(frozen=True)
class RelativeRotationCurves:
    """``rotation_errors_deg: (n_pairs,)`` (NaN: no answer)."""

    rotation_errors_deg: list[float]

    def to_dict(self) -> JsonDict:
        return {"rotation_errors_deg": self.rotation_errors_deg}


@dataclass(frozen=True)
class RelativeRotationResult:
    """The relative-rotation protocol's result. ``pair_list``: ``"canonical"`` (the
    dataset's pair list was scored) or ``"file"`` (the pairs given);
    ``n_pairs_not_in_list``: given pairs outside the canonical list (not scored)."""

    protocol: ClassVar[str] = "relative-rotation"
    summary: RelativeRotationSummary
    per_category: dict[str, RelativeRotationBlock]
    curves: RelativeRotationCurves
    instances: list[PairScore] = field(default_factory=list)
    pair_list: str = "file"
    n_pairs_not_in_list: int = 0

    def to_dict(self, instances: bool = True) -> JsonDict:
        """The JSON of ``results.json`` (``instances=False``: without the per-pair records)."""
        out: JsonDict = {"protocol": self.protocol, "summary": self.summary.to_dict(),
                         "per_category": {c: b.to_dict() for c, b in self.per_category.items()},
                         "curves": self.curves.to_dict()}
        if instances:
            out["instances"] = [r.to_dict() for r in self.instances]
        out.update({"pair_list": self.pair_list, "n_pairs_not_in_list": self.n_pairs_not_in_list})
        return out


#: What ``evaluate_objaversepose`` / ``evaluate_bop19`` / ``evaluate_relative_rotation`` return.
EvaluationResult = ObjaversePoseResult | BopResult | RelativeRotationResult
