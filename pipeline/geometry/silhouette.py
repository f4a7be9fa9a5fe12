"""Full (amodal) silhouettes not cut by the image border — BOP's ``px_count_all``.

BOP measures visibility against the object's *whole* silhouette: where the object
crosses the image border, the silhouette is rendered on a canvas padded around the
image (same focal lengths, principal point shifted) so that pixels outside the image
still count. This module does that with the Embree ray caster, restricted to the
model's projected box.

It sits below both :mod:`pipeline.annotation` (``px_count_all``, boxes) and
:mod:`pipeline.planning` (occluder visibility), so neither package imports the other.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.frames import invert_transform, make_transform
from .raycast import RaycastScene


@dataclass
class Silhouette:
    """``mask``: ``(h, w) bool`` amodal mask inside the image; ``count_all``: pixels of
    the uncut silhouette (≥ ``mask.sum()``); ``bbox``: BOP ``[x, y, w, h]`` of the uncut
    silhouette (may start at negative coordinates), ``[-1, -1, -1, -1]`` when empty;
    ``depth``: ``(h, w)`` model depth inside the image (units of the inputs), 0 = none."""

    mask: np.ndarray
    count_all: int
    bbox: list
    depth: np.ndarray


def _project_extent(K, R, t, vertices):
    P = np.asarray(vertices, dtype=np.float64) @ np.asarray(R).T + np.asarray(t, dtype=np.float64).reshape(3)
    if np.any(P[:, 2] <= 1e-9):
        return None
    uv = P[:, :2] / P[:, 2:3] @ np.asarray(K)[:2, :2].T + np.asarray(K)[:2, 2]
    return (int(np.floor(uv[:, 0].min())) - 2, int(np.floor(uv[:, 1].min())) - 2,
            int(np.ceil(uv[:, 0].max())) + 3, int(np.ceil(uv[:, 1].max())) + 3)


def bbox_of_mask(mask: np.ndarray, offset=(0, 0)) -> list:
    """BOP box ``[x, y, w, h]`` (ints) of a ``(h, w) bool`` mask, ``[-1]*4`` when empty."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return [-1, -1, -1, -1]
    x0, y0 = int(xs.min()) + offset[0], int(ys.min()) + offset[1]
    return [x0, y0, int(xs.max()) + offset[0] - x0 + 1, int(ys.max()) + offset[1] - y0 + 1]


def full_silhouette(
    scene: RaycastScene, vertices: np.ndarray, K, R, t, width: int, height: int, max_pad: int | None = None
) -> Silhouette:
    """Silhouette of one model at pose ``x_cam = R x + t``.

    ``scene``: a :class:`RaycastScene` of the model alone in its own frame (units of
    ``t``); ``vertices (n, 3)``: its vertices, for the projected box; ``K (3, 3)``.
    ``max_pad`` caps the padding (pixels per side; default one image size), a bound on
    the work for objects that mostly leave the image.
    """
    K = np.asarray(K, dtype=np.float64)
    T_world_cam = invert_transform(make_transform(R, t))  # model frame = scene frame
    box = _project_extent(K, R, t, vertices)
    if box is None:  # partly behind the camera: the uncut silhouette is unbounded
        res = scene.render(K, T_world_cam, width, height)
        mask = res.depth > 0
        return Silhouette(mask, int(mask.sum()), bbox_of_mask(mask), res.depth)
    x0, y0, x1, y1 = box
    pad_l, pad_t = max(0, -x0), max(0, -y0)
    pad_r, pad_b = max(0, x1 - width), max(0, y1 - height)
    cap = max(width, height) if max_pad is None else int(max_pad)
    pad_l, pad_t, pad_r, pad_b = (min(cap, p) for p in (pad_l, pad_t, pad_r, pad_b))
    Kp = K.copy()
    Kp[0, 2] += pad_l
    Kp[1, 2] += pad_t
    W, H = width + pad_l + pad_r, height + pad_t + pad_b
    roi = (x0 + pad_l, y0 + pad_t, x1 + pad_l, y1 + pad_t)
    res = scene.render(Kp, T_world_cam, W, H, roi=roi)
    full = res.depth > 0
    depth = res.depth[pad_t:pad_t + height, pad_l:pad_l + width]
    return Silhouette(depth > 0, int(full.sum()), bbox_of_mask(full, offset=(-pad_l, -pad_t)), depth)
