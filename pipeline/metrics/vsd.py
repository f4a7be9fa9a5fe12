"""Visible Surface Discrepancy (BOP18/19), with CPU ray-cast model depth.

Follows the definitions of Hodaň et al. (ECCV 2016 workshops; BOP19 variant):
distance images (distance from the camera centre, not z), visibility masks from the
test depth with tolerance ``delta``, the BOP19 rule that pixels with no test depth count
as visible, the estimate's mask extended by the GT mask where the estimate has depth,
step cost ``|D_e - D_g| >= tau`` (optionally in units of the object diameter), and
``e = (#costly in the intersection + #pixels in only one mask) / #union`` (1 when the
union is empty).

Model depth comes from :func:`pipeline.geometry.raycast.render_model_depth` (Embree), restricted
to the projected boxes of the two posed models -- outside them both renders are empty,
so every mask is too. Units: mm for BOP data (model, ``t``, depth, ``delta``).
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh

from ..geometry.raycast import RaycastScene, projected_bbox, render_model_depth

#: BOP19 VSD parameters: misalignment tolerances tau (fractions of the diameter).
VSD_TAUS = np.round(np.arange(1, 11) * 0.05, 10)
VSD_DELTA_MM = 15.0


def depth_to_distance(depth: np.ndarray, K: np.ndarray, roi: Sequence[int] | None = None) -> np.ndarray:
    """Depth image ``(h, w)`` (z along the optical axis) → distance from the camera centre
    ``(h, w)``, same unit; ``roi = (x0, y0, x1, y1)`` when ``depth`` is that crop."""
    h, w = depth.shape
    x0, y0 = (0, 0) if roi is None else roi[:2]
    K = np.asarray(K, dtype=np.float64)
    xs = (np.arange(x0, x0 + w) - K[0, 2]) / K[0, 0]
    ys = (np.arange(y0, y0 + h) - K[1, 2]) / K[1, 1]
    return depth * np.sqrt(xs[None, :] ** 2 + ys[:, None] ** 2 + 1.0)


def visibility_mask(d_test: np.ndarray, d_model: np.ndarray, delta: float) -> np.ndarray:
    """BOP19 visibility ``(h, w)`` bool: the model has depth and is not behind the test
    surface by more than ``delta``, or the test image has no depth there."""
    return (d_model > 0) & ((d_model - d_test <= delta) | (d_test == 0))


def vsd_from_distances(d_test, d_est, d_gt, delta: float, taus, diameter: float | None = None) -> np.ndarray:
    """VSD errors ``(len(taus),)`` from distance images ``(h, w)`` of the test scene, the
    posed estimate and the posed GT; ``taus`` in the depth unit, or in units of
    ``diameter`` when it is given (BOP19 normalizes by the diameter)."""
    taus = np.asarray(taus, dtype=np.float64)
    visib_gt = visibility_mask(d_test, d_gt, delta)
    visib_est = visibility_mask(d_test, d_est, delta) | (visib_gt & (d_est > 0))
    inter = visib_gt & visib_est
    union_count = int(np.count_nonzero(visib_gt | visib_est))
    if union_count == 0:
        return np.ones(len(taus))
    only_one = union_count - int(np.count_nonzero(inter))
    dists = np.abs(d_gt[inter] - d_est[inter])
    if diameter is not None:
        dists = dists / diameter
    costly = (dists[None, :] >= taus[:, None]).sum(axis=1)
    return (costly + only_one) / union_count


class ModelRenderer:
    """A model's Embree scene, built once and reused for every pose (``mesh`` in mm)."""

    def __init__(self, mesh: trimesh.Trimesh):
        self.mesh = mesh
        self.scene = RaycastScene([mesh])
        self.vertices = np.asarray(mesh.vertices, dtype=np.float64)
        self._hull = mesh.convex_hull.vertices if len(mesh.vertices) > 64 else self.vertices

    def roi(self, K, R, t, width: int, height: int):
        return projected_bbox(K, R, t, self._hull, width, height)

    def depth(self, K, R, t, width: int, height: int, roi=None) -> np.ndarray:
        return render_model_depth(self.mesh, K, R, t, width, height, roi=roi, scene=self.scene)


def _union_roi(a, b):
    boxes = [r for r in (a, b) if r is not None]
    if not boxes:
        return None
    return (min(r[0] for r in boxes), min(r[1] for r in boxes), max(r[2] for r in boxes), max(r[3] for r in boxes))


def vsd(
    R_e, t_e, R_g, t_g, depth_test: np.ndarray, K, model, delta: float = VSD_DELTA_MM,
    taus=VSD_TAUS, diameter: float | None = None, normalized_by_diameter: bool = True,
) -> np.ndarray:
    """VSD errors ``(len(taus),)`` of one estimate (BOP19 definition).

    ``R_*: (3, 3)``, ``t_*: (3,)`` mm; ``depth_test: (h, w)`` mm (0 = no data); ``K: (3, 3)``;
    ``model``: a :class:`trimesh.Trimesh` in mm or a :class:`ModelRenderer` (reuse it
    across poses); ``delta`` mm; ``taus`` fractions of ``diameter`` (mm, needed when
    ``normalized_by_diameter``) or mm.
    """
    renderer = model if isinstance(model, ModelRenderer) else ModelRenderer(model)
    depth_test = np.asarray(depth_test, dtype=np.float64)
    h, w = depth_test.shape
    if normalized_by_diameter and diameter is None:
        raise ValueError("vsd: diameter is required when normalized_by_diameter is True")
    roi = _union_roi(renderer.roi(K, R_e, t_e, w, h), renderer.roi(K, R_g, t_g, w, h))
    if roi is None:
        return np.ones(len(np.atleast_1d(taus)))
    x0, y0, x1, y1 = roi
    crop = (slice(y0, y1), slice(x0, x1))
    d_est = renderer.depth(K, R_e, t_e, w, h, roi)[crop]
    d_gt = renderer.depth(K, R_g, t_g, w, h, roi)[crop]
    return vsd_from_distances(
        depth_to_distance(depth_test[crop], K, roi), depth_to_distance(d_est, K, roi),
        depth_to_distance(d_gt, K, roi), delta, taus, diameter if normalized_by_diameter else None,
    )
