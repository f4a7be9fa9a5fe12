"""Category-level predictions and relative rotations as JSON (schemas defined here).

Predictions (pose, size, shape of each instance; the ObjaversePose protocol)::

    {"format": "poseforge.predictions/1",
     "method": "optional free text (tables name a method by the file stem)",
     "query_mode": "category-level",    # optional: the setting it ran in (pipeline.adapters.queries)
     "predictions": [
       {"scene_id": 1, "im_id": 0, "obj_id": 3,
        "inst": 0,                      # optional: index of the GT instance in scene_gt
        "R": [[..], [..], [..]],        # 3x3 (or 9 floats row-major), object → camera
        "t": [x, y, z],                 # metres, camera frame (OpenCV axes)
        "size": [sx, sy, sz],           # metres, full extents of the canonical box
        "score": 0.9,                   # optional, default 1
        "time": 0.05,                   # optional, seconds
        "shape_points": [[x, y, z], ...],   # optional, canonical frame, metres
        "shape_points_file": "a.npy"}       # optional alternative, relative to this file
     ]}

A bare list of prediction objects is accepted too. ``R`` must be a rotation
(‖RᵀR − I‖ ≤ 1e-3, det > 0; it is then snapped to the nearest rotation, so float32
outputs score exactly: :func:`pipeline.core.frames.snap_rotation`) and ``size`` positive and
finite: anything else is an :class:`~pipeline.core.errors.InputError` naming the file and the
prediction, never scored. Without ``inst``, predictions are
assigned to GT instances of the same ``obj_id`` greedily by score, each to the nearest
unassigned instance (translation distance).

Relative rotations (the relative-rotation protocol; RelPose++ / 3DAHV style)::

    {"format": "poseforge.relative-rotations/1",
     "pair_list": "canonical",     # optional: the pairs are pipeline.adapters.queries.canonical_pairs
                                   # (missing ones then fail); otherwise the pairs given are scored
     "pairs": [{"scene_id": 1, "obj_id": 3, "inst": 0 (optional),
                "ref_im_id": 0, "query_im_id": 5,
                "R": 3x3,          # R_query ≈ R @ R_ref (object rotation, camera frames)
                "time": 0.1}]}     # optional, seconds
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.errors import InputError
from ..core.frames import snap_rotation
from ..core.io_utils import read_json, write_json

PREDICTIONS_FORMAT = "poseforge.predictions/1"
PAIRS_FORMAT = "poseforge.relative-rotations/1"


@dataclass
class Prediction:
    scene_id: int
    im_id: int
    obj_id: int
    R: np.ndarray
    t: np.ndarray  # metres
    size: np.ndarray | None = None  # metres
    score: float = 1.0
    time: float = -1.0
    inst: int | None = None
    shape_points: np.ndarray | None = None  # (n, 3) canonical, metres


@dataclass
class RelativePair:
    scene_id: int
    obj_id: int
    ref_im_id: int
    query_im_id: int
    R: np.ndarray
    inst: int | None = None
    time: float = -1.0


def check_size(size: np.ndarray, where: str, path: Path | str | None) -> np.ndarray:
    """``size (3,)`` m unchanged if every extent is finite and > 0, else an :class:`InputError`."""
    size = np.asarray(size, dtype=np.float64)
    if not np.all(np.isfinite(size)) or np.any(size <= 0):
        raise InputError(f"{where}: size must be 3 finite extents > 0, got {size.tolist()}", path)
    return size


def _rotation(value: object, where: str, path: Path, ids: str = "") -> np.ndarray:
    try:
        R = np.asarray(value, dtype=np.float64).reshape(3, 3)
    except (ValueError, TypeError):
        raise InputError(f"{where}: R must be 3x3 or 9 numbers", path) from None
    return snap_rotation(R, f"{where}{ids}", path)


def _vec3(value: object, name: str, where: str, path: Path) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=np.float64).reshape(3)
    except (ValueError, TypeError):
        raise InputError(f"{where}: {name} must be 3 numbers", path) from None
    if not np.all(np.isfinite(v)):
        raise InputError(f"{where}: {name} has non-finite values", path)
    return v


def file_kind(path: str | Path) -> str:
    """``"bop_csv"``, ``"predictions"`` or ``"pairs"`` for a results file."""
    path = Path(path)
    if path.suffix.lower() == ".csv":
        return "bop_csv"
    data = read_json(path)
    if isinstance(data, dict) and "pairs" in data:
        return "pairs"
    return "predictions"


def prediction_from_dict(p: object, where: str, path: Path) -> Prediction:
    """One prediction object of the schema above; ``where`` / ``path`` name it in errors."""
    if not isinstance(p, dict):
        raise InputError(f"{where}: expected an object", path)
    try:
        scene_id, im_id, obj_id = int(p["scene_id"]), int(p["im_id"]), int(p["obj_id"])
    except KeyError as e:
        raise InputError(f"{where}: missing {e.args[0]!r}", path) from None
    except (ValueError, TypeError):
        raise InputError(f"{where}: scene_id, im_id, obj_id must be integers", path) from None
    if "R" not in p or "t" not in p:
        raise InputError(f"{where}: R and t are required", path)
    pts = None
    if p.get("shape_points") is not None:
        try:
            pts = np.asarray(p["shape_points"], dtype=np.float64)
        except (ValueError, TypeError):
            raise InputError(f"{where}: shape_points must be an (n, 3) list of numbers", path) from None
    elif p.get("shape_points_file"):
        f = path.parent / p["shape_points_file"]
        try:
            pts = np.load(f).astype(np.float64)
        except Exception as e:
            raise InputError(f"{where}: cannot read shape points ({e})", f) from None
    if pts is not None and (pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts))):
        raise InputError(f"{where}: shape points must be finite and (n, 3)", path)
    try:
        score, elapsed = float(p.get("score", 1.0)), float(p.get("time", -1.0))
        inst = int(p["inst"]) if p.get("inst") is not None else None
    except (ValueError, TypeError):
        raise InputError(f"{where}: score and time must be numbers, inst an integer", path) from None
    if not np.isfinite(score):
        raise InputError(f"{where}: score is not finite", path)
    ids = f" (scene {scene_id} image {im_id} obj_id {obj_id})"
    size = check_size(_vec3(p["size"], "size", where + ids, path), where + ids, path) if p.get("size") is not None else None
    return Prediction(
        scene_id, im_id, obj_id, _rotation(p["R"], where, path, ids), _vec3(p["t"], "t", where, path),
        size, score, elapsed, inst, pts,
    )


def read_predictions(path: str | Path) -> tuple[list[Prediction], str | None]:
    """Predictions of a JSON file and its ``method`` name (``None`` if not given)."""
    preds, meta = read_prediction_file(path)
    return preds, meta.get("method")


def read_prediction_file(path: str | Path) -> tuple[list[Prediction], dict]:
    """Predictions of a JSON file and its metadata: ``{"method": str | None,
    "query_mode": str | None}``."""
    path = Path(path)
    data = read_json(path)
    meta = {"method": None, "query_mode": None}
    if isinstance(data, dict):
        meta = {"method": data.get("method"), "query_mode": data.get("query_mode")}
        items = data.get("predictions")
        if not isinstance(items, list):
            raise InputError('expected {"predictions": [...]} or a list of predictions', path)
    elif isinstance(data, list):
        items = data
    else:
        raise InputError('expected {"predictions": [...]} or a list of predictions', path)
    out = [prediction_from_dict(p, f"prediction {i}", path) for i, p in enumerate(items)]
    return out, meta


def prediction_to_dict(p: Prediction) -> dict:
    """A prediction as an object of the schema above."""
    d = {"scene_id": p.scene_id, "im_id": p.im_id, "obj_id": p.obj_id, "R": np.asarray(p.R).tolist(),
         "t": np.asarray(p.t).tolist(), "score": p.score, "time": p.time}
    if p.size is not None:
        d["size"] = np.asarray(p.size).tolist()
    if p.inst is not None:
        d["inst"] = p.inst
    if p.shape_points is not None:
        d["shape_points"] = np.asarray(p.shape_points).tolist()
    return d


def write_predictions(path: str | Path, predictions: list[Prediction], method: str | None = None,
                      query_mode: str | None = None) -> None:
    """Write predictions in the schema above (atomically)."""
    items = [prediction_to_dict(p) for p in predictions]
    data = {"format": PREDICTIONS_FORMAT, "predictions": items}
    if method:
        data["method"] = method
    if query_mode:
        data["query_mode"] = query_mode
    write_json(path, data, indent=None)


def read_pairs(path: str | Path) -> tuple[list[RelativePair], str | None]:
    """Relative-rotation pairs of a JSON file and its ``method`` name."""
    pairs, meta = read_pairs_file(path)
    return pairs, meta["method"]


def read_pairs_file(path: str | Path) -> tuple[list[RelativePair], dict]:
    """Pairs of a JSON file and its metadata ``{"method", "pair_list"}`` (``None`` when absent)."""
    path = Path(path)
    data = read_json(path)
    if not isinstance(data, dict) or not isinstance(data.get("pairs"), list):
        raise InputError('expected {"pairs": [...]}', path)
    out = []
    for i, p in enumerate(data["pairs"]):
        where = f"pair {i}"
        try:
            out.append(RelativePair(
                int(p["scene_id"]), int(p["obj_id"]), int(p["ref_im_id"]), int(p["query_im_id"]),
                _rotation(p["R"], where, path), int(p["inst"]) if p.get("inst") is not None else None,
                float(p.get("time", -1.0)),
            ))
        except KeyError as e:
            raise InputError(f"{where}: missing {e.args[0]!r}", path) from None
        except (ValueError, TypeError):
            raise InputError(f"{where}: ids must be integers, time a number", path) from None
    return out, {"method": data.get("method"), "pair_list": data.get("pair_list")}


def write_pairs(path: str | Path, pairs: list[RelativePair], method: str | None = None,
                pair_list: str | None = None) -> None:
    """Write pairs in the schema above (atomically); ``pair_list="canonical"`` says they
    answer the dataset's canonical pair list."""
    items = []
    for p in pairs:
        d = {"scene_id": p.scene_id, "obj_id": p.obj_id, "ref_im_id": p.ref_im_id, "query_im_id": p.query_im_id,
             "R": np.asarray(p.R).tolist()}
        if p.inst is not None:
            d["inst"] = p.inst
        if p.time >= 0:
            d["time"] = p.time
        items.append(d)
    data = {"format": PAIRS_FORMAT, "pairs": items}
    if method:
        data["method"] = method
    if pair_list:
        data["pair_list"] = pair_list
    write_json(path, data, indent=None)
