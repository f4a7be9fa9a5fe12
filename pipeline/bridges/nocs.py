"""NOCS-style category-level result files (NOCS, IST-Net, HS-Pose, SPD, DualPoseNet ...).

Format checked against **hughw19/NOCS_CVPR2019 at commit dd58dbf6** (2022-12-02), files
``detect_eval.py`` (one pickle per image, ``<log dir>/results_<last three parts of the
image path joined by '_'>.pkl``, a dict with ``image_id``, ``image_path`` (the dataset's
path without suffix, e.g. ``.../real_test/scene_1/0000``), ``gt_class_ids``,
``gt_bboxes``, ``gt_RTs`` (may be ``None``), ``gt_scales``, ``gt_handle_visibility``,
``pred_class_ids``, ``pred_bboxes``, ``pred_scores``, ``pred_RTs``, ``pred_scales``) and
``utils.py`` (``compute_RT_degree_cm_symmetry``: the
rotation is ``RT[:3, :3] / cbrt(det(RT[:3, :3]))``, the translation ``RT[:3, 3]`` in
metres (errors × 100 = cm); ``compute_3d_iou_new``: the box is
``transform_coordinates_3d(get_3d_bbox(scales), RT)``, i.e. the scale of ``RT`` times
``scales`` gives the metric box extents). IST-Net and HS-Pose write the same dict keys
(lists of such dicts are accepted too).

Recovery, per predicted instance (``RT (4, 4)``, ``scales (3,)``)::

    s    = cbrt(det(RT[:3, :3]))       # NOCS folds the object's scale into RT (sRT)
    R    = RT[:3, :3] / s              # rotation, object → camera
    t    = RT[:3, 3]                   # metres, camera frame
    size = s * scales                  # metres: pred_scales are normalized box extents

The pickles are read with :func:`pipeline.bridges.safe_pickle.load_restricted` (numpy
arrays and builtins only; anything else is refused, never executed).

Which image: ``scene_id`` / ``im_id`` keys when present, else the last two components of
``image_path`` (``.../<digits of the scene folder>/<im digits>[_suffix]``, e.g.
``.../000001/000005`` or ``data/real_test/scene_1/0005``). Which object: predictions
carry a class id, not an instance; each is given the ``obj_id`` (and ``inst``) of the
image's GT instance nearest its translation, among instances of the same category when
``class_names`` (``pred_class_ids`` index → category name) is given; the evaluation then
assigns predictions to instances of that ``obj_id`` as for any predictions file. The ``gt_*`` keys are
not used: the dataset is the ground truth.

``frame_fix`` (signed axis permutation ``F (3, 3)``, ``x_method = F x_canonical``) maps a
method whose object axes differ from poseforge's canonical axes (y up, +x forward):
``R = R_method F`` and ``size = |F|ᵀ size_method``.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..bop.reader import BopDataset
from ..core.errors import InputError
from ..core.frames import snap_rotation
from ..evaluation.predictions import Prediction, check_size
from .common import ImportReport, nearest_gt
from .safe_pickle import load_restricted

_PATH_IDS = re.compile(r"(\d+)[^/\\\d]*[/\\][^/\\\d]*(\d+)[^/\\]*$")


def image_ids_from_path(image_path: str) -> tuple[int, int] | None:
    """``(scene_id, im_id)`` from ``.../<scene digits>/<im digits>[suffix]``, else ``None``."""
    m = _PATH_IDS.search(str(image_path).rstrip("/\\"))
    return (int(m.group(1)), int(m.group(2))) if m else None


def check_frame_fix(F) -> np.ndarray:
    """``F (3, 3)`` if it is a signed axis permutation with det +1, else :class:`InputError`."""
    F = np.asarray(F, dtype=np.float64).reshape(3, 3)
    if not (np.allclose(np.abs(F).sum(0), 1) and np.allclose(np.abs(F).sum(1), 1) and np.allclose(np.abs(F), np.abs(F).round())
            and np.isclose(np.linalg.det(F), 1.0)):
        raise InputError(f"frame fix must be a signed axis permutation with det +1, got {F.tolist()}")
    return F


def split_srt(RT: np.ndarray, scales: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """NOCS ``sRT (4, 4)`` and normalized ``scales (3,)`` → ``R (3, 3)``, ``t (3,)`` m,
    ``size (3,)`` m and the scale ``s`` (see the module docstring)."""
    RT = np.asarray(RT, dtype=np.float64).reshape(4, 4)
    det = float(np.linalg.det(RT[:3, :3]))
    s = float(np.cbrt(det))
    if not np.isfinite(s) or s <= 0:
        return RT[:3, :3], RT[:3, 3], np.full(3, np.nan), s
    return RT[:3, :3] / s, RT[:3, 3].copy(), s * np.asarray(scales, dtype=np.float64).reshape(3), s


def _records(obj, path: Path) -> list[dict]:
    if isinstance(obj, dict):
        return [obj]
    if isinstance(obj, (list, tuple)) and all(isinstance(o, dict) for o in obj):
        return list(obj)
    raise InputError("expected a NOCS result dict (pred_RTs, pred_scales, pred_class_ids ...) or a list of them", path)


def _image_of(rec: dict, where: str, path: Path) -> tuple[int, int]:
    if "scene_id" in rec and "im_id" in rec:
        try:
            return int(rec["scene_id"]), int(rec["im_id"])
        except (TypeError, ValueError):
            raise InputError(f"{where}: scene_id and im_id must be integers", path) from None
    ids = image_ids_from_path(rec.get("image_path", ""))
    if ids is None:
        raise InputError(f"{where}: no scene_id/im_id and image_path {rec.get('image_path')!r} does not end in "
                         "<scene digits>/<image digits>", path)
    return ids


def import_nocs(paths: list[str | Path], ds: BopDataset, class_names: list[str] | None = None,
                frame_fix=None) -> tuple[list[Prediction], ImportReport]:
    """Predictions (R, t, size in poseforge's convention) of NOCS-style result pickles.

    ``paths``: pickle files or folders (their ``*.pkl`` files, sorted). A file that cannot
    be read or holds an invalid prediction is reported in the :class:`ImportReport`
    (naming it) and the others are still imported.
    """
    F = np.eye(3) if frame_fix is None else check_frame_fix(frame_fix)
    files: list[Path] = []
    for p in map(Path, paths):
        files.extend(sorted(p.glob("*.pkl")) if p.is_dir() else [p])
    report = ImportReport()
    preds: list[Prediction] = []
    for path in files:
        try:
            preds.extend(_import_file(path, ds, class_names, F, report))
        except InputError as e:
            report.problems.append(str(e))
    return preds, report


def _import_file(path: Path, ds: BopDataset, class_names, F, report: ImportReport) -> list[Prediction]:
    out = []
    for r_idx, rec in enumerate(_records(load_restricted(path), path)):
        where = f"result {r_idx}"
        scene_id, im_id = _image_of(rec, where, path)
        try:
            RTs = np.asarray(rec["pred_RTs"], dtype=np.float64).reshape(-1, 4, 4)
            scales = np.asarray(rec["pred_scales"], dtype=np.float64).reshape(-1, 3)
            class_ids = np.asarray(rec["pred_class_ids"]).reshape(-1).astype(int)
        except KeyError as e:
            raise InputError(f"{where}: missing {e.args[0]!r}", path) from None
        except (TypeError, ValueError) as e:
            raise InputError(f"{where}: pred_RTs (n, 4, 4), pred_scales (n, 3), pred_class_ids (n,) expected ({e})", path) from None
        scores = np.asarray(rec.get("pred_scores", np.ones(len(RTs))), dtype=np.float64).reshape(-1)
        if not (len(RTs) == len(scales) == len(class_ids) == len(scores)):
            raise InputError(f"{where}: pred_RTs, pred_scales, pred_class_ids, pred_scores differ in length", path)
        for i in range(len(RTs)):
            w = f"{where} prediction {i} (scene {scene_id} image {im_id})"
            report.n_expected += 1
            try:
                R, t, size, _s = split_srt(RTs[i], scales[i])
                R = snap_rotation(R, w, path) @ F
                size = check_size(np.abs(F).T @ size, w, path)
                if not np.all(np.isfinite(t)):
                    raise InputError(f"{w}: translation is not finite", path)
                obj_ids = None
                if class_names is not None:
                    if not 0 <= class_ids[i] < len(class_names):
                        raise InputError(f"{w}: class id {class_ids[i]} has no name in the class list", path)
                    obj_ids = {g.obj_id for g in ds.gt(scene_id, im_id) if g.extra.get("category") == class_names[class_ids[i]]}
                g, _d = nearest_gt(ds, scene_id, im_id, t, obj_ids)
                if g is None:
                    raise InputError(f"{w}: the image has no GT instance" + (f" of category {class_names[class_ids[i]]!r}"
                                                                              if class_names is not None else ""), path)
            except InputError as e:
                report.problems.append(str(e))
                continue
            out.append(Prediction(scene_id, im_id, g.obj_id, R, t, size=size, score=float(scores[i])))
    return out
