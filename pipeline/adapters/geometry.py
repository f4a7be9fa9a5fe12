"""Depth geometry shared by the CPU baselines: reading a query's images, back-projection,
support planes, normals, rotation hypotheses and (scaled) point-to-plane ICP.

Units: metres, OpenCV camera frame (x right, y down, z forward), ``x_cam = s R x + t``.
Nothing here knows a dataset layout; the adapters pass file paths from the requests.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..core.errors import InputError
from ..core.frames import look_at_opencv


def read_depth_m(path: str, depth_scale_mm: float) -> np.ndarray:
    """Depth image ``(h, w) float64`` metres (0 = no data): the PNG × ``depth_scale`` mm / 1000."""
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED) if path else None
    if img is None or img.ndim != 2:
        raise InputError("cannot read as a single-channel depth image", path)
    return img.astype(np.float64) * (float(depth_scale_mm) / 1000.0)


def read_mask(path: str | None, shape: tuple, bbox: list | None = None) -> np.ndarray:
    """Boolean mask ``(h, w)``: the mask PNG (> 127) or, without one, the ``bbox``
    ``(x, y, w, h)`` filled (what a box-only detector would give)."""
    import cv2

    if path:
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if img is None or img.shape != tuple(shape):
            raise InputError(f"cannot read as a {shape[1]}x{shape[0]} mask", path)
        return img > 127
    mask = np.zeros(shape, bool)
    if bbox is not None:
        x, y, w, h = (int(v) for v in bbox)
        mask[max(0, y):y + h, max(0, x):x + w] = True
    return mask


def backproject(depth_m: np.ndarray, K: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Camera-frame points ``(n, 3)`` m of the valid depth pixels (inside ``mask``)."""
    valid = depth_m > 0
    if mask is not None:
        valid &= mask
    v, u = np.nonzero(valid)
    z = depth_m[v, u]
    K = np.asarray(K, dtype=np.float64)
    x = (u - K[0, 2]) * z / K[0, 0]
    y = (v - K[1, 2]) * z / K[1, 1]
    return np.stack([x, y, z], axis=1)


def subsample(points: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """At most ``n`` rows of ``points``, drawn without replacement (deterministic)."""
    if len(points) <= n:
        return points
    idx = np.random.default_rng(seed).choice(len(points), n, replace=False)
    return points[np.sort(idx)]


def remove_outliers(points: np.ndarray, k: int = 8, ratio: float = 3.0, spacing_factor: float = 4.0) -> np.ndarray:
    """Statistical outlier removal: drop points whose mean distance to their ``k``
    neighbours exceeds both the median of that distance + ``ratio`` × its MAD-based
    sigma and ``spacing_factor`` × the median (flying pixels at silhouettes, speckle of
    the depth model). The second bound keeps surfaces seen at a slant, whose points are
    sparser (1 / sin of the viewing angle) but genuine."""
    if len(points) <= k + 1:
        return points
    d, _ = cKDTree(points).query(points, k=k + 1)
    m = d[:, 1:].mean(axis=1)
    med = np.median(m)
    sigma = 1.4826 * np.median(np.abs(m - med)) + 1e-9
    return points[m <= max(med + ratio * sigma, spacing_factor * med)]


def estimate_normals(points: np.ndarray, k: int = 12, toward: np.ndarray | None = None) -> np.ndarray:
    """Unit normals ``(n, 3)`` by PCA of the ``k`` nearest neighbours, flipped to face
    ``toward`` (default: the camera at the origin)."""
    n = len(points)
    if n < 3:
        return np.tile([0.0, 0.0, -1.0], (n, 1))
    k = min(k, n)
    _, idx = cKDTree(points).query(points, k=k)
    nb = points[idx] - points[idx].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    _, vecs = np.linalg.eigh(cov)
    normals = vecs[:, :, 0]
    view = (np.zeros(3) if toward is None else np.asarray(toward, dtype=np.float64)) - points
    flip = np.einsum("ij,ij->i", normals, view) < 0
    normals[flip] *= -1
    return normals


def fit_plane_ransac(points: np.ndarray, threshold: float = 0.005, iterations: int = 200, seed: int = 0):
    """Dominant plane of ``points (n, 3)`` by RANSAC, refined by least squares on its inliers.

    Returns ``(normal (3,), offset, inliers (n,) bool)`` with ``normal · x + offset = 0``
    and the normal facing the camera (origin), or ``None`` with fewer than 3 points."""
    if len(points) < 3:
        return None
    rng = np.random.default_rng(seed)
    best, best_count = None, -1
    for _ in range(iterations):
        a, b, c = points[rng.choice(len(points), 3, replace=False)]
        nrm = np.cross(b - a, c - a)
        ln = np.linalg.norm(nrm)
        if ln < 1e-12:
            continue
        nrm /= ln
        count = int(np.count_nonzero(np.abs((points - a) @ nrm) < threshold))
        if count > best_count:
            best, best_count = (nrm, -float(nrm @ a)), count
    if best is None:
        return None
    nrm, off = best
    inliers = np.abs(points @ nrm + off) < threshold
    sel = points[inliers]
    if len(sel) >= 3:  # least-squares refinement: smallest principal axis of the inliers
        c = sel.mean(axis=0)
        _, _, vt = np.linalg.svd(sel - c, full_matrices=False)
        nrm = vt[2]
        off = -float(nrm @ c)
        inliers = np.abs(points @ nrm + off) < threshold
    if off < 0:  # camera (origin) on the positive side: normal · 0 + offset > 0
        nrm, off = -nrm, -off
    return nrm, off, inliers


def fibonacci_sphere(n: int) -> np.ndarray:
    """``n`` unit vectors ``(n, 3)`` spread evenly on the sphere (deterministic)."""
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    theta = np.pi * (1 + 5 ** 0.5) * i
    return np.stack([np.cos(theta) * np.sin(phi), np.cos(phi), np.sin(theta) * np.sin(phi)], axis=1)


def view_rotation(direction: np.ndarray) -> np.ndarray:
    """Rotation ``(3, 3)`` object → camera of a camera looking at the object's origin
    from ``direction`` (unit, object frame; y up where defined)."""
    T = look_at_opencv(np.asarray(direction, dtype=np.float64), np.zeros(3))
    return T[:3, :3].T


def inplane_rotation(angle: float) -> np.ndarray:
    """Rotation ``(3, 3)`` about the camera's optical axis (z) by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_hypotheses(n_views: int, n_inplane: int) -> tuple[np.ndarray, np.ndarray]:
    """Rotations ``(n_views · n_inplane, 3, 3)`` object → camera covering SO(3) (views on a
    Fibonacci sphere × in-plane steps) and the view index of each ``(m,)``."""
    dirs = fibonacci_sphere(n_views)
    Rs, views = [], []
    for v, d in enumerate(dirs):
        Rv = view_rotation(d)
        for k in range(n_inplane):
            Rs.append(inplane_rotation(2 * np.pi * k / n_inplane) @ Rv)
            views.append(v)
    return np.array(Rs), np.array(views)


def _skew_solve(src: np.ndarray, dst: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Small motion ``(dR (3, 3), dt (3,))`` minimizing Σ((dR src + dt − dst) · n)² (linearized)."""
    A = np.hstack([np.cross(src, normals), normals])
    b = np.einsum("ij,ij->i", dst - src, normals)
    x, *_ = np.linalg.lstsq(A, b, rcond=None)
    w, dt = x[:3], x[3:]
    angle = np.linalg.norm(w)
    if angle < 1e-12:
        return np.eye(3), dt
    k = w / angle
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    dR = np.eye(3) + np.sin(angle) * Kx + (1 - np.cos(angle)) * Kx @ Kx
    return dR, dt


@dataclass
class Alignment:
    """``x_cam = scale · R x_model + t``; ``residual``: trimmed mean point-to-model
    distance (m); ``inlier_fraction``: share of observed points within ``inlier_m``."""

    R: np.ndarray
    t: np.ndarray
    scale: float
    residual: float
    inlier_fraction: float


def icp_point_to_plane(
    observed: np.ndarray,
    model_pts: np.ndarray,
    model_normals: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    scale: float = 1.0,
    iterations: int = 20,
    estimate_scale: bool = False,
    inlier_m: float = 0.005,
    tree: cKDTree | None = None,
) -> Alignment:
    """Refine ``x_cam = s R x + t`` so the ``observed (n, 3)`` camera points lie on the
    model surface ``model_pts (m, 3)`` with ``model_normals (m, 3)`` (model frame).

    Each step: observed points into the model frame, nearest model points, pairs beyond
    2.5 × the median distance dropped, a linearized point-to-plane step; with
    ``estimate_scale`` the closed-form scale ``s* = Σ⟨R p̃_i, q̃_i⟩ / Σ⟨p̃_i, p̃_i⟩``
    (centred model points ``p̃``, centred observed points ``q̃``) is re-estimated after
    each step and ``t`` re-centred. ``inlier_m`` is in model units × scale (metres)."""
    tree = tree or cKDTree(model_pts)
    R, t, s = np.asarray(R, dtype=np.float64).copy(), np.asarray(t, dtype=np.float64).copy(), float(scale)
    model_extent = float(np.max(np.ptp(model_pts, axis=0)))
    for _ in range(iterations):
        q_model = (observed - t) @ R / s
        d, idx = tree.query(q_model)
        keep = d <= max(2.5 * np.median(d), 1e-6)
        if keep.sum() < 6:
            break
        dR, dt = _skew_solve(q_model[keep], model_pts[idx[keep]], model_normals[idx[keep]])
        # q_model' = dR q_model + dt  ⇔  x_cam = s (R dRᵀ) x + t − s R dRᵀ dt
        R = R @ dR.T
        t = t - s * R @ dt
        if estimate_scale:
            q_model = (observed - t) @ R / s
            _, idx = tree.query(q_model)
            p, q = model_pts[idx[keep]], observed[keep]
            pc, qc = p - p.mean(axis=0), q - q.mean(axis=0)
            den = float(np.einsum("ij,ij->", pc, pc))
            if den > 0:
                s_new = float(np.einsum("ij,ij->", pc @ R.T, qc)) / den
                if s_new > 0:
                    s = s_new
                    t = q.mean(axis=0) - s * R @ p.mean(axis=0)
        # converged: the step moves points by less than 1e-4 of the model's extent
        if np.linalg.norm(dt) < 1e-4 * model_extent and np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)) < 1e-4:
            break
    U, _, Vt = np.linalg.svd(R)  # re-orthonormalize accumulated steps
    R = U @ Vt
    d, _ = tree.query((observed - t) @ R / s)
    d = d * s
    return Alignment(R, t, s, float(np.mean(np.sort(d)[: max(1, int(0.9 * len(d)))])),
                     float(np.mean(d < inlier_m)))


def free_space_violation(points_cam: np.ndarray, depth_m: np.ndarray, mask: np.ndarray, K: np.ndarray,
                         margin: float = 0.01) -> np.ndarray:
    """Share of hypothesized surface points the observation contradicts, per hypothesis.

    ``points_cam``: ``(m, n, 3)`` (m hypotheses of n points, camera frame, m); a point
    is contradicted when it projects outside ``mask`` onto a pixel whose observed depth
    lies more than ``margin`` behind it (the camera sees through where the surface
    should be) or outside the image. Pixels without depth and points hidden behind
    the observation (occlusion) are not evidence. Returns ``(m,)`` in [0, 1]."""
    h, w = depth_m.shape
    z = points_cam[..., 2]
    safe_z = np.where(z > 1e-6, z, 1e-6)
    u = np.rint(K[0, 0] * points_cam[..., 0] / safe_z + K[0, 2]).astype(np.int64)
    v = np.rint(K[1, 1] * points_cam[..., 1] / safe_z + K[1, 2]).astype(np.int64)
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h) & (z > 1e-6)
    uc, vc = np.clip(u, 0, w - 1), np.clip(v, 0, h - 1)
    d_obs = depth_m[vc, uc]
    m_obs = mask[vc, uc]
    seen_through = inside & ~m_obs & (d_obs > 0) & (d_obs > z + margin)
    return np.mean(seen_through | ~inside, axis=-1)


MIN_PLANE_POINTS = 30


def support_plane(depth_m: np.ndarray, K: np.ndarray, mask: np.ndarray, exclude: np.ndarray | None = None,
                  object_points: np.ndarray | None = None, ring_px: int | None = None,
                  threshold_m: float | None = None, seed: int = 0):
    """The plane the target stands on: RANSAC on the depth of a ring around ``mask``
    (``exclude``: pixels of other instances, left out).

    ``ring_px``: ring width (default half the mask's larger bbox side, at least 6 px);
    ``threshold_m``: inlier band (default 4 mm + 0.5 % of the target's median depth,
    for D415-like noise). Returns ``(normal (3,), offset, threshold)`` with the normal
    facing the camera, or ``None`` when fewer than 30 ring points lie on one plane or
    the target's points (``object_points``) are not above it."""
    import cv2

    ys, xs = np.nonzero(mask)
    if len(ys) == 0:
        return None
    ring = ring_px or max(6, int(0.5 * max(xs.max() - xs.min(), ys.max() - ys.min())))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * ring + 1, 2 * ring + 1))
    near = cv2.dilate(mask.astype(np.uint8), kernel) > 0
    taken = mask if exclude is None else (mask | exclude)
    ring_mask = near & ~(cv2.dilate(taken.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0)
    ring_pts = subsample(backproject(depth_m, K, ring_mask), 3000, seed)
    if object_points is None:
        object_points = backproject(depth_m, K, mask)
    if len(ring_pts) < MIN_PLANE_POINTS or len(object_points) == 0:
        return None
    thr = threshold_m or (0.004 + 0.005 * float(np.median(object_points[:, 2])))
    plane = fit_plane_ransac(ring_pts, thr, seed=seed)
    if plane is None or plane[2].sum() < MIN_PLANE_POINTS:
        return None
    normal, offset, _ = plane
    if np.median(object_points @ normal + offset) <= thr:  # the object must stand on the camera's side
        return None
    return normal, offset, thr
