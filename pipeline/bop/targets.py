"""``test_targets_bop19.json``: the instances a BOP19 evaluation scores.

An instance is a target when its ``visib_fract`` (``scene_gt_info.json``) is at least
``visib_min`` (0.1 in BOP19); targets are grouped per (scene, image, object) with the
number of such instances, ``inst_count``. Entries are the file's JSON objects
(:func:`.schema.target_entry`), the same that :meth:`.reader.BopDataset.targets` reads.
"""
from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from ..core.errors import InputError
from ..core.io_utils import write_json
from . import schema
from .reader import BopDataset
from .schema import TARGETS_FILE

VISIB_MIN = 0.1


def targets_for_scene(scene_id: int, scene_gt: Mapping[Any, Any], scene_gt_info: Mapping[Any, Any],
                      visib_min: float = VISIB_MIN) -> list[dict[str, Any]]:
    """Targets ``[{scene_id, im_id, obj_id, inst_count}]`` of one scene from its
    ``scene_gt`` and ``scene_gt_info`` (dicts keyed by image id, str or int)."""
    info_by_im = {int(k): v for k, v in scene_gt_info.items()}
    out = []
    for im_key in sorted(scene_gt, key=int):
        im_id = int(im_key)
        gts = scene_gt[im_key]
        infos = info_by_im.get(im_id)
        if infos is None or len(infos) != len(gts):
            raise InputError(f"scene {scene_id} image {im_id}: scene_gt_info does not match scene_gt")
        counts = Counter(int(g[schema.OBJ_ID]) for g, inf in zip(gts, infos)
                         if schema.visib_fract(inf, 0.0) >= visib_min)
        for obj_id in sorted(counts):
            out.append(schema.target_entry(scene_id, im_id, obj_id, counts[obj_id]))
    return out


def make_targets(dataset: BopDataset, scene_ids: Iterable[int] | None = None,
                 visib_min: float = VISIB_MIN) -> list[dict[str, Any]]:
    """Targets of a :class:`~pipeline.bop.reader.BopDataset` (all scenes by default)."""
    out = []
    for scene_id in dataset.scene_ids() if scene_ids is None else scene_ids:
        gt = dataset.scene_json(scene_id, schema.SCENE_GT_FILE)
        info = dataset.scene_json(scene_id, schema.SCENE_GT_INFO_FILE)
        try:
            out.extend(targets_for_scene(scene_id, gt, info, visib_min))
        except InputError as e:
            raise InputError(e.problem, dataset.scene_dir(scene_id) / schema.SCENE_GT_INFO_FILE) from None
    return out


def write_targets(dataset: BopDataset, path: str | Path | None = None, visib_min: float = VISIB_MIN) -> Path:
    """Write ``test_targets_bop19.json`` (default: in the dataset root) atomically."""
    path = Path(path) if path is not None else dataset.root / TARGETS_FILE
    write_json(path, make_targets(dataset, visib_min=visib_min), indent=None)
    return path
