"""Pose errors: ADD, ADD-S, MSSD, MSPD, rotation and translation errors.

BOP argument conventions: ``R_e, R_g: (3, 3)``, ``t_e, t_g: (3,)`` or ``(3, 1)``, model
points ``pts: (n, 3)`` in the unit of ``t`` (mm for BOP files); errors are in that unit
(MSPD in pixels). ``*_batch`` variants take stacks ``R: (m, 3, 3)``, ``t: (m, 3)`` and
return ``(m,)``. The estimate comes first, the ground truth second, as in bop_toolkit.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.spatial import cKDTree

from .symmetries import SymmetryLike, as_transforms, continuous_structure

#: Farthest points used for the two lower bounds that prune symmetries in MSSD / MSPD.
_BOUND_POINTS = 16
_BOUND_POINTS_2 = 128
#: A bound prunes a symmetry only if ``bound² · _BOUND_SLACK >= best²``: bounds and full
#: evaluations round differently (by a few ulps), and a pruned symmetry must never be one
#: whose evaluated distance would be lower than the best.
_BOUND_SLACK = 1.0 - 1e-12
#: Elements of the largest temporary of one block of pair evaluations (~2 MB of float64,
#: so a block's temporaries stay in the CPU cache).
_BLOCK_ELEMENTS = 1 << 18
#: Poses per block of :func:`_min_over_symmetries` (its tables are poses x symmetries).
_POSE_BLOCK = 2048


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


def adds_batch(R_e, t_e, R_g, t_g, pts, tree: cKDTree | None = None) -> np.ndarray:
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


def adds(R_e, t_e, R_g, t_g, pts, tree: cKDTree | None = None) -> float:
    """ADD-S / ADI (Hodaň et al. 2016): ``mean_{x1} min_{x2} ||(R_g x1 + t_g) - (R_e x2 + t_e)||``."""
    return float(adds_batch(R_e, t_e, R_g, t_g, pts, tree)[0])


def _min_over_symmetries(max_sq: Callable, m: int, n_sym: int, n_pts: int) -> np.ndarray:
    """``min_s max_x dist(pose, s, x)`` ``(m,)`` for every pose, exactly, with pruning.

    ``max_sq(pose_idx (q,), sym_idx (q,), level)`` → ``(q,)`` the maximum *squared*
    distance over the :data:`_BOUND_POINTS` farthest points (level 0), the
    :data:`_BOUND_POINTS_2` farthest (level 1) or all points (level 2). A max over a subset
    is a lower bound of the max over all points, so symmetries are refined level by level
    and evaluated in full in increasing order of their bound, a few per round, until no
    bound beats the best. Squares are compared (the square root is monotonic) and taken
    once, of the minimum. Poses go in blocks of :data:`_POSE_BLOCK` (bounded memory).
    """
    out = np.empty(m)
    for s in range(0, m, _POSE_BLOCK):
        poses = np.arange(s, min(m, s + _POSE_BLOCK))
        out[poses] = np.sqrt(_min_sq_over_symmetries(max_sq, poses, n_sym, n_pts))
    return out


def _min_sq_over_symmetries(max_sq: Callable, poses: np.ndarray, n_sym: int, n_pts: int) -> np.ndarray:
    """:func:`_min_over_symmetries` squared, for the poses ``(q,)`` of one block."""
    q = len(poses)
    all_p, all_s = np.repeat(poses, n_sym), np.tile(np.arange(n_sym), q)
    if n_sym <= 4 or n_pts <= 4 * _BOUND_POINTS_2:
        return max_sq(all_p, all_s, 2).reshape(q, n_sym).min(axis=1)
    lb = max_sq(all_p, all_s, 0).reshape(q, n_sym)
    rows = np.arange(q)
    first = lb.argmin(axis=1)
    best = max_sq(poses, first, 2)
    # Tighter bounds for the symmetries the first bound cannot rule out.
    ri, si = np.nonzero(lb * _BOUND_SLACK < best[:, None])
    lb2 = np.full((q, n_sym), np.inf)
    lb2[ri, si] = max_sq(poses[ri], si, 1)
    lb2[rows, first] = np.inf  # already evaluated in full
    order = np.argsort(lb2, axis=1, kind="stable")
    lb_sorted = np.take_along_axis(lb2, order, axis=1) * _BOUND_SLACK
    per_round = 4
    for j0 in range(0, n_sym, per_round):
        cols = np.arange(j0, min(n_sym, j0 + per_round))
        live = lb_sorted[:, cols] < best[:, None]
        if not live.any():
            break
        ri, ci = np.nonzero(live)
        np.minimum.at(best, ri, max_sq(poses[ri], order[ri, cols[ci]], 2))
    return best


def _bound_points(pts: np.ndarray) -> tuple:
    """Indices of the :data:`_BOUND_POINTS` and :data:`_BOUND_POINTS_2` points farthest
    from the centroid (far points usually attain the maximum distance)."""
    order = np.argsort(-np.linalg.norm(pts - pts.mean(axis=0), axis=1), kind="stable")
    return order[:_BOUND_POINTS], order[:_BOUND_POINTS_2]


def _homogeneous_levels(pts: np.ndarray) -> tuple:
    """The three point sets of :func:`_min_over_symmetries` as homogeneous columns
    ``(4, k)`` (bound points at levels 0 and 1, all points at level 2), and the indices
    of the two bound subsets."""
    X = np.vstack([pts.T, np.ones(len(pts))])
    subsets = _bound_points(pts)
    return [np.ascontiguousarray(X[:, b]) for b in subsets] + [X], subsets


def _blockwise(fn: Callable, pi: np.ndarray, si: np.ndarray, k: int) -> np.ndarray:
    """``fn(pi, si)`` ``(q,)`` evaluated in blocks of pairs whose ``(pairs, 3, k)``
    temporaries hold about :data:`_BLOCK_ELEMENTS` elements."""
    step = max(1, _BLOCK_ELEMENTS // (3 * k))
    if len(pi) <= step:
        return fn(pi, si)
    out = np.empty(len(pi))
    for s in range(0, len(pi), step):
        out[s:s + step] = fn(pi[s:s + step], si[s:s + step])
    return out


def _apply_pairwise(A: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``A (q, 3, 4)`` applied to homogeneous points ``X (4, k)`` → ``(q, 3, k)`` (one GEMM)."""
    return (A.reshape(-1, 4) @ X).reshape(len(A), 3, X.shape[1])


def _sym_matrices(syms: SymmetryLike, max_step: float) -> np.ndarray:
    """Symmetry transforms as ``[S_R | S_t]`` ``(n_sym, 3, 4)``."""
    S_R, S_t = as_transforms(syms, max_step)
    return np.concatenate([S_R, S_t[:, :, None]], axis=2)


def mssd_batch(R_e, t_e, R_g, t_g, pts, syms: SymmetryLike = None, max_step: float = 0.01) -> np.ndarray:
    """MSSD ``(m,)`` (BOP19): ``min_S max_x ||(R_e x + t_e) - (R_g (S_R x + S_t) + t_g)||``.

    ``syms``: symmetry transforms (see :func:`~pipeline.metrics.symmetries.as_transforms`;
    translations in the unit of ``pts``), identity included. Exact minimum; symmetries are
    pruned with a lower bound, so 315 continuous samples cost little more than a few.
    """
    R_e, t_e = _stack(R_e, t_e)
    R_g, t_g = _stack(R_g, t_g)
    pts = np.asarray(pts, dtype=np.float64)
    S = _sym_matrices(syms, max_step)
    # In the GT model frame the estimate-posed point is R_rel x + t_rel, with
    # R_rel = R_g^T R_e, t_rel = R_g^T (t_e - t_g), and the symmetric GT point S_R x + S_t,
    # so the distance of a (pose, symmetry) pair is ||D [x; 1]|| with D = [R_rel | t_rel] - S.
    E = np.concatenate([np.swapaxes(R_g, 1, 2) @ R_e, np.einsum("mji,mj->mi", R_g, t_e - t_g)[:, :, None]], axis=2)
    levels, _ = _homogeneous_levels(pts)

    def max_sq(pi, si, level):
        X = levels[level]

        def block(p, s):
            Y = _apply_pairwise(E[p] - S[s], X)
            return np.einsum("qik,qik->qk", Y, Y).max(axis=1)

        return _blockwise(block, pi, si, X.shape[1])

    return _min_over_symmetries(max_sq, len(R_e), len(S), len(pts))


def mssd(R_e, t_e, R_g, t_g, pts, syms: SymmetryLike = None) -> float:
    """Maximum Symmetry-Aware Surface Distance (BOP19), in the unit of ``pts``."""
    return float(mssd_batch(R_e, t_e, R_g, t_g, pts, syms)[0])


def mspd_batch(R_e, t_e, R_g, t_g, K, pts, syms: SymmetryLike = None, max_step: float = 0.01) -> np.ndarray:
    """MSPD ``(m,)`` in pixels (BOP19): ``min_S max_x ||proj(R_e x + t_e) - proj(R_g (S_R x + S_t) + t_g)||``.

    ``K: (3, 3)``. The BOP19 protocol scales the result by ``640 / image width`` before
    comparing it with its thresholds (done in :mod:`pipeline.evaluation`, not here).
    """
    R_e, t_e = _stack(R_e, t_e)
    R_g, t_g = _stack(R_g, t_g)
    K = np.asarray(K, dtype=np.float64)
    pts = np.asarray(pts, dtype=np.float64)
    S = _sym_matrices(syms, max_step)
    levels, subsets = _homogeneous_levels(pts)
    # Estimate pixels (m, 2, k) per level, fixed per pose and gathered per pair; the
    # estimate projects through K [R_e | t_e] (3, 4).
    H_e = _apply_pairwise(np.concatenate([K @ R_e, (t_e @ K.T)[:, :, None]], axis=2), levels[2])
    uv_all = H_e[:, :2] / H_e[:, 2:3]
    uv_e = [np.ascontiguousarray(uv_all[:, :, b]) for b in subsets] + [uv_all]
    # The symmetric GT point projects through P = K R_g [S_R | S_t] + [0 | K t_g] (3, 4).
    KR_g = K @ R_g
    Kt_g = t_g @ K.T

    def max_sq(pi, si, level):
        X, uv = levels[level], uv_e[level]

        def block(p, s):
            P = np.matmul(KR_g[p], S[s])
            P[:, :, 3] += Kt_g[p]
            H = _apply_pairwise(P, X)
            d = H[:, :2] / H[:, 2:3] - uv[p]
            return np.einsum("qik,qik->qk", d, d).max(axis=1)

        return _blockwise(block, pi, si, X.shape[1])

    return _min_over_symmetries(max_sq, len(R_e), len(S), len(pts))


def mspd(R_e, t_e, R_g, t_g, K, pts, syms: SymmetryLike = None) -> float:
    """Maximum Symmetry-Aware Projection Distance (BOP19), in pixels."""
    return float(mspd_batch(R_e, t_e, R_g, t_g, K, pts, syms)[0])


def angle_between_rotations(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Geodesic angle ``(...)`` in degrees, in [0, 180], between rotations ``A, B (..., 3, 3)``:
    the angle of ``M = Aᵀ B`` as ``atan2(sin, cos)``, ``sin`` from the skew part
    (``M - Mᵀ = 2 sin θ [axis]ₓ``) and ``cos = (tr M - 1) / 2``.

    Accurate everywhere, unlike ``arccos`` of the trace, whose slope is infinite at 0° and
    180°: there a float32 rotation (orthonormal to ~5e-8) reads 0.012° off its float64
    self, here ~3e-6°. NaN inputs stay NaN.
    """
    M = np.swapaxes(np.asarray(A, dtype=np.float64), -1, -2) @ np.asarray(B, dtype=np.float64)
    sin2 = np.sqrt((M[..., 2, 1] - M[..., 1, 2]) ** 2 + (M[..., 0, 2] - M[..., 2, 0]) ** 2
                   + (M[..., 1, 0] - M[..., 0, 1]) ** 2)  # 2 sin θ
    cos2 = M[..., 0, 0] + M[..., 1, 1] + M[..., 2, 2] - 1.0  # 2 cos θ
    return np.degrees(np.arctan2(sin2, cos2))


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
        axis_errs = [_angle_between_vectors(a_e, R_g @ (F @ axis)) for F in group]
        return np.min(axis_errs, axis=0)
    errs = angle_between_rotations(R_e[:, None], R_g[:, None] @ group[None])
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
