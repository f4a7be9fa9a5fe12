"""Raw frame → BOP ground truth per target instance (BOP's definitions).

* ``R, t``: pose in the OpenCV camera frame (``x_cam = R x_obj + t``, metres here,
  millimetres only in the BOP files: :func:`pipeline.bop.writer.bop_gt_entries`).
* ``mask``: amodal silhouette inside the image (the executor's ``amodal`` pass);
  ``mask_visib``: pixels where the instance is the first surface (``instance`` pass).
* ``px_count_all``: pixels of the *full* silhouette, not cut by the image border —
  where the amodal mask touches the border the model is ray cast on a padded canvas
  (:func:`pipeline.geometry.silhouette.full_silhouette`); ``px_count_valid``: silhouette pixels inside
  the image with a valid (> 0) *sensor* depth; ``px_count_visib``: visible pixels;
  ``visib_fract = px_count_visib / px_count_all`` (0 when the silhouette is empty).
* ``bbox_obj``: ``[x, y, w, h]`` of the full silhouette (may leave the image);
  ``bbox_visib``: of the visible mask; ``[-1, -1, -1, -1]`` when empty.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.frames import object_pose_in_camera
from ..geometry.raycast import RaycastScene
from ..geometry.silhouette import bbox_of_mask, full_silhouette
from ..geometry.spec_geometry import object_mesh
from ..scene.raw_frame import RawFrame
from ..scene.scene_spec import SceneSpec


@dataclass
class InstanceGT:
    """Ground truth of one target instance in one frame (see the module docstring)."""

    instance_id: int
    obj_id: int
    catalog_id: str | None
    R: np.ndarray
    t: np.ndarray
    mask: np.ndarray
    mask_visib: np.ndarray
    px_count_all: int
    px_count_valid: int
    px_count_visib: int
    visib_fract: float
    bbox_obj: list[int]
    bbox_visib: list[int]


def _touches_border(mask: np.ndarray) -> bool:
    return bool(mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())


def frame_ground_truth(frame: RawFrame, spec: SceneSpec, sensor_depth: np.ndarray | None = None) -> list[InstanceGT]:
    """Ground truth of every target of ``spec`` in ``frame``, in ``spec.objects`` order.

    ``sensor_depth``: ``(h, w)`` metres, 0 = invalid, for ``px_count_valid`` (default:
    the ground-truth depth). A target without an amodal pass, or whose amodal mask
    touches the image border, is ray cast for its full silhouette.
    """
    cam = spec.camera
    K, T_world_cam, w, h = np.asarray(cam.K), np.asarray(cam.T_world_cam), cam.width, cam.height
    valid = (frame.depth if sensor_depth is None else sensor_depth) > 0
    out = []
    for obj in spec.targets:
        R, t = object_pose_in_camera(T_world_cam, np.asarray(obj.T_world_object))
        mask_visib = frame.instance == obj.instance_id
        mask = frame.amodal.get(obj.instance_id)
        if mask is None or _touches_border(mask):
            mesh = object_mesh(obj)
            sil = full_silhouette(RaycastScene([mesh]), mesh.vertices, K, R, t, w, h)
            mask = sil.mask if mask is None else mask
            count_all = max(int(sil.count_all), int(mask.sum()))
            bbox_obj = sil.bbox
        else:
            count_all = int(mask.sum())
            bbox_obj = bbox_of_mask(mask)
        visib = int(mask_visib.sum())
        out.append(InstanceGT(
            instance_id=obj.instance_id, obj_id=int(obj.obj_id if obj.obj_id is not None else obj.instance_id),
            catalog_id=obj.catalog_id, R=R, t=t, mask=mask, mask_visib=mask_visib,
            px_count_all=count_all, px_count_valid=int((mask & valid).sum()), px_count_visib=visib,
            visib_fract=float(visib / count_all) if count_all else 0.0,
            bbox_obj=bbox_obj, bbox_visib=bbox_of_mask(mask_visib)))
    return out
