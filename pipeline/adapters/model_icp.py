"""``model-icp``: model-based pose by template matching and point-to-plane ICP (no weights).

Per object, once: the model (PLY mm in model-based mode; the generator's unit-sphere
mesh in generated-model mode) is ray cast (:mod:`pipeline.geometry.raycast`) from ``n_views``
viewpoints on a Fibonacci sphere; each template keeps the model points it sees.

Per target: the masked, outlier-filtered depth points are compared with every template
at ``n_inplane`` in-plane rotations (``n_views × n_inplane`` hypotheses, translation by
aligning the template's visible points' centroid with the observed one; in
generated-model mode the scale by the ratio of their RMS radii). A hypothesis scores
its truncated mean distance of the observed points to the model plus the share of its
template points the observed mask and depth contradict
(:func:`~pipeline.adapters.geometry.free_space_violation`: the camera sees behind
them). The ``n_verify`` best (48) get 5 ICP steps and a render-and-compare
(:func:`render_and_compare`) that re-ranks them; the ``top_k`` best of those (4) are
refined by point-to-plane ICP
(:func:`~pipeline.adapters.geometry.icp_point_to_plane`; scale re-estimated in closed
form at each step in generated-model mode); the refined pose whose ray-cast depth best
agrees with the observed mask and depth (:func:`render_and_compare`) is kept.

Generated-model mode (the geometric core of OnePoseViaGen's alignment): the generated
mesh has its own axes and no metric scale, so the anchor view (pose given) is aligned
first, ``x_anchor = s_a R_a x_gen + t_a``; a query's alignment ``x_q = s_q R_q x_gen +
t_q`` then gives the object pose ``R = R_q R_aᵀ R_A`` (``R_A``, ``t_A``: the anchor's
pose) and the size is the generated mesh's extents in the canonical frame (anchor
alignment, metres).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..core.errors import InputError
from ..evaluation.predictions import Prediction
from ..geometry.raycast import RaycastScene, projected_bbox, render_model_depth
from .geometry import (
    Alignment,
    backproject,
    fibonacci_sphere,
    free_space_violation,
    icp_point_to_plane,
    inplane_rotation,
    read_depth_m,
    read_mask,
    remove_outliers,
    subsample,
    view_rotation,
)
from .queries import GENERATED_MODEL

TEMPLATE_PX = 96
TEMPLATE_POINTS = 200


@dataclass
class Model:
    """A model ready for matching: ``points``/``normals`` ``(n, 3)`` surface samples,
    ``vertices (v, 3)``, ``radius`` (model units) and the per-view visible points."""

    points: np.ndarray
    normals: np.ndarray
    vertices: np.ndarray
    radius: float
    view_R: np.ndarray          # (V, 3, 3) model → template camera
    visible: list               # V arrays (k, 3) of model-frame points seen by each template
    tree: cKDTree
    scene: RaycastScene         # the mesh's BVH, for render-and-compare


def load_model(path: str, unit_scale: float, n_views: int, n_points: int = 2500, seed: int = 0) -> Model:
    """Model of a mesh file, vertices × ``unit_scale`` (0.001 for a BOP PLY in mm), with
    its ``n_views`` ray-cast templates."""
    import trimesh

    try:
        mesh = trimesh.load_mesh(path, process=False)
    except Exception as e:  # trimesh raises many kinds
        raise InputError(f"cannot read model: {e}", path) from None
    if len(getattr(mesh, "faces", [])) == 0:
        raise InputError("model has no faces", path)
    mesh = trimesh.Trimesh(np.asarray(mesh.vertices, dtype=np.float64) * unit_scale, np.asarray(mesh.faces), process=False)
    pts, face = trimesh.sample.sample_surface(mesh, n_points, seed=seed)
    normals = np.asarray(mesh.face_normals)[face]
    verts = np.asarray(mesh.vertices)
    radius = float(np.max(np.linalg.norm(verts, axis=1)))
    scene = RaycastScene([mesh])
    dist = 3.0 * radius
    f = TEMPLATE_PX / 2.0 * dist / (1.2 * radius)  # the model fills ~80 % of the template
    K_t = np.array([[f, 0, (TEMPLATE_PX - 1) / 2], [0, f, (TEMPLATE_PX - 1) / 2], [0, 0, 1]])
    view_R, visible = [], []
    for k, d in enumerate(fibonacci_sphere(n_views)):
        Rv = view_rotation(d)
        t = np.array([0.0, 0.0, dist])
        depth = render_model_depth(mesh, K_t, Rv, t, TEMPLATE_PX, TEMPLATE_PX, scene=scene)
        cam = backproject(depth, K_t)
        vis = (cam - t) @ Rv  # camera → model frame
        view_R.append(Rv)
        visible.append(subsample(vis, TEMPLATE_POINTS, seed + k) if len(vis) else pts[:TEMPLATE_POINTS])
    return Model(pts, normals, verts, radius, np.array(view_R), visible, cKDTree(pts), scene)


def render_and_compare(model: Model, al: Alignment, depth: np.ndarray, mask: np.ndarray, K: np.ndarray) -> float:
    """Disagreement in [0, 1] of the model ray cast at ``al`` with the observation, over
    the pixels of the visible ``mask`` and of the render: a pixel counts its depth error
    / tolerance (capped at 1) where both have the object, 1 where only one has it —
    except render pixels the observation shows something in front of (occlusion) and
    pixels without depth, which are no evidence. Tolerance: 10 % of the model radius, at
    least 1 cm."""
    h, w = depth.shape
    s = al.scale
    if not (np.all(np.isfinite(al.R)) and np.all(np.isfinite(al.t)) and np.isfinite(s) and s > 0):
        return 1.0
    roi = projected_bbox(K, al.R, al.t, s * model.vertices, w, h)
    if roi is None or roi[2] <= roi[0] or roi[3] <= roi[1]:  # behind the camera or outside the image
        return 1.0
    T = np.eye(4)  # camera in the model frame of x_cam = s R x + t (depth comes out in model units)
    T[:3, :3], T[:3, 3] = al.R.T, -al.R.T @ al.t / s
    rendered = model.scene.render(K, T, w, h, roi=roi).depth * s
    tol = max(0.01, 0.1 * model.radius * s)
    has_r, has_o = rendered > 0, depth > 0
    both = has_r & mask & has_o
    err = np.minimum(np.abs(rendered - depth) / tol, 1.0)
    miss = mask & has_o & ~has_r
    extra = has_r & ~mask & has_o & ~(depth < rendered - tol)  # seen through where the model should be
    n = both.sum() + miss.sum() + extra.sum()
    return float((err[both].sum() + miss.sum() + extra.sum()) / max(n, 1))


def _rms_radius(p: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((p - p.mean(axis=0)) ** 2, axis=1))))


def align_model(model: Model, observed: np.ndarray, depth: np.ndarray, mask: np.ndarray, K: np.ndarray,
                n_inplane: int = 12, top_k: int = 4, icp_iterations: int = 25, estimate_scale: bool = False,
                seed: int = 0, n_verify: int = 0) -> Alignment | None:
    """Best ``x_cam = s R x_model + t`` of ``model`` to the ``observed (n, 3)`` points
    (camera frame, m) of a target with visible ``mask`` in ``depth`` (m); ``s = 1``
    unless ``estimate_scale``; ``n_verify`` as in the module docstring (0: the coarse
    score alone picks the ``top_k``). ``None`` when no hypothesis was scored (no
    templates, ``top_k`` 0)."""
    coarse_obs = subsample(observed, 100, seed)
    q_bar = coarse_obs.mean(axis=0)
    rms_obs = _rms_radius(observed)
    inplane = np.array([inplane_rotation(2 * np.pi * k / n_inplane) for k in range(n_inplane)])
    cands = []  # (score, R, t, s)
    for Rv, vis in zip(model.view_R, model.visible):
        s = rms_obs / max(_rms_radius(vis), 1e-9) if estimate_scale else 1.0
        Rh = inplane @ Rv  # (n_inplane, 3, 3)
        tpl = s * np.einsum("kij,nj->kni", Rh, vis)  # (k, n, 3) template points, camera, centred later
        th = q_bar - tpl.mean(axis=1)  # (k, 3)
        q_model = np.einsum("kji,knj->kni", Rh, coarse_obs[None] - th[:, None]) / s
        tau = 0.3 * model.radius * s
        d, _ = model.tree.query(q_model.reshape(-1, 3), distance_upper_bound=tau / s)  # inf beyond: truncated anyway
        fit = np.minimum(d.reshape(len(Rh), -1) * s, tau).mean(axis=1) / tau
        viol = free_space_violation(tpl + th[:, None], depth, mask, K, margin=max(0.01, 0.05 * model.radius * s))
        for k in range(len(Rh)):
            cands.append((float(fit[k] + viol[k]), Rh[k], th[k], s))
    cands.sort(key=lambda c: c[0])
    best, best_score = None, np.inf
    obs = subsample(observed, 400, seed)
    if n_verify > top_k:  # a short ICP and a render-and-compare pick the top_k of more coarse candidates
        # every other pixel above 200 px width: the ranking needs the silhouette, not every pixel
        step = 2 if depth.shape[1] >= 200 else 1
        K_v = np.array([[K[0, 0] / step, 0, K[0, 2] / step], [0, K[1, 1] / step, K[1, 2] / step], [0, 0, 1]])
        depth_v, mask_v = depth[::step, ::step], mask[::step, ::step]
        quick = []
        for _, R0, t0, s0 in cands[:n_verify]:
            al = icp_point_to_plane(coarse_obs, model.points, model.normals, R0, t0, s0, iterations=5,
                                    estimate_scale=estimate_scale, tree=model.tree)
            quick.append((render_and_compare(model, al, depth_v, mask_v, K_v), al.R, al.t, al.scale))
        cands = sorted(quick, key=lambda c: c[0])
    for _, R0, t0, s0 in cands[:top_k]:
        al = icp_point_to_plane(obs, model.points, model.normals, R0, t0, s0, iterations=icp_iterations,
                                estimate_scale=estimate_scale, inlier_m=0.01, tree=model.tree)
        score = render_and_compare(model, al, depth, mask, K)
        if score < best_score:
            best, best_score = al, score
    return best


def observed_points(depth: np.ndarray, K: np.ndarray, mask: np.ndarray, max_points: int = 4000, seed: int = 0):
    """Masked depth points ``(n, 3)`` m, subsampled and outlier-filtered."""
    return remove_outliers(subsample(backproject(depth, K, mask), max_points, seed))


class ModelICP:
    """``n_views``: template viewpoints; ``n_inplane``: in-plane steps per template;
    ``n_verify``: coarse hypotheses re-ranked by a short ICP and render-and-compare
    (0: none); ``top_k``: hypotheses refined by ICP; ``icp_iterations`` per hypothesis."""

    name = "model-icp"

    def __init__(self, n_views: int | None = 60, n_inplane: int = 12, top_k: int = 4, icp_iterations: int = 25,
                 seed: int = 0, n_verify: int = 48):
        self.n_views = int(n_views or 60)
        self.n_inplane = int(n_inplane)
        self.top_k = int(top_k)
        self.icp_iterations = int(icp_iterations)
        self.seed = int(seed)
        self.n_verify = int(n_verify)
        self.failures: list[dict] = []
        self._models: dict = {}
        self._anchors: dict = {}

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def model_for(self, path: str, unit_scale: float) -> Model:
        """The matching model of a mesh file (templates built on first use, then cached)."""
        if path not in self._models:
            self._models[path] = load_model(path, unit_scale, self.n_views, seed=self.seed)
        return self._models[path]

    def _align(self, model, depth, K, mask, estimate_scale):
        obs = observed_points(depth, K, mask, seed=self.seed)
        if len(obs) < 20:
            return None
        return align_model(model, obs, depth, mask, K, self.n_inplane, self.top_k, self.icp_iterations,
                           estimate_scale, self.seed, self.n_verify)

    def _anchor_alignment(self, inst: dict, model: Model):
        """``(alignment of the generated mesh in the anchor view, size (3,) m, centre (3,)
        m of its canonical box)``, cached per anchor."""
        a = inst["anchor"]
        key = (a["scene_id"], a["im_id"], a["inst"], inst["generated_model_path"])
        if key not in self._anchors:
            depth = read_depth_m(a["depth_path"], a["depth_scale"])
            mask = read_mask(a.get("mask_visib_path"), depth.shape, a.get("bbox_visib"))
            K = np.asarray(a["K"], dtype=np.float64)
            al = self._align(model, depth, K, mask, estimate_scale=True)
            if al is None:
                self._anchors[key] = None
            else:
                R_A, t_A = np.asarray(a["R"], dtype=np.float64), np.asarray(a["t"], dtype=np.float64)
                cam = al.scale * model.vertices @ al.R.T + al.t
                obj = (cam - t_A) @ R_A  # canonical frame (metres)
                lo, hi = obj.min(axis=0), obj.max(axis=0)
                self._anchors[key] = (al, hi - lo, (lo + hi) / 2.0)
        return self._anchors[key]

    def predict(self, query) -> list:
        depth = read_depth_m(query.depth_path, query.depth_scale)
        out = []
        for inst in query.instances:
            mask = read_mask(inst.get("mask_visib_path"), depth.shape, inst.get("bbox_visib"))
            where = {"scene_id": query.scene_id, "im_id": query.im_id}
            if query.mode == GENERATED_MODEL:
                model = self.model_for(inst["generated_model_path"], 1.0)
                anchor = self._anchor_alignment(inst, model)
                al = self._align(model, depth, query.K, mask, estimate_scale=True)
                if anchor is None or al is None:
                    self.failures.append({**where, "reason": f"instance {inst['inst']}: too few depth points"})
                    continue
                al_a, size, centre = anchor
                a = inst["anchor"]
                R_A, t_A = np.asarray(a["R"], dtype=np.float64), np.asarray(a["t"], dtype=np.float64)
                R_chain = al.R @ al_a.R.T
                R = R_chain @ R_A
                t = (al.scale / al_a.scale) * R_chain @ (R_A @ centre + t_A - al_a.t) + al.t
            elif "model_path" in inst:
                model = self.model_for(inst["model_path"], 0.001)  # BOP PLY: mm
                al = self._align(model, depth, query.K, mask, estimate_scale=False)
                if al is None:
                    self.failures.append({**where, "reason": f"instance {inst['inst']}: too few depth points"})
                    continue
                R, t = al.R, al.t
                size = model.vertices.max(axis=0) - model.vertices.min(axis=0)
            else:
                raise InputError(f"model-icp needs model-based or generated-model queries, got {query.mode!r}")
            out.append(Prediction(query.scene_id, query.im_id, int(inst["obj_id"]), R, t, size=size,
                                  score=float(al.inlier_fraction), inst=int(inst["inst"])))
        return out
