"""What a method sees of one image, and the loop that runs a method over a dataset."""
from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..bop.reader import BopDataset
from ..errors import InputError
from ..evaluation.predictions import (
    Prediction,
    prediction_from_dict,
    prediction_to_dict,
    write_predictions,
)


@dataclass
class ImageQuery:
    """One image of a dataset as a method receives it.

    ``K``: ``(3, 3)``; ``rgb_path`` / ``depth_path``: files (depth PNG × ``depth_scale``
    = mm, BOP convention); ``instances``: one dict per GT instance with ``obj_id``,
    ``inst`` (index in scene_gt), ``mask_visib_path`` (or ``None``), ``category`` and
    ``bbox_visib`` when the dataset has them — the detection a category-level method is
    given, never the pose. ``gt`` holds the ground truth for the oracle adapter only.
    """

    scene_id: int
    im_id: int
    K: np.ndarray
    width: int
    height: int
    rgb_path: str | None
    depth_path: str | None
    depth_scale: float
    instances: list[dict] = field(default_factory=list)
    gt: list = field(default_factory=list, repr=False)

    def to_request(self) -> dict:
        """The JSON-serializable request (no ground truth)."""
        return {
            "scene_id": self.scene_id, "im_id": self.im_id, "K": self.K.tolist(),
            "width": self.width, "height": self.height, "rgb_path": self.rgb_path,
            "depth_path": self.depth_path, "depth_scale": self.depth_scale,
            "instances": self.instances,
        }


def _first_existing(folder: Path, stem: str, exts=(".png", ".jpg", ".tif")) -> str | None:
    for ext in exts:
        p = folder / f"{stem}{ext}"
        if p.is_file():
            return str(p)
    return None


def iter_queries(ds: BopDataset, scene_ids: list[int] | None = None) -> Iterator[ImageQuery]:
    """Every image of the dataset split as an :class:`ImageQuery`, in scene/image order."""
    for scene_id in scene_ids or ds.scene_ids():
        scene_dir = ds.scene_dir(scene_id)
        for im_id in ds.image_ids(scene_id):
            gts = ds.gt(scene_id, im_id)
            w, h = ds.image_size(scene_id, im_id)
            stem = f"{im_id:06d}"
            instances = []
            for g in gts:
                inst = {"obj_id": g.obj_id, "inst": g.index,
                        "mask_visib_path": _first_existing(scene_dir / "mask_visib", f"{stem}_{g.index:06d}")}
                if "bbox_visib" in g.info:
                    inst["bbox_visib"] = [int(v) for v in g.info["bbox_visib"]]
                if g.extra.get("category") is not None:
                    inst["category"] = g.extra["category"]
                instances.append(inst)
            yield ImageQuery(
                scene_id=scene_id, im_id=im_id, K=ds.camera_K(scene_id, im_id), width=w, height=h,
                rgb_path=_first_existing(scene_dir / "rgb", stem), depth_path=_first_existing(scene_dir / ds.depth_dir, stem),
                depth_scale=ds.depth_scale(scene_id, im_id), instances=instances, gt=gts,
            )


def _read_progress(path: Path) -> dict:
    """``(scene_id, im_id) → list of predictions`` of images finished by an earlier,
    interrupted run (a torn last line — the run died while writing it — is ignored)."""
    done: dict = {}
    if not path.is_file():
        return done
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            rec = json.loads(line)
            done[(int(rec["scene_id"]), int(rec["im_id"]))] = [
                prediction_from_dict(d, "resumed prediction", path) for d in rec["predictions"]]
        except (ValueError, KeyError, TypeError, InputError):
            continue
    return done


def run_method(
    ds: BopDataset,
    method,
    out_path: str | Path,
    method_name: str | None = None,
    progress: Callable[[int], None] | None = None,
) -> list[Prediction]:
    """Run ``method.predict(query) -> list[Prediction]`` on every image and write the
    predictions JSON (:mod:`pipeline.evaluation.predictions`). The time a method takes
    per image is recorded in each prediction's ``time`` unless the method set it.

    Resumable: each finished image is appended to ``<out>.progress.jsonl`` at once; a
    re-run after an interruption skips those images, and the progress file is removed
    once the predictions file is written."""
    out_path = Path(out_path)
    progress_path = out_path.with_name(out_path.name + ".progress.jsonl")
    done = _read_progress(progress_path)
    predictions: list[Prediction] = []
    progress_path.parent.mkdir(parents=True, exist_ok=True)
    with method, open(progress_path, "a", encoding="utf-8") as log:
        for i, query in enumerate(iter_queries(ds)):
            key = (query.scene_id, query.im_id)
            if key in done:
                predictions.extend(done[key])
                continue
            t0 = time.perf_counter()
            preds = method.predict(query)
            elapsed = time.perf_counter() - t0
            for p in preds:
                if p.time < 0:
                    p.time = elapsed
            predictions.extend(preds)
            log.write(json.dumps({"scene_id": key[0], "im_id": key[1],
                                  "predictions": [prediction_to_dict(p) for p in preds]}) + "\n")
            log.flush()
            if progress:
                progress(i + 1)
    write_predictions(out_path, predictions, method=method_name or getattr(method, "name", None))
    progress_path.unlink()
    return predictions
