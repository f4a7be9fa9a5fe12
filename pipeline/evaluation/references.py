"""Anchor views and the relative-rotation pair list: deterministic functions of a
dataset's GT files, shared by ``poseforge predict`` (what methods are given) and
``poseforge eval`` (what is left out of scoring, which pairs are scored).

Anchor rule (deterministic, per ``(scene_id, obj_id)``; a poseforge benchmark has one
scene per object): candidates are the images where the object appears exactly once and
is fully visible (sidecar ``occlusion_level == 0``; without a sidecar
``visib_fract >= 0.95``; if no image qualifies, the best-visible ones). The reference
direction is the camera direction, in the object frame, of the scene's first image of
the object (its first canonical view in a poseforge benchmark); the anchor is the
candidate whose camera direction is nearest to it (ties: lowest ``im_id``). In
reference-based and generated-model modes the anchor instance is never asked about and
is left out of scoring.

Pair rule (relative rotation): per ``(scene_id, obj_id)`` the pairs are
``(ref = anchor, query = q)`` for every other candidate image ``q`` whose camera
direction differs from the anchor's by more than 1° (the same view under another
occluder is not a pair), in ``im_id`` order. :func:`canonical_pairs` is a pure function
of the dataset's GT files, so every method and ``poseforge eval`` see the same pairs.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..bop.reader import BopDataset, GtInstance

REFERENCE_BASED = "reference-based"
GENERATED_MODEL = "generated-model"
ANCHOR_MODES = (REFERENCE_BASED, GENERATED_MODEL)  # query modes that give an anchor view
FULLY_VISIBLE_FRACT = 0.95
MIN_PAIR_ANGLE_DEG = 1.0


def camera_direction(g: GtInstance) -> np.ndarray:
    """Unit direction ``(3,)`` from the object origin to the camera, object frame: −Rᵀ t."""
    c = -np.asarray(g.R).T @ np.asarray(g.t, dtype=np.float64)
    return c / max(float(np.linalg.norm(c)), 1e-12)


def _fully_visible(g: GtInstance) -> bool:
    if g.extra.get("occlusion_level") is not None:
        return float(g.extra["occlusion_level"]) <= 1e-6
    return g.visib_fract >= FULLY_VISIBLE_FRACT


#: ``(im_id, gt)`` of one image where an object appears once.
_View = tuple[int, GtInstance]


def _candidates(ds: BopDataset) -> dict[tuple[int, int], list[_View]]:
    """``(scene_id, obj_id) → [(im_id, gt)]`` of images where the object appears once,
    in image order; the first entry of each list is the scene's first image of it."""
    out: dict[tuple[int, int], list[_View]] = {}
    for scene_id in ds.scene_ids():
        for im_id in ds.image_ids(scene_id):
            gts = ds.gt(scene_id, im_id)
            counts: dict[int, int] = {}
            for g in gts:
                counts[g.obj_id] = counts.get(g.obj_id, 0) + 1
            for g in gts:
                if counts[g.obj_id] == 1:
                    out.setdefault((scene_id, g.obj_id), []).append((im_id, g))
    return out


@dataclass(frozen=True)
class Anchor:
    scene_id: int
    obj_id: int
    im_id: int
    inst: int


def _anchor_and_candidates(entries: list[_View]) -> tuple[_View, list[_View]]:
    """The anchor view and the fully visible candidates (rule in the module docstring)."""
    ref_dir = camera_direction(entries[0][1])
    full = [(i, g) for i, g in entries if _fully_visible(g)]
    if not full:
        best = max(g.visib_fract for _, g in entries)
        full = [(i, g) for i, g in entries if g.visib_fract >= best - 1e-9]
    cos = [float(camera_direction(g) @ ref_dir) for _, g in full]
    k = int(np.argmax(np.round(cos, 9)))  # first maximum: lowest im_id among ties
    return full[k], full


def anchor_views(ds: BopDataset) -> dict[tuple[int, int], Anchor]:
    """The anchor of every ``(scene_id, obj_id)`` (rule in the module docstring)."""
    out = {}
    for (scene_id, obj_id), entries in _candidates(ds).items():
        (im_id, g), _ = _anchor_and_candidates(entries)
        out[(scene_id, obj_id)] = Anchor(scene_id, obj_id, im_id, g.index)
    return out


def anchor_targets(ds: BopDataset) -> set[tuple[int, int, int]]:
    """``(scene_id, im_id, inst)`` of every anchor instance (left out of scoring in the
    anchor modes)."""
    return {(a.scene_id, a.im_id, a.inst) for a in anchor_views(ds).values()}


def canonical_pairs(ds: BopDataset) -> list[tuple[int, int, int, int]]:
    """The relative-rotation pair list: ``(scene_id, obj_id, ref_im_id, query_im_id)``
    (rule in the module docstring), sorted."""
    out = []
    for (scene_id, obj_id), entries in sorted(_candidates(ds).items()):
        (a_im, a_g), full = _anchor_and_candidates(entries)
        a_dir = camera_direction(a_g)
        for im_id, g in full:
            angle = np.degrees(np.arccos(np.clip(float(camera_direction(g) @ a_dir), -1.0, 1.0)))
            if im_id != a_im and angle > MIN_PAIR_ANGLE_DEG:
                out.append((scene_id, obj_id, a_im, im_id))
    return out


#: The pair list a benchmark ships beside its GT (read by external pairwise methods).
PAIRS_FILE = "relative_rotation_pairs.json"


def write_pair_list(dataset_dir: str | Path) -> int:
    """Write :func:`canonical_pairs` of the BOP dataset at ``dataset_dir`` to
    ``dataset_dir/relative_rotation_pairs.json`` (atomic): ``{"rule", "pairs": [{scene_id,
    obj_id, ref_im_id, query_im_id}]}``; returns the number of pairs."""
    from ..core.io_utils import write_json

    pairs = canonical_pairs(BopDataset(dataset_dir))
    write_json(Path(dataset_dir) / PAIRS_FILE, {
        "rule": "per (scene, object): (anchor, q) for every other fully visible view more than "
                f"{MIN_PAIR_ANGLE_DEG:g} deg from the anchor (pipeline/evaluation/references.py)",
        "pairs": [{"scene_id": s, "obj_id": o, "ref_im_id": r, "query_im_id": q} for s, o, r, q in pairs]})
    return len(pairs)
