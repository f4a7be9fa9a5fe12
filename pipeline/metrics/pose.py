"""Pose errors: ADD, ADD-S, MSSD, MSPD, rotation and translation errors.

BOP argument conventions: ``R_e, R_g: (3, 3)``, ``t_e, t_g: (3,)`` or ``(3, 1)``, model
points ``pts: (n, 3)`` in the unit of ``t`` (mm for BOP files); errors are in that unit
(MSPD in pixels). ``*_batch`` variants take stacks ``R: (m, 3, 3)``, ``t: (m, 3)`` and
return ``(m,)``. The estimate comes first, the ground truth second, as in bop_toolkit.
"""
from __future__ import annotations

from typing import Callable, Optional

import numpy as np
from scipy.spatial import cKDTree

from .symmetries import SymmetryLike, as_transforms, continuous_structure

#: Farthest points used for the two lower bounds that prune symmetries in MSSD / MSPD.
_BOUND_POINTS = 16
_BOUND_POINTS_2 = 128


def _stack(R, t):
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if R.ndim == 2:
        R, t = R[None], t.reshape(1, 3)
    return R, t.reshape(len(R), 3)


def transform_points(R: np.ndarray, t: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """``R (3, 3)``, ``t (3,)``, ``pts (n, 3)`` → ``R pts + t (n, 3)``."""
    return np.asarray(pts, dtype=np.float64) @ np.asarray(R, dtype=np.float64).T + np.asarray(t, dtype=np.float64).reshape(3)


def add_batch(R_e, t_e, R_g, t_g, pts) -> np.ndarray:
    """ADD ``(m,)``: mean distance between model points posed by the estimate and by the GT.

    ``R_*: (m, 3, 3)``, ``t_*: (m, 3)``, ``pts: (n, 3)``; the unit of ``t`` and ``pts``."""
    R_e, t_e = _stack(R_e, t_e)
    R_g, t_g = _stack(R_g, t_g)
    pts = np.asarray(pts, dtype=np.float64)
    diff = np.einsum("mij,nj->mni", R_e - R_g, pts) + (t_e - t_g)[:, None, :]
    return np.linalg.norm(diff, axis=2).mean(axis=1)


def add(R_e, t_e, R_g, t_g, pts) -> float:
    """ADD (Hinterstoisser et al. 2012): ``mean_x ||(R_e x + t_e) - (R_g x + t_g)||``."""
    return float(add_batch(R_e, t_e, R_g, t_g, pts)[0])


def adds_batch(R_e, t_e, R_g, t_g, pts, tree: Optional[cKDTree] = None) -> np.ndarray:
    """ADD-S ``(m,)``: for each GT-posed point, the distance to the nearest estimate-posed
    point, averaged (bop_toolkit ``adi``).

    The query runs in the estimate's model frame, so one KD-tree of ``pts (n, 3)``
    (pass ``tree`` to reuse it across calls) serves every pose.
    """
    R_e, t_e = _stack(R_e, t_e)
    R_g, t_g = _stack(R_g, t_g)
    pts = np.asarray(pts, dtype=np.float64)
    if tree is None:
        tree = cKDTree(pts)
    # x_gt in the estimate's model frame: R_e^T (R_g x + t_g - t_e)
    R_rel = np.swapaxes(R_e, 1, 2) @ R_g
    t_rel = np.einsum("mji,mj->mi", R_e, t_g - t_e)
    q = np.einsum("mij,nj->mni", R_rel, pts) + t_rel[:, None, :]
    dist, _ = tree.query(q.reshape(-1, 3), k=1)
    return dist.reshape(len(R_e), len(pts)).mean(axis=1)


def adds(R_e, t_e, R_g, t_g, pts, tree: Optional[cKDTree] = None) -> float:
    """ADD-S / ADI (Hodaň et al. 2016): ``mean_{x1} min_{x2} ||(R_g x1 + t_g) - (R_e x2 + t_e)||``."""
    return float(adds_batch(R_e, t_e, R_g, t_g, pts, tree)[0])


def _min_over_symmetries(dist: Callable, m: int, n_sym: int, n_pts: int) -> np.ndarray:
    """``min_s max_x dist(pose, s, x)`` for every pose, exactly, with pruning.

    ``dist(pose_idx (q,), sym_idx (q,), level)`` → ``(q, k)`` distances over the
    :data:`_BOUND_POINTS` farthest points (level 0), the :data:`_BOUND_POINTS_2` farthest
    (level 1) or all points (level 2). A max over a subset is a lower bound of the max
    over all points, so symmetries are refined level by level and evaluated in full in
    increasing order of their bound, a few per round, until no bound beats the best.
    """
    if n_sym <= 4 or n_pts <= 4 * _BOUND_POINTS_2:
        out = np.empty(m)
        chunk = max(1, 1_000_000 // (n_sym * n_pts))
        for s in range(0, m, chunk):
            q = np.arange(s, min(m, s + chunk))
            vals = dist(np.repeat(q, n_sym), np.tile(np.arange(n_sym), len(q)), 2).max(axis=1)
            out[q] = vals.reshape(len(q), n_sym).min(axis=1)
        return out
    lb = np.empty((m, n_sym))
    chunk = max(1, 1_000_000 // (n_sym * _BOUND_POINTS))
    for s in range(0, m, chunk):
        q = np.arange(s, min(m, s + chunk))
        lb[q] = dist(np.repeat(q, n_sym), np.tile(np.arange(n_sym), len(q)), 0).max(axis=1).reshape(len(q), n_sym)
    first = lb.argmin(axis=1)
    best = dist(np.arange(m), first, 2).max(axis=1)
    # Tighter bounds for the symmetries the first bound cannot rule out.
    pi, si = np.nonzero(lb < best[:, None])
    lb2 = np.full((m, n_sym), np.inf)
    chunk = max(1, 1_000_000 // _BOUND_POINTS_2)
    for s in range(0, len(pi), chunk):
        lb2[pi[s:s + chunk], si[s:s + chunk]] = dist(pi[s:s + chunk], si[s:s + chunk], 1).max(axis=1)
    lb2[np.arange(m), first] = np.inf  # already evaluated in full
    order = np.argsort(lb2, axis=1, kind="stable")
    lb_sorted = np.take_along_axis(lb2, order, axis=1)
    per_round = 4
    for j0 in range(0, n_sym, per_round):
        cols = np.arange(j0, min(n_sym, j0 + per_round))
        live = lb_sorted[:, cols] < best[:, None]
        if not live.any():
            break
        pi, ci = np.nonzero(live)
        vals = dist(pi, order[pi, cols[ci]], 2).max(axis=1)
        np.minimum.at(best, pi, vals)
    return best


def _bound_points(pts: np.ndarray) -> tuple:
    """Indices of the :data:`_BOUND_POINTS` and :data:`_BOUND_POINTS_2` points farthest
    from the centroid (far points usually attain the maximum distance)."""
    order = np.argsort(-np.linalg.norm(pts - pts.mean(axis=0), axis=1), kind="stable")
    return order[:_BOUND_POINTS], order[:_BOUND_POINTS_2]


def mssd_batch(R_e, t_e, R_g, t_g, pts, syms: SymmetryLike = None, max_step: float = 0.01) -> np.ndarray:
    """MSSD ``(m,)`` (BOP19): ``min_S max_x ||(R_e x + t_e) - (R_g (S_R x + S_t) + t_g)||``.

    ``syms``: symmetry transforms (see :func:`~pipeline.metrics.symmetries.as_transforms`;
    translations in the unit of ``pts``), identity included. Exact minimum; symmetries are
    pruned with a lower bound, so 315 continuous samples cost little more than a few.
    """
    R_e, t_e = _stack(R_e, t_e)
    R_g, t_g = _stack(R_g, t_g)
    pts = np.asarray(pts, dtype=np.float64)
    S_R, S_t = as_transforms(syms, max_step)
    # Estimate-posed points in the GT model frame: R_g^T (R_e x + t_e - t_g); the
    # symmetric GT points are then S_R x + S_t, independent of the pose.
    R_rel = np.swapaxes(R_g, 1, 2) @ R_e
    t_rel = np.einsum("mji,mj->mi", R_g, t_e - t_g)
    est = np.matmul(pts[None], np.swapaxes(R_rel, 1, 2)) + t_rel[:, None, :]  # (m, n, 3)
    sym_pts = np.matmul(pts[None], np.swapaxes(S_R, 1, 2)) + S_t[:, None, :]  # (n_sym, n, 3)
    b1, b2 = _bound_points(pts)
    levels = [(est[:, b1], sym_pts[:, b1]), (est[:, b2], sym_pts[:, b2]), (est, sym_pts)]

    def dist(pi, si, level):
        e, g = levels[level]
        return np.linalg.norm(e[pi] - g[si], axis=2)

    return _min_over_symmetries(dist, len(R_e), len(S_R), len(pts))


def mssd(R_e, t_e, R_g, t_g, pts, syms: SymmetryLike = None) -> float:
    """Maximum Symmetry-Aware Surface Distance (BOP19), in the unit of ``pts``."""
    return float(mssd_batch(R_e, t_e, R_g, t_g, pts, syms)[0])


def _project(P: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera-frame points ``(..., 3)`` → pixels ``(..., 2)`` (pinhole ``K (3, 3)``)."""
    uvw = P @ K.T
    return uvw[..., :2] / uvw[..., 2:3]


def mspd_batch(R_e, t_e, R_g, t_g, K, pts, syms: SymmetryLike = None, max_step: float = 0.01) -> np.ndarray:
    """MSPD ``(m,)`` in pixels (BOP19): ``min_S max_x ||proj(R_e x + t_e) - proj(R_g (S_R x + S_t) + t_g)||``.

    ``K: (3, 3)``. The BOP19 protocol scales the result by ``640 / image width`` before
    comparing it with its thresholds (done in :mod:`pipeline.evaluation`, not here).
    """
    R_e, t_e = _stack(R_e, t_e)
    R_g, t_g = _stack(R_g, t_g)
    K = np.asarray(K, dtype=np.float64)
    pts = np.asarray(pts, dtype=np.float64)
    S_R, S_t = as_transforms(syms, max_step)
    proj_e = _project(np.matmul(pts[None], np.swapaxes(R_e, 1, 2)) + t_e[:, None, :], K)  # (m, n, 2)
    sym_pts = np.matmul(pts[None], np.swapaxes(S_R, 1, 2)) + S_t[:, None, :]  # (n_sym, n, 3)
    b1, b2 = _bound_points(pts)
    levels = [(proj_e[:, b1], sym_pts[:, b1]), (proj_e[:, b2], sym_pts[:, b2]), (proj_e, sym_pts)]
    R_gT = np.swapaxes(R_g, 1, 2)

    def dist(pi, si, level):
        pe, sp = levels[level]
        P = np.matmul(sp[si], R_gT[pi]) + t_g[pi][:, None, :]
        return np.linalg.norm(pe[pi] - _project(P, K), axis=2)

    return _min_over_symmetries(dist, len(R_e), len(S_R), len(pts))


def mspd(R_e, t_e, R_g, t_g, K, pts, syms: SymmetryLike = None) -> float:
    """Maximum Symmetry-Aware Projection Distance (BOP19), in pixels."""
    return float(mspd_batch(R_e, t_e, R_g, t_g, K, pts, syms)[0])


def _angle_between_rotations(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Geodesic angle (degrees) between rotations ``(..., 3, 3)``; the cosine is clipped to
    [-1, 1], so rounding never yields NaN (NaN inputs stay NaN)."""
    tr = np.einsum("...ij,...ij->...", A, B)  # trace(A^T B)
    cos = np.clip((tr - 1.0) / 2.0, -1.0, 1.0)
    return np.degrees(np.arccos(cos))


def _angle_between_vectors(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (degrees) between unit vectors ``(..., 3)``, via atan2 (accurate near 0° and 180°)."""
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    dot = np.einsum("...i,...i->...", a, b)
    return np.degrees(np.arctan2(cross, dot))


def rotation_error_batch(R_e, R_g, symmetry: SymmetryLike = None, max_step: float = 0.01) -> np.ndarray:
    """Symmetry-aware geodesic rotation error ``(m,)`` in degrees.

    ``R_e, R_g: (m, 3, 3)``; ``symmetry`` of the GT object (the GT may be any ``R_g S``):

    * finite group (label, BOP ``models_info`` without continuous axes, or transforms):
      ``min_S angle(R_e, R_g S)``;
    * one continuous axis ``a`` with flips ``F`` (``y-cone``, ``y-cylinder``, BOP continuous
      entries): ``min_F angle(R_e a, R_g F a)`` -- exact, since the closest rotation about
      ``a`` leaves only the swing between the axes; a cylinder's flip gives
      ``min(theta, 180 - theta)``;
    * ``sphere`` (two or more continuous axes): 0.
    """
    R_e = np.asarray(R_e, dtype=np.float64).reshape(-1, 3, 3)
    R_g = np.asarray(R_g, dtype=np.float64).reshape(-1, 3, 3)
    form = continuous_structure(symmetry)
    if form is None:  # explicit transforms
        S_R, _ = as_transforms(symmetry, max_step)
        form = ("finite", None, S_R)
    kind, axis, group = form
    if kind == "sphere":
        return np.where(np.isfinite(R_e).all(axis=(1, 2)) & np.isfinite(R_g).all(axis=(1, 2)), 0.0, np.nan)
    if kind == "axis":
        a_e = R_e @ axis
        errs = [_angle_between_vectors(a_e, R_g @ (F @ axis)) for F in group]
        return np.min(errs, axis=0)
    errs = _angle_between_rotations(R_e[:, None], R_g[:, None] @ group[None])
    return errs.min(axis=1)


def rotation_error(R_e, R_g, symmetry: SymmetryLike = None) -> float:
    """Symmetry-aware rotation error in degrees (see :func:`rotation_error_batch`)."""
    return float(rotation_error_batch(R_e, R_g, symmetry)[0])


def translation_error_batch(t_e, t_g) -> np.ndarray:
    """``||t_e - t_g||`` ``(m,)`` for ``t: (m, 3)``, in the unit of ``t``."""
    return np.linalg.norm(np.asarray(t_e, np.float64).reshape(-1, 3) - np.asarray(t_g, np.float64).reshape(-1, 3), axis=1)


def translation_error(t_e, t_g) -> float:
    """Euclidean translation error, in the unit of ``t``."""
    return float(translation_error_batch(t_e, t_g)[0])


def n_deg_m_cm(rot_err_deg, trans_err_m, n_deg: float, m_cm: float) -> np.ndarray:
    """``n° m cm`` success ``(m,)`` bool: rotation error <= ``n_deg`` and translation error
    <= ``m_cm`` (inclusive, as in NOCS). NaN errors are failures."""
    re = np.asarray(rot_err_deg, dtype=np.float64)
    te = np.asarray(trans_err_m, dtype=np.float64)
    return (re <= n_deg) & (te * 100.0 <= m_cm)
