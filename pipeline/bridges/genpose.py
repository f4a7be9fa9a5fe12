"""GenPose++ / Omni6DPose results: ``detect_match.pkl`` → poseforge predictions.

Format checked against **Omni6DPose/GenPose2 at commit 1a1a907f** (2024-08-12), file
``runners/evaluation_single.py`` (``get_detect_match`` pickles one
``cutoop.eval_utils.DetectMatch`` for the whole test set to
``results/evaluation_results/<result_dir>/detect_match.pkl``; each row is one GT-detected
object: ``image_path = <frame prefix> + 'color.png'``; ``pred_size`` clamped to ≥ 1e-3;
then ``calibrate_rotation()``), and **Omni6DPose/Omni6DPoseAPI** (cutoop, commit c1ed906),
file ``common/eval_utils.py`` (``DetectMatch`` fields, per row: ``gt_affine (N, 4, 4)``
without scaling, ``gt_size (N, 3)``, ``pred_affine (N, 4, 4)``, ``pred_size (N, 3)``
box side lengths, ``detect_scores (N,)`` or ``None``, ``image_path``; metres).

The pickle is read with :func:`pipeline.bridges.safe_pickle.load_restricted`: the
toolkit's classes (``DetectMatch``, ``DetectOutput``, ``SymLabel``,
``CameraIntrinsicsBase``) become inert stand-ins holding their fields; nothing of
``cutoop`` is imported or run, and any other class is refused.

Mapping back: the image from ``image_path`` (``.../<scene digits>/<im digits>_color.png``,
the frame prefixes :mod:`pipeline.bridges.omni6dpose` writes); the instance from
``gt_affine``: the image's GT instance at that translation (within ``match_tol_m``, 5 mm
by default — a larger gap means the file was made on other data and is reported).
``R = pred_affine[:3, :3]`` (must be a rotation), ``t = pred_affine[:3, 3]`` m,
``size = pred_size`` m. ``frame_fix`` maps other object axes as in
:mod:`pipeline.bridges.nocs`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..bop.reader import BopDataset
from ..core.errors import InputError
from ..core.frames import snap_rotation
from ..evaluation.predictions import Prediction, check_size
from .common import ImportReport, nearest_gt
from .nocs import check_frame_fix, image_ids_from_path
from .safe_pickle import load_restricted, stand_in

#: The Omni6DPose toolkit classes a ``detect_match.pkl`` holds.
CUTOOP_CLASSES = ("cutoop.eval_utils.DetectMatch", "cutoop.eval_utils.DetectOutput", "cutoop.eval_utils.GroundTruth",
                  "cutoop.rotation.SymLabel", "cutoop.data_types.CameraIntrinsicsBase")
MATCH_TOL_M = 0.005


def read_detect_match(path: str | Path):
    """The ``DetectMatch`` stand-in of a GenPose++ ``detect_match.pkl`` (fields as attributes)."""
    path = Path(path)
    obj = load_restricted(path, {name: stand_in(name) for name in CUTOOP_CLASSES})
    if getattr(obj, "pickled_class", None) != "cutoop.eval_utils.DetectMatch":
        raise InputError(f"expected a pickled cutoop.eval_utils.DetectMatch, found {type(obj).__name__}", path)
    for name in ("pred_affine", "pred_size", "gt_affine", "image_path"):
        if not hasattr(obj, name):
            raise InputError(f"DetectMatch without {name}", path)
    return obj


def import_genpose(path: str | Path, ds: BopDataset, frame_fix=None, match_tol_m: float = MATCH_TOL_M
                   ) -> tuple[list[Prediction], ImportReport]:
    """Predictions of a GenPose++ ``detect_match.pkl`` on ``ds``; rows that cannot be
    placed or are invalid are reported in the :class:`ImportReport`, the rest imported."""
    path = Path(path)
    F = np.eye(3) if frame_fix is None else check_frame_fix(frame_fix)
    dm = read_detect_match(path)
    try:
        pred_affine = np.asarray(dm.pred_affine, dtype=np.float64).reshape(-1, 4, 4)
        pred_size = np.asarray(dm.pred_size, dtype=np.float64).reshape(-1, 3)
        gt_affine = np.asarray(dm.gt_affine, dtype=np.float64).reshape(-1, 4, 4)
    except (TypeError, ValueError) as e:
        raise InputError(f"pred_affine / gt_affine (N, 4, 4) and pred_size (N, 3) expected ({e})", path) from None
    n = len(pred_affine)
    image_paths = dm.image_path if isinstance(dm.image_path, (list, tuple, np.ndarray)) else [dm.image_path] * n
    scores = getattr(dm, "detect_scores", None)
    scores = np.ones(n) if scores is None else np.asarray(scores, dtype=np.float64).reshape(-1)
    if not (len(pred_size) == len(gt_affine) == len(image_paths) == len(scores) == n):
        raise InputError("DetectMatch fields differ in length", path)
    report = ImportReport()
    preds: list[Prediction] = []
    for i in range(n):
        report.n_expected += 1
        where = f"row {i} ({image_paths[i]})"
        try:
            ids = image_ids_from_path(str(image_paths[i]))
            if ids is None:
                raise InputError(f"{where}: image_path does not end in <scene digits>/<im digits>_color.png", path)
            scene_id, im_id = ids
            g, d = nearest_gt(ds, scene_id, im_id, gt_affine[i][:3, 3])
            if g is None or d > match_tol_m:
                raise InputError(f"{where}: gt_affine matches no GT instance of scene {scene_id} image {im_id} "
                                 f"(nearest {d:.4g} m away): was this file made on this dataset?", path)
            R = snap_rotation(pred_affine[i][:3, :3], where, path) @ F
            size = check_size(np.abs(F).T @ pred_size[i], where, path)
            t = pred_affine[i][:3, 3]
            if not np.all(np.isfinite(t)):
                raise InputError(f"{where}: translation is not finite", path)
        except InputError as e:
            report.problems.append(str(e))
            continue
        preds.append(Prediction(scene_id, im_id, g.obj_id, R, t.copy(), size=size, score=float(scores[i]), inst=g.index))
    return preds, report
