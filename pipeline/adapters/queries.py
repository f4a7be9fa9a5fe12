"""Query modes: what each evaluation setting gives a method, and nothing more.

==================  ======================================================================
mode                each target instance of a query carries (besides ``obj_id``, ``inst``,
                    ``mask_visib_path``, ``bbox_visib``; the image gives RGB, depth, K)
==================  ======================================================================
model-based         ``model_path``: the object's model PLY (canonical frame, **mm**), and
                    ``model_glb_path`` where the dataset has ``models/obj_*.glb``
                    (FoundationPose, SAM-6D, GigaPose, MegaPose)
reference-based     ``anchor``: one view of the same object — RGB, depth, K, mask and its
                    pose ``R``, ``t`` (m) — chosen by :func:`anchor_views`; no model, no
                    category (OnePoseViaGen, Any6D; a novel object seen once)
generated-model     ``anchor`` as above plus ``generated_model_path``: a mesh an external
                    image-to-3D command made from the anchor, normalized into the unit
                    sphere (unitless, unknown metric scale, its own axes)
category-level      ``category`` (NOCS, IST-Net, HS-Pose, GenPose++); no model
relative-rotation   not an image query: a :class:`PairQuery` of two views of one object
                    (no poses); the method answers ``R_rel`` with ``R_query ≈ R_rel R_ref``
==================  ======================================================================

The anchor and pair rules are those of :mod:`pipeline.evaluation.references`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..bop.reader import BopDataset
from ..bop.schema import BBOX_VISIB
from ..core.errors import InputError
from ..core.frames import M_TO_MM
from ..evaluation.references import (
    ANCHOR_MODES,
    GENERATED_MODEL,
    REFERENCE_BASED,
    anchor_views,
    canonical_pairs,
)

MODEL_BASED = "model-based"
CATEGORY_LEVEL = "category-level"
RELATIVE_ROTATION = "relative-rotation"
QUERY_MODES = (MODEL_BASED, REFERENCE_BASED, GENERATED_MODEL, CATEGORY_LEVEL, RELATIVE_ROTATION)


def first_existing(folder: Path, stem: str, exts=(".png", ".jpg", ".tif")) -> str | None:
    """Path of ``folder/stem.<ext>`` for the first extension that exists, else ``None``."""
    for ext in exts:
        p = folder / f"{stem}{ext}"
        if p.is_file():
            return str(p)
    return None


@dataclass
class View:
    """One image of one object instance as a method receives it: ``K (3, 3)``;
    ``rgb_path`` / ``depth_path`` (depth PNG × ``depth_scale`` = mm, BOP); the visible
    mask and ``bbox_visib`` ``(x, y, w, h)`` px; ``R (3, 3)`` / ``t (3,)`` m only for
    an anchor (a view whose pose the setting gives)."""

    scene_id: int
    im_id: int
    inst: int
    obj_id: int
    K: np.ndarray
    width: int
    height: int
    rgb_path: str | None
    depth_path: str | None
    depth_scale: float
    mask_visib_path: str | None
    bbox_visib: list | None = None
    R: np.ndarray | None = None
    t: np.ndarray | None = None

    def to_request(self) -> dict:
        d = {"scene_id": self.scene_id, "im_id": self.im_id, "inst": self.inst, "obj_id": self.obj_id,
             "K": np.asarray(self.K).tolist(), "width": self.width, "height": self.height, "rgb_path": self.rgb_path,
             "depth_path": self.depth_path, "depth_scale": self.depth_scale, "mask_visib_path": self.mask_visib_path}
        if self.bbox_visib is not None:
            d["bbox_visib"] = list(self.bbox_visib)
        if self.R is not None:
            d["R"], d["t"] = np.asarray(self.R).tolist(), np.asarray(self.t).tolist()
        return d


@dataclass
class ImageQuery:
    """One image of a dataset as a method receives it in ``mode``.

    ``K``: ``(3, 3)``; ``rgb_path`` / ``depth_path``: files (depth PNG × ``depth_scale``
    = mm, BOP convention); ``instances``: one dict per asked GT instance with the keys
    the mode gives (module table) — the detection, never the pose. ``gt`` holds the
    ground truth for the oracle adapter only; it is never serialized."""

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
    mode: str = CATEGORY_LEVEL

    def to_request(self) -> dict:
        """The JSON-serializable request (no ground truth)."""
        return {
            "mode": self.mode, "scene_id": self.scene_id, "im_id": self.im_id, "K": self.K.tolist(),
            "width": self.width, "height": self.height, "rgb_path": self.rgb_path,
            "depth_path": self.depth_path, "depth_scale": self.depth_scale, "instances": self.instances,
        }


@dataclass
class PairQuery:
    """Two views of one object (no poses): the method answers ``R_rel (3, 3)`` with
    ``R_query ≈ R_rel R_ref`` (object rotations in the two camera frames)."""

    scene_id: int
    obj_id: int
    ref: View
    query: View
    mode: str = RELATIVE_ROTATION

    @property
    def key(self) -> tuple:
        return (self.scene_id, self.obj_id, self.ref.im_id, self.query.im_id)

    def to_request(self) -> dict:
        return {"mode": self.mode, "scene_id": self.scene_id, "obj_id": self.obj_id,
                "ref": self.ref.to_request(), "query": self.query.to_request()}


def _view(ds: BopDataset, scene_id: int, im_id: int, g, with_pose: bool = False) -> View:
    scene_dir = ds.scene_dir(scene_id)
    stem = f"{im_id:06d}"
    w, h = ds.image_size(scene_id, im_id)
    return View(
        scene_id, im_id, g.index, g.obj_id, ds.camera_K(scene_id, im_id), w, h,
        first_existing(scene_dir / "rgb", stem), first_existing(scene_dir / ds.depth_dir, stem),
        ds.depth_scale(scene_id, im_id), first_existing(scene_dir / "mask_visib", f"{stem}_{g.index:06d}"),
        [int(v) for v in g.info[BBOX_VISIB]] if BBOX_VISIB in g.info else None,
        g.R if with_pose else None, g.t / M_TO_MM if with_pose else None,
    )


def anchor_request(ds: BopDataset, anchor) -> dict:
    """The anchor view of an :class:`~pipeline.evaluation.references.Anchor` as a request
    dict (with its pose ``R``, ``t`` m)."""
    g = ds.gt(anchor.scene_id, anchor.im_id)[anchor.inst]
    return _view(ds, anchor.scene_id, anchor.im_id, g, with_pose=True).to_request()


def iter_pair_queries(ds: BopDataset) -> list[PairQuery]:
    """The :func:`canonical_pairs` as :class:`PairQuery` objects (no poses)."""
    out = []
    for scene_id, obj_id, ref_im, q_im in canonical_pairs(ds):
        g_r = next(g for g in ds.gt(scene_id, ref_im) if g.obj_id == obj_id)
        g_q = next(g for g in ds.gt(scene_id, q_im) if g.obj_id == obj_id)
        out.append(PairQuery(scene_id, obj_id, _view(ds, scene_id, ref_im, g_r), _view(ds, scene_id, q_im, g_q)))
    return out


def iter_queries(ds: BopDataset, scene_ids: list[int] | None = None, mode: str = CATEGORY_LEVEL,
                 generated_models: dict | None = None):
    """Every image of the dataset split as an :class:`ImageQuery` in ``mode``, in
    scene/image order. ``generated_models``: ``(scene_id, obj_id) → mesh path`` for the
    generated-model mode (objects without one are not asked about). Images left without
    an asked instance are skipped in the anchor modes."""
    if mode not in QUERY_MODES or mode == RELATIVE_ROTATION:
        raise InputError(f"query mode {mode!r} has no image queries (known: {', '.join(QUERY_MODES[:-1])})")
    anchors = anchor_views(ds) if mode in ANCHOR_MODES else {}
    anchor_set = {(a.scene_id, a.im_id, a.inst) for a in anchors.values()}
    anchor_requests: dict[tuple, dict] = {}
    for scene_id in scene_ids or ds.scene_ids():
        for im_id in ds.image_ids(scene_id):
            gts = ds.gt(scene_id, im_id)
            instances = []
            for g in gts:
                if (scene_id, im_id, g.index) in anchor_set:
                    continue
                v = _view(ds, scene_id, im_id, g)
                inst: dict[str, Any] = {"obj_id": g.obj_id, "inst": g.index, "mask_visib_path": v.mask_visib_path}
                if v.bbox_visib is not None:
                    inst["bbox_visib"] = v.bbox_visib
                if mode == CATEGORY_LEVEL and g.extra.get("category") is not None:
                    inst["category"] = g.extra["category"]
                elif mode == MODEL_BASED:
                    inst["model_path"] = str(ds.model_path(g.obj_id))
                    glb = ds.model_path(g.obj_id).with_suffix(".glb")
                    if glb.is_file():
                        inst["model_glb_path"] = str(glb)
                elif mode in ANCHOR_MODES:
                    a = anchors.get((scene_id, g.obj_id))
                    if a is None:  # the object appears only several times per image: no anchor
                        continue
                    key = (a.scene_id, a.obj_id)
                    if mode == GENERATED_MODEL:
                        # the generator failed on it: not asked
                        if generated_models is None or key not in generated_models:
                            continue
                        inst["generated_model_path"] = str(generated_models[key])
                    if key not in anchor_requests:
                        anchor_requests[key] = anchor_request(ds, a)
                    inst["anchor"] = anchor_requests[key]
                instances.append(inst)
            if mode in ANCHOR_MODES and not instances:
                continue
            w, h = ds.image_size(scene_id, im_id)
            yield ImageQuery(
                scene_id=scene_id, im_id=im_id, K=ds.camera_K(scene_id, im_id), width=w, height=h,
                rgb_path=first_existing(ds.scene_dir(scene_id) / "rgb", f"{im_id:06d}"),
                depth_path=first_existing(ds.scene_dir(scene_id) / ds.depth_dir, f"{im_id:06d}"),
                depth_scale=ds.depth_scale(scene_id, im_id), instances=instances, gt=gts, mode=mode,
            )
