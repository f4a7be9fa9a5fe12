"""Occlusion shadows of a stereo sensor: which surface points a second centre (the right
IR camera, the projector, the depth camera itself) cannot see, by ray casting the
scene geometry (:mod:`pipeline.raycast`).
"""
from __future__ import annotations

import numpy as np

#: Rays start this far (m) from the surface point towards the centre, so a surface
#: never shadows itself through rounding.
RAY_OFFSET_M = 1e-3


def visible_from(scene, centre: np.ndarray, points: np.ndarray, offset_m: float = RAY_OFFSET_M) -> np.ndarray:
    """``(n,) bool``: whether each point ``(n, 3)`` m (scene frame) sees ``centre (3,)``
    without a surface of ``scene`` (a :class:`pipeline.raycast.RaycastScene`) in between.

    A point on a surface facing away from the centre is not visible (its ray starts
    inside the solid and leaves through it).
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    visible = np.ones(len(points), dtype=bool)
    if scene.mesh is None or len(points) == 0:
        return visible
    to_c = np.asarray(centre, dtype=np.float64).reshape(1, 3) - points
    dist = np.linalg.norm(to_c, axis=1)
    dirs = to_c / np.maximum(dist, 1e-12)[:, None]
    origins = points + dirs * offset_m
    index_tri, index_ray, locations = scene.mesh.ray.intersects_id(
        origins, dirs, multiple_hits=False, return_locations=True)
    if len(index_ray):
        hit_dist = np.linalg.norm(locations - origins[index_ray], axis=1)
        blocked = hit_dist < dist[index_ray] - offset_m
        visible[index_ray[blocked]] = False
    return visible


def near_nearer_surface(depth: np.ndarray, margin_px: int = 2, rel_tol: float = 0.01) -> np.ndarray:
    """``(h, w) bool``: pixels with a surface nearer by ``rel_tol`` of their depth within
    ``margin_px`` (the foot of every depth step)."""
    import cv2

    z = np.asarray(depth, dtype=np.float32)
    zz = np.where(z > 0, z, np.float32(np.inf))
    k = np.ones((2 * margin_px + 1, 2 * margin_px + 1), np.uint8)
    return (z > 0) & (cv2.erode(zz, k, borderType=cv2.BORDER_REPLICATE) < z * (1.0 - rel_tol))


def shadow_candidates(depth: np.ndarray, K: np.ndarray, offset_cam: np.ndarray, rel_tol: float = 0.01,
                      margin_px: int = 2, steps: np.ndarray | None = None) -> np.ndarray:
    """``(h, w) bool``: pixels of a depth map ``(h, w)`` m that *could* be hidden from a
    centre at ``offset_cam (3,)`` m (camera frame); everything else is certainly visible
    from it, so only candidates need rays. Occluders the camera itself cannot see are
    not considered.

    A centre displaced along x only (a rectified stereo pair): rows are epipolar lines,
    and a pixel is hidden by the depth map when a nearer pixel shifted by the parallax
    ``f b / z`` lands on or beyond it (one running minimum per row with a depth step,
    ``steps``: the :func:`near_nearer_surface` mask, shared between centres); the flagged pixels
    are grown by ``margin_px``, and every pixel within ``margin_px`` of a nearer surface
    is added (sub-pixel shadows, and occluder parts the camera does not see, such as a
    side face, reach there). The rays decide exactly. Any other offset: a nearer
    surface (by ``rel_tol`` of the depth) within the window ``f |b| / z_min``.
    """
    import cv2

    z = np.asarray(depth, dtype=np.float32)
    valid = z > 0
    if not np.any(valid):
        return np.zeros(z.shape, dtype=bool)
    b = np.asarray(offset_cam, dtype=np.float64)
    K = np.asarray(K, dtype=np.float64)
    if abs(b[1]) < 1e-9 and abs(b[2]) < 1e-9 and abs(K[0, 1]) < 1e-12:
        if abs(b[0]) < 1e-12:
            return np.zeros(z.shape, dtype=bool)
        if steps is None:
            steps = near_nearer_surface(z, margin_px, rel_tol)
        # Only rows with a depth step can hold a hidden pixel: an occluder on the row ends
        # in a step (its silhouette) between itself and what it hides.
        rows = np.flatnonzero(steps.any(axis=1))
        hidden = np.zeros(z.shape, dtype=bool)
        if len(rows) == 0:
            return hidden
        zr, vr = z[rows], valid[rows]
        # Column a point lands on in the displaced view (background pixels: never occluders).
        shift = np.float32(K[0, 0] * b[0]) / np.where(vr, zr, np.float32(1.0))
        u = np.arange(z.shape[1], dtype=np.float32)[None, :]
        land = np.where(vr, u - shift, np.float32(np.inf if b[0] > 0 else -np.inf)).astype(np.float32)
        # (fmin / fmax: ``land`` holds no NaN, and their running extrema are ~1.5x faster
        # than minimum / maximum's, which test for NaN.)
        if b[0] > 0:   # occluders lie to the right and land at or left of the point
            after = np.fmin.accumulate(land[:, ::-1], axis=1)[:, ::-1]
            nearest = np.concatenate([after[:, 1:], np.full((len(rows), 1), np.inf, np.float32)], axis=1)
            hidden[rows] = (nearest < land + 0.5) & vr
        else:          # mirror image: occluders to the left land at or right of it
            before = np.fmax.accumulate(land, axis=1)
            nearest = np.concatenate([np.full((len(rows), 1), -np.inf, np.float32), before[:, :-1]], axis=1)
            hidden[rows] = (nearest > land - 0.5) & vr
        if margin_px > 0:
            k = np.ones((2 * margin_px + 1, 2 * margin_px + 1), np.uint8)
            hidden = cv2.dilate(hidden.astype(np.uint8), k).astype(bool) | steps
        return hidden & valid
    z_min = float(z[valid].min())
    wx = int(np.ceil(K[0, 0] * abs(b[0]) / z_min)) + 1
    wy = int(np.ceil(K[1, 1] * abs(b[1]) / z_min)) + 1
    zz = np.where(valid, z, np.float32(np.inf))
    near = cv2.erode(zz, np.ones((2 * wy + 1, 2 * wx + 1), np.uint8), borderType=cv2.BORDER_REPLICATE)
    return valid & (near < z * (1.0 - rel_tol))
