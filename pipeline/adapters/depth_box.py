"""``depth-box``: the category-agnostic IoU floor, from depth and the target's mask only.

1. Support plane: RANSAC on the depth pixels of a ring around the target's mask
   (other instances' masks excluded), refined by least squares; its normal, facing the
   camera, is "up" (canonical +y).
2. Object points: the masked depth back-projected, flying pixels and speckle removed
   (statistical outlier filter), points within the plane's noise band dropped.
3. Upright box: the footprint (points projected onto the plane) → minimum-area
   rectangle (``cv2.minAreaRect``): its longer side is canonical +x (forward), the
   other +z; the height runs from the plane to the 98th percentile of the points'
   height above it. ``R`` = those axes in the camera frame, ``t`` = the box centre,
   ``size`` = (length, height, width) m, the full extents of the canonical box.

Without a usable support plane (fewer than 30 ring points on one plane, or the object
below it) the box is the points' minimum-volume oriented box (trimesh), its axis
nearest the image's up direction taken as +y; ``score`` is then 0.5 instead of 1.

Needs: depth, K, a visible mask (or ``bbox_visib``). Rotation about up is ambiguous by
the rectangle's symmetry (0/90/180°): the baseline is meant for IoU, not Acc@15°.
"""
from __future__ import annotations

import numpy as np

from ..evaluation.predictions import Prediction
from .geometry import (
    backproject,
    read_depth_m,
    read_mask,
    remove_outliers,
    subsample,
    support_plane,
)


def box_from_points_on_plane(points: np.ndarray, normal: np.ndarray, offset: float,
                             band: float, top_percentile: float = 98.0):
    """Upright box of ``points (n, 3)`` standing on the plane ``normal · x + offset = 0``.

    Returns ``(R (3, 3), t (3,), size (3,))`` (canonical axes in the camera frame, box
    centre, full extents, m) or ``None`` when fewer than 10 points lie above ``band``."""
    import cv2

    height = points @ normal + offset
    above = points[height > band]
    if len(above) < 10:
        return None
    h_above = above @ normal + offset
    top = float(np.percentile(h_above, top_percentile))
    # plane basis: e1 ⟂ normal (from the camera x axis where possible), e2 = normal × e1
    ref = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    e1 = ref - normal * (ref @ normal)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    origin = -offset * normal
    uv = np.stack([(above - origin) @ e1, (above - origin) @ e2], axis=1)
    (cx, cy), _, _ = rect = cv2.minAreaRect(uv.astype(np.float32))
    corners = cv2.boxPoints(rect).astype(np.float64)
    edge_a, edge_b = corners[1] - corners[0], corners[2] - corners[1]
    la, lb = np.linalg.norm(edge_a), np.linalg.norm(edge_b)
    long_edge, length, width = (edge_a, la, lb) if la >= lb else (edge_b, lb, la)
    d2 = long_edge / max(np.linalg.norm(long_edge), 1e-12)
    x_axis = d2[0] * e1 + d2[1] * e2
    y_axis = normal
    z_axis = np.cross(x_axis, y_axis)
    R = np.stack([x_axis, y_axis, z_axis], axis=1)
    centre = origin + cx * e1 + cy * e2 + normal * (top / 2.0)
    size = np.array([max(length, 1e-4), max(top, 1e-4), max(width, 1e-4)])
    return R, centre, size


def oriented_box(points: np.ndarray):
    """Minimum-volume oriented box of ``points (n, 3)``: ``(R, t, size)`` with the box
    axis nearest the image's up (camera −y) as canonical +y."""
    import trimesh

    to_origin, extents = trimesh.bounds.oriented_bounds(points)
    T = np.linalg.inv(to_origin)
    axes, centre = T[:3, :3], T[:3, 3]
    up = int(np.argmax(np.abs(axes[1, :])))  # camera y component of each box axis
    y_axis = axes[:, up] * (-np.sign(axes[1, up]) or 1.0)
    rest = [i for i in range(3) if i != up]
    i_x = rest[0] if extents[rest[0]] >= extents[rest[1]] else rest[1]
    i_z = rest[1] if i_x == rest[0] else rest[0]
    x_axis = axes[:, i_x]
    z_axis = np.cross(x_axis, y_axis)
    R = np.stack([x_axis, y_axis, z_axis], axis=1)
    return R, centre, np.maximum(np.array([extents[i_x], extents[up], extents[i_z]]), 1e-4)


class DepthBox:
    """``ring_px``: width of the support ring around the mask (default: half the mask's
    larger bbox side, at least 6 px); ``plane_threshold_m``: RANSAC inlier band
    (default 4 mm + 0.5 % of the depth, for D415-like noise); ``max_points``: object
    points kept after subsampling."""

    name = "depth-box"

    def __init__(self, ring_px: int | None = None, plane_threshold_m: float | None = None, max_points: int = 4000,
                 seed: int = 0):
        self.ring_px = ring_px
        self.plane_threshold_m = plane_threshold_m
        self.max_points = int(max_points)
        self.seed = int(seed)
        self.failures: list[dict] = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def predict(self, query) -> list:
        depth = read_depth_m(query.depth_path, query.depth_scale)
        masks = [read_mask(i.get("mask_visib_path"), depth.shape, i.get("bbox_visib")) for i in query.instances]
        out = []
        for inst, mask in zip(query.instances, masks):
            pts = backproject(depth, query.K, mask)
            if len(pts) < 20:
                self.failures.append({"scene_id": query.scene_id, "im_id": query.im_id,
                                      "reason": f"instance {inst['inst']}: {len(pts)} depth points in the mask"})
                continue
            pts = remove_outliers(subsample(pts, self.max_points, self.seed))
            others = np.any([m for m, i in zip(masks, query.instances) if i is not inst], axis=0) \
                if len(masks) > 1 else None
            plane = support_plane(depth, query.K, mask, others, pts, self.ring_px, self.plane_threshold_m, self.seed)
            box, score = None, 1.0
            if plane is not None:
                normal, offset, thr = plane
                box = box_from_points_on_plane(pts, normal, offset, band=1.5 * thr)
            if box is None:
                box, score = oriented_box(pts), 0.5
            R, t, size = box
            out.append(Prediction(query.scene_id, query.im_id, int(inst["obj_id"]), R, t, size=size, score=score,
                                  inst=int(inst["inst"])))
        return out
