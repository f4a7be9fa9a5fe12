"""``depth-icp-relative``: register two views' partial clouds (no model, no weights).

Relative-rotation mode: the query view's masked depth points are registered to the
reference view's, ``x_ref ≈ R x_query + t``. Hypotheses: when both views see the
support plane (RANSAC, as ``depth-box``), gravity is shared, so ``n_views × n_inplane
/ 4`` yaw steps about the common up (height fixed by the planes); otherwise
``n_views × n_inplane`` rotations covering SO(3)
(:func:`~pipeline.adapters.geometry.rotation_hypotheses`); translation by centroid
alignment. Score: trimmed (70 %) mean nearest-neighbour distance plus 10 × the share
of points each view's mask and depth contradict once moved into it (free space, both
ways). The ``top_k`` best are refined by point-to-plane ICP against the reference cloud
(normals by local PCA); the best-scoring of the coarse and refined poses is kept. Two views share only part of the
surface, so wide baselines fail often: this is the floor, not a competitor.
``R_rel = Rᵀ`` (``R_query ≈ R_rel R_ref``).

Reference-based mode (one-shot): the same registration of the query to the anchor
view; the anchor's pose then gives the object's, ``R = Rᵀ R_A``, ``t = Rᵀ (t_A − t)``,
and the size is twice the largest 1st–99th percentile distance of the two views' points
from the canonical origin per axis (the canonical origin is the box centre).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..evaluation.predictions import Prediction
from .geometry import (
    Alignment,
    estimate_normals,
    free_space_violation,
    icp_point_to_plane,
    read_depth_m,
    read_mask,
    rotation_hypotheses,
    subsample,
    support_plane,
)
from .model_icp import observed_points


@dataclass
class ViewCloud:
    """A target in one view: ``points (n, 3)`` m (camera), ``depth (h, w)`` m, visible
    ``mask``, ``K (3, 3)`` and its support ``plane`` ``(normal, offset, threshold)`` or ``None``."""

    points: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    K: np.ndarray
    plane: tuple | None


def _upright_basis(up: np.ndarray) -> np.ndarray:
    """A rotation ``(3, 3)`` whose second column is ``up``."""
    ref = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    x = ref - up * (ref @ up)
    x /= np.linalg.norm(x)
    return np.stack([x, up, np.cross(x, up)], axis=1)


def _hypotheses(src: ViewCloud, dst: ViewCloud, n_views: int, n_inplane: int):
    """Rotation hypotheses ``(m, 3, 3)`` src → dst camera and the translation of each
    ``(m, 3)``: yaw steps about the shared up when both views see their support plane
    (gravity fixes two of three rotation degrees and the height), else SO(3) coverage
    with centroid alignment."""
    src_c, dst_c = src.points.mean(axis=0), dst.points.mean(axis=0)
    if src.plane is not None and dst.plane is not None:
        (n_s, o_s, _), (n_d, o_d, _) = src.plane, dst.plane
        B_s, B_d = _upright_basis(n_s), _upright_basis(n_d)
        yaws = np.arange(n_views * n_inplane // 4) * (2 * np.pi / (n_views * n_inplane // 4))
        Ry = np.array([[[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]] for a in yaws])
        Rs = B_d @ Ry @ B_s.T
        t = dst_c - np.einsum("kij,j->ki", Rs, src_c)
        # heights above the support agree: n_d · (R p + t) + o_d = n_s · p + o_s
        t -= np.outer(t @ n_d - (o_s - o_d), n_d)
        return Rs, t
    Rs, _ = rotation_hypotheses(n_views, n_inplane)
    return Rs, dst_c - np.einsum("kij,j->ki", Rs, src_c)


def _score(src: ViewCloud, dst: ViewCloud, R: np.ndarray, t: np.ndarray, src_pts: np.ndarray, dst_pts: np.ndarray,
           dst_tree: cKDTree, extent: float) -> np.ndarray:
    """Per hypothesis ``(m,)``: trimmed (70 %) mean NN distance / extent, plus 10 × the
    free-space violations both ways (moved src in dst's view, moved dst in src's)."""
    moved = np.einsum("kij,nj->kni", R, src_pts) + t[:, None]
    d, _ = dst_tree.query(moved.reshape(-1, 3), distance_upper_bound=extent)  # inf beyond: truncated anyway
    d = np.sort(d.reshape(len(R), -1), axis=1)[:, : max(1, int(0.7 * len(src_pts)))]
    fit = np.minimum(d, extent).mean(axis=1) / max(extent, 1e-9)
    margin = max(0.01, 0.1 * extent)
    back = np.einsum("kji,knj->kni", R, dst_pts[None] - t[:, None])  # dst points in the src camera
    viol = free_space_violation(moved, dst.depth, dst.mask, dst.K, margin) + \
        free_space_violation(back, src.depth, src.mask, src.K, margin)
    return fit + 10.0 * viol


def register_views(src: ViewCloud, dst: ViewCloud, n_views: int = 40, n_inplane: int = 12, top_k: int = 4,
                   icp_iterations: int = 25, seed: int = 0) -> Alignment:
    """Rigid ``x_dst ≈ R x_src + t`` of two partial views of one object (hypotheses,
    scores and refinement as in the module docstring)."""
    tree = cKDTree(dst.points)
    extent = float(np.sqrt(np.mean(np.sum((dst.points - dst.points.mean(axis=0)) ** 2, axis=1))))
    Rs, ts = _hypotheses(src, dst, n_views, n_inplane)
    src_coarse, dst_coarse = subsample(src.points, 100, seed), subsample(dst.points, 100, seed + 1)
    scores = _score(src, dst, Rs, ts, src_coarse, dst_coarse, tree, extent)
    order = np.argsort(scores, kind="stable")[:top_k]
    normals = estimate_normals(dst.points)
    src_fine, dst_fine = subsample(src.points, 400, seed), subsample(dst.points, 400, seed + 1)
    cands = []
    for k in order:
        cands.append((Rs[k], ts[k]))
        # ICP moves observed points onto a "model": the dst cloud is the model here, so
        # the pose it finds maps dst → src; start from the inverse and invert back.
        al = icp_point_to_plane(src_fine, dst.points, normals, Rs[k].T, -Rs[k].T @ ts[k], iterations=icp_iterations,
                                inlier_m=0.01, tree=tree)
        cands.append((al.R.T, -al.R.T @ al.t))
    R_c, t_c = np.array([c[0] for c in cands]), np.array([c[1] for c in cands])
    fine = _score(src, dst, R_c, t_c, src_fine, dst_fine, tree, extent)
    b = int(np.argmin(fine))
    d, _ = tree.query(src_fine @ R_c[b].T + t_c[b])
    return Alignment(R_c[b], t_c[b], 1.0, float(np.mean(np.sort(d)[: int(0.9 * len(d))])), float(np.mean(d < 0.01)))


def _view_cloud(view: dict, seed: int) -> ViewCloud:
    depth = read_depth_m(view["depth_path"], view["depth_scale"])
    mask = read_mask(view.get("mask_visib_path"), depth.shape, view.get("bbox_visib"))
    K = np.asarray(view["K"], dtype=np.float64)
    pts = observed_points(depth, K, mask, seed=seed)
    return ViewCloud(pts, depth, mask, K, support_plane(depth, K, mask, object_points=pts, seed=seed))


class DepthICPRelative:
    """``n_views`` × ``n_inplane`` rotation hypotheses, ``top_k`` refined by ICP."""

    name = "depth-icp-relative"

    def __init__(self, n_views: int | None = 40, n_inplane: int = 12, top_k: int = 4, icp_iterations: int = 25,
                 seed: int = 0):
        self.n_views = int(n_views or 40)
        self.n_inplane = int(n_inplane)
        self.top_k = int(top_k)
        self.icp_iterations = int(icp_iterations)
        self.seed = int(seed)
        self.failures: list[dict] = []
        self._clouds: dict = {}

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def _cloud(self, view: dict):
        key = (view["scene_id"], view["im_id"], view["inst"])
        if key not in self._clouds:
            if len(self._clouds) > 64:  # references repeat (one anchor per object); queries do not
                self._clouds.clear()
            self._clouds[key] = _view_cloud(view, self.seed)
        return self._clouds[key]

    def _register(self, src_view: dict, dst_view: dict) -> Alignment | None:
        src, dst = self._cloud(src_view), self._cloud(dst_view)
        if len(src.points) < 20 or len(dst.points) < 20:
            return None
        return register_views(src, dst, self.n_views, self.n_inplane, self.top_k, self.icp_iterations, self.seed)

    def predict_pair(self, query) -> np.ndarray | None:
        al = self._register(query.query.to_request(), query.ref.to_request())
        if al is None:
            self.failures.append({"scene_id": query.scene_id, "im_id": query.query.im_id, "reason": "too few depth points"})
            return None
        return al.R.T

    def predict(self, query) -> list:
        out = []
        for inst in query.instances:
            anchor = inst.get("anchor")
            if anchor is None:
                continue
            view = {"scene_id": query.scene_id, "im_id": query.im_id, "inst": inst["inst"], "K": query.K.tolist(),
                    "depth_path": query.depth_path, "depth_scale": query.depth_scale,
                    "mask_visib_path": inst.get("mask_visib_path"), "bbox_visib": inst.get("bbox_visib")}
            al = self._register(view, anchor)
            if al is None:
                self.failures.append({"scene_id": query.scene_id, "im_id": query.im_id,
                                      "reason": f"instance {inst['inst']}: too few depth points"})
                continue
            R_A, t_A = np.asarray(anchor["R"], dtype=np.float64), np.asarray(anchor["t"], dtype=np.float64)
            R = al.R.T @ R_A
            t = al.R.T @ (t_A - al.t)
            q_pts, a_pts = self._cloud(view).points, self._cloud(anchor).points
            obj = np.concatenate([(a_pts - t_A) @ R_A, (q_pts @ al.R.T + al.t - t_A) @ R_A])
            half = np.maximum(np.abs(np.percentile(obj, 1, axis=0)), np.abs(np.percentile(obj, 99, axis=0)))
            out.append(Prediction(query.scene_id, query.im_id, int(inst["obj_id"]), R, t, size=np.maximum(2 * half, 1e-4),
                                  score=float(al.inlier_fraction), inst=int(inst["inst"])))
        return out
