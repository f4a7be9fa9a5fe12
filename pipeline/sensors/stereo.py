"""Stereo geometry of a depth camera: semi-global matching (OpenCV StereoSGBM),
disparity ↔ depth, and registration of depth from the IR frame into the RGB frame.

Disparity is in pixels of the images it was measured on; depth is planar z in metres,
0 = invalid, everywhere in this module.
"""
from __future__ import annotations

import numpy as np

_SGBM_MODES = {"SGBM": 0, "HH": 1, "SGBM_3WAY": 2, "HH4": 3}  # cv2.STEREO_SGBM_MODE_*


def num_disparities(search_px_full: float, scale: float) -> int:
    """OpenCV's ``numDisparities`` (a multiple of 16) covering ``search_px_full`` pixels
    of the full-resolution search range at image ``scale``."""
    return max(16, int(np.ceil(float(search_px_full) * float(scale) / 16.0)) * 16)


def sgbm_disparity(left: np.ndarray, right: np.ndarray, sgbm: dict, n_disp: int) -> np.ndarray:
    """Disparity ``(h, w) float32`` px of a rectified 8-bit pair (left reference) by
    StereoSGBM with the profile's ``sgbm`` parameters; ≤ 0 where no match was found
    (including the left band of ``n_disp`` pixels the search cannot cover)."""
    import cv2

    bs = int(sgbm["block_size"])
    matcher = cv2.StereoSGBM.create(
        minDisparity=0,
        numDisparities=int(n_disp),
        blockSize=bs,
        P1=int(sgbm["p1_per_pixel"]) * bs * bs,
        P2=int(sgbm["p2_per_pixel"]) * bs * bs,
        disp12MaxDiff=int(sgbm["disp12_max_diff"]),
        preFilterCap=int(sgbm["pre_filter_cap"]),
        uniquenessRatio=int(sgbm["uniqueness_ratio"]),
        speckleWindowSize=int(sgbm["speckle_window_size"]),
        speckleRange=int(sgbm["speckle_range"]),
        mode=_SGBM_MODES[sgbm.get("mode", "SGBM_3WAY")],
    )
    raw = matcher.compute(np.ascontiguousarray(left, np.uint8), np.ascontiguousarray(right, np.uint8))
    return raw.astype(np.float32) / 16.0  # OpenCV returns fixed-point disparity × 16


def disparity_to_depth(disparity: np.ndarray, fx: float, baseline_m: float,
                       min_disparity: float = 1e-6) -> np.ndarray:
    """Depth ``(h, w) float32`` m = ``fx · B / d``; 0 where ``d < min_disparity``."""
    d = np.asarray(disparity, dtype=np.float64)
    z = np.zeros(d.shape, dtype=np.float64)
    ok = d >= max(float(min_disparity), 1e-6)
    z[ok] = float(fx) * float(baseline_m) / d[ok]
    return z.astype(np.float32)


def backproject(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera-frame points ``(h, w, 3)`` m of a planar depth map ``(h, w)`` through
    pixel centres (integer coordinates)."""
    h, w = depth.shape
    K = np.asarray(K, dtype=np.float64)
    z = np.asarray(depth, dtype=np.float64)
    u = (np.arange(w, dtype=np.float64) - K[0, 2]) / K[0, 0]
    v = (np.arange(h, dtype=np.float64) - K[1, 2]) / K[1, 1]
    return np.stack([z * u[None, :], z * v[:, None], z], axis=-1)


def register_depth(depth_src: np.ndarray, K_src: np.ndarray, K_dst: np.ndarray,
                   T_dst_src: np.ndarray, width: int, height: int) -> np.ndarray:
    """Re-project a depth map into another camera (e.g. IR-left → RGB), ``(height, width)
    float32`` m, 0 where nothing lands.

    Each source pixel covers the rectangle spanned by its projected corners at its own
    depth (so resolution changes leave no gaps); where several land on one pixel the
    nearest wins (z-buffer), which is what hides surfaces the RGB camera cannot see.
    ``T_dst_src``: ``(4, 4)`` source camera → destination camera.
    """
    z = np.asarray(depth_src, dtype=np.float64)
    rows, cols = np.nonzero(z > 0)
    out = np.full(height * width, np.inf)
    if len(rows) == 0:
        return np.zeros((height, width), dtype=np.float32)
    zs = z[rows, cols]
    K_src = np.asarray(K_src, dtype=np.float64)
    K_dst = np.asarray(K_dst, dtype=np.float64)
    T = np.asarray(T_dst_src, dtype=np.float64)

    def to_dst(du: float, dv: float) -> np.ndarray:
        x = (cols + du - K_src[0, 2]) / K_src[0, 0] * zs
        y = (rows + dv - K_src[1, 2]) / K_src[1, 1] * zs
        return np.stack([x, y, zs], axis=1) @ T[:3, :3].T + T[:3, 3]

    centre = to_dst(0.0, 0.0)
    corners = [to_dst(-0.5, -0.5), to_dst(0.5, 0.5), to_dst(-0.5, 0.5), to_dst(0.5, -0.5)]
    front = centre[:, 2] > 1e-9
    for c in corners:
        front &= c[:, 2] > 1e-9
    uv = [c[:, :2] / c[:, 2:3] @ K_dst[:2, :2].T + K_dst[:2, 2] for c in corners]
    lo = np.min(uv, axis=0)
    hi = np.max(uv, axis=0)
    x0, y0 = np.ceil(lo[:, 0]).astype(np.int64), np.ceil(lo[:, 1]).astype(np.int64)
    x1, y1 = np.floor(hi[:, 0]).astype(np.int64), np.floor(hi[:, 1]).astype(np.int64)
    span_x = np.clip(x1 - x0 + 1, 0, None)
    span_y = np.clip(y1 - y0 + 1, 0, None)
    z_dst = centre[:, 2]
    # Cap the footprint: a pixel seen at a grazing angle could otherwise smear far.
    max_span = 8
    for dy in range(int(min(span_y[front].max(initial=0), max_span))):
        for dx in range(int(min(span_x[front].max(initial=0), max_span))):
            xx, yy = x0 + dx, y0 + dy
            ok = front & (dx < span_x) & (dy < span_y) & (xx >= 0) & (xx < width) & (yy >= 0) & (yy < height)
            np.minimum.at(out, yy[ok] * width + xx[ok], z_dst[ok])
    out[~np.isfinite(out)] = 0.0
    return out.reshape(height, width).astype(np.float32)


def refine_subpixel(left: np.ndarray, right: np.ndarray, disparity: np.ndarray, window: int,
                    iterations: int = 3, max_step_px: float = 1.0) -> np.ndarray:
    """Sub-pixel refinement of a disparity map ``(h, w)`` px by windowed 1-D Gauss-Newton
    alignment ``L(x) ≈ R(x − d)`` (Lucas-Kanade along the epipolar line).

    SGBM's parabola fit on matching costs pulls disparities towards integers
    ("pixel locking", ≈ 0.1 px bias on dot patterns); aligning the intensities over a
    ``window``-sized Gaussian window removes it. Pixels whose update leaves
    ``max_step_px`` keep the SGBM value; invalid pixels (≤ 0) stay invalid.
    """
    import cv2

    L = np.asarray(left, dtype=np.float32)
    R = np.asarray(right, dtype=np.float32)
    h, w = L.shape
    d0 = np.asarray(disparity, dtype=np.float32)
    valid = d0 > 0
    d = d0.copy()
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    # Central differences along x, averaged over both images (efficient second-order
    # minimization): the plain gradient of one image underestimates the slope of fine
    # dots and makes Gauss-Newton overshoot.
    grad_L = cv2.Sobel(L, cv2.CV_32F, 1, 0, ksize=1, scale=0.5)
    grad_R = cv2.Sobel(R, cv2.CV_32F, 1, 0, ksize=1, scale=0.5)
    sigma = window / 4.0
    ksize = (window | 1, window | 1)
    for _ in range(iterations):
        map_x = xs - d
        Rw = cv2.remap(R, map_x, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        Gw = 0.5 * (grad_L + cv2.remap(grad_R, map_x, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE))
        # float32 already; the explicit dtype keeps OpenCV's stubs from reading the product as bool
        num = cv2.GaussianBlur(np.asarray(Gw * (L - Rw), dtype=np.float32), ksize, sigma)
        den = cv2.GaussianBlur(np.asarray(Gw * Gw, dtype=np.float32), ksize, sigma)
        step = np.where(den > 1e-6, -num / np.maximum(den, 1e-6), 0.0).astype(np.float32)
        d = np.where(valid, d + step, d)
    bad = ~valid | (np.abs(d - d0) > max_step_px)
    return np.where(bad, d0, d).astype(np.float32)
