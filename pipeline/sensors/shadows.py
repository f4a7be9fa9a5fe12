"""Occlusion shadows of a stereo sensor: which surface points a second centre (the right
IR camera, the projector, the depth camera itself) cannot see, by ray casting the
scene geometry (:mod:`pipeline.geometry.raycast`).

Two pre-tests keep the number of rays down without changing which points are hidden:
:func:`shadow_candidates_many` (image space: only pixels a nearer surface of the depth map can
hide) and :class:`ShadowCaster`'s box test (only rays that can reach one of the scene's
parts, each bounded by an oriented box, are handed to Embree).
"""
from __future__ import annotations

import numpy as np

#: Rays start this far (m) from the surface point towards the centre, so a surface
#: never shadows itself through rounding.
RAY_OFFSET_M = 1e-3


def _shadow_rays(centre: np.ndarray, points: np.ndarray, offset_m: float):
    """Origins ``(n, 3)``, unit directions ``(n, 3)`` and distances ``(n,)`` to the centre
    of the rays from ``points (n, 3)`` towards ``centre (3,)`` (same units)."""
    to_c = np.asarray(centre, dtype=np.float64).reshape(1, 3) - points
    dist = np.linalg.norm(to_c, axis=1)
    dirs = to_c / np.maximum(dist, 1e-12)[:, None]
    return points + dirs * offset_m, dirs, dist


def _blocked(scene, origins: np.ndarray, dirs: np.ndarray, dist: np.ndarray, offset_m: float) -> np.ndarray:
    """``(n,) bool``: rays whose first hit in ``scene`` lies before their centre (closer
    than ``dist − offset_m`` to their origin)."""
    blocked = np.zeros(len(origins), dtype=bool)
    if len(origins) == 0:
        return blocked
    index_tri, index_ray, locations = scene.mesh.ray.intersects_id(
        origins, dirs, multiple_hits=False, return_locations=True)
    if len(index_ray):
        hit_dist = np.linalg.norm(locations - origins[index_ray], axis=1)
        hit = hit_dist < dist[index_ray] - offset_m
        blocked[index_ray[hit]] = True
    return blocked


_PAIRS_OF_8 = np.triu_indices(8, 1)  # the segments between a box's corners


def _row_intervals(xs: np.ndarray, ys: np.ndarray, v0: int, v1: int):
    """Per image row ``v0..v1`` the column interval ``(lo, hi)`` (each
    ``(m, v1 − v0 + 1)``; empty: ``lo = inf, hi = −inf``) of the convex hull of each of
    ``m`` point sets ``(xs, ys)`` ``(m, 8)`` (pixels): the extreme crossings of the row
    by the segments between any two points (a hull edge is one of them)."""
    i, j = _PAIRS_OF_8
    px, py, qx, qy = xs[:, i, None], ys[:, i, None], xs[:, j, None], ys[:, j, None]
    v = np.arange(v0, v1 + 1, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (v - py) / (qy - py)                       # (m, 28, height); a level segment: inf / nan
        x = px + t * (qx - px)
    on = (t >= 0.0) & (t <= 1.0)
    lo = np.where(on, x, np.inf).min(axis=1)
    hi = np.where(on, x, -np.inf).max(axis=1)
    # A hull lying on one row (every segment level): its points' span on that row.
    flat = np.all(ys == ys[:, :1], axis=1) & (ys[:, 0] == np.round(ys[:, 0]))
    for k in np.flatnonzero(flat):
        r = int(ys[k, 0]) - v0
        if 0 <= r <= v1 - v0:
            lo[k, r], hi[k, r] = xs[k].min(), xs[k].max()
    return lo, hi


def _ranges(starts: np.ndarray, stops: np.ndarray) -> np.ndarray:
    """The integers of the half-open ranges ``[starts, stops)`` ``(k,)``, concatenated."""
    lengths = np.maximum(stops - starts, 0)
    total = int(lengths.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    ends = np.cumsum(lengths)
    out = np.ones(total, dtype=np.int64)
    first = ends - lengths                  # where each range begins in ``out``
    keep = lengths > 0
    out[first[keep]] = starts[keep] - np.concatenate([[0], (starts + lengths)[keep][:-1] - 1])
    return np.cumsum(out)


class ShadowCaster:
    """Which surface pixels of a camera ``(K (3, 3), T_world_cam (4, 4))`` a centre in
    the camera frame cannot see, by ray casting ``scene`` (a
    :class:`pipeline.geometry.raycast.RaycastScene`) — one ray per point, as :meth:`_cast` (the
    reference, ``prefilter=False``), but only for the rays that can hit anything.

    Each part of the scene is bounded by its oriented box (``scene.part_bounds`` in its
    frame ``scene.part_transforms``) grown by :attr:`margin` m, far more than Embree's
    float32 rounding: a ray that provably misses every grown box cannot report a hit and
    is not cast. For a centre displaced along the camera's x axis (a rectified stereo
    pair, the D4xx's case) the ray from pixel ``(u, v)`` at depth ``z`` is the centre's
    viewing ray through ``(u − f_x b / z, v)``, so it misses a box that lies in front of
    the centre if the box's projection from the centre does not cover that point of row
    ``v`` or the box is nowhere nearer than ``z``; it also misses a box when it starts
    outside one of the box's faces and moves away from it (a ray leaving the surface it
    starts on). With many rays, the parts narrow in the centre's view are tested at once
    through a grid of landing points per row holding the nearest such part's depth (no
    leaving test for them). Other centres, and calls with fewer than ``min_rays`` rays
    (the tests cost more than they save there): every ray is cast. ``prefilter=False``
    casts every ray (the reference).
    """

    #: rays x parts up to which all parts are tested against all rays at once
    DENSE_LIMIT = 300_000
    #: landing bins per pixel of the grid that tests many rays against narrow parts
    BINS_PER_PX = 2

    def __init__(self, scene, K: np.ndarray, T_world_cam: np.ndarray, shape: tuple[int, int],
                 prefilter: bool = True, min_rays: int = 8000):
        self.scene = scene
        self.min_rays = int(min_rays)
        self.K = np.asarray(K, dtype=np.float64)
        self.T_world_cam = np.asarray(T_world_cam, dtype=np.float64)
        self.height, self.width = (int(v) for v in shape)
        self.prefilter = bool(prefilter) and scene.mesh is not None and len(scene.part_bounds) > 0
        self.margin = 0.0
        self._boxes_ready = False

    def _prepare_boxes(self) -> None:
        """The grown part boxes in the camera frame: corners and face half-spaces (once)."""
        if self._boxes_ready:
            return
        self._boxes_ready = True
        scene = self.scene
        # Embree works in float32 on the scene scaled to ~100 units: its rounding is
        # ~1e-7 of the scene's size; 1e-5 of it (and 1 µm) is a wide safety margin.
        size = float(np.linalg.norm(np.ptp(scene.mesh.bounds, axis=0)))
        self.margin = 1e-6 + 1e-5 * size
        lin = scene.part_transforms[:, :3, :3]
        scales = np.linalg.svd(lin, compute_uv=False).min(axis=1)
        if not np.all(scales > 1e-9):       # a part flattened by its transform: no box frame
            self.prefilter = False
            return
        # grow each box by ``margin`` in the world, whatever the part's scale
        grow = self.margin / scales
        bounds = scene.part_bounds + np.stack([-grow, grow], axis=1)[:, :, None]   # (m, 2, 3)
        corners_box = np.stack(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij"), -1).reshape(8, 3)
        box = bounds[:, corners_box, np.arange(3)]                                # (m, 8, 3)
        world = np.einsum("mij,mkj->mki", lin, box) + scene.part_transforms[:, None, :3, 3]
        R, t = self.T_world_cam[:3, :3], self.T_world_cam[:3, 3]
        self._corners_cam = (world - t) @ R                                        # (m, 8, 3)
        # The six faces as half-spaces ``n · x ≤ c`` of the camera frame (outward n):
        # box coordinate a of a camera point x is ``(A R)[a] · x + A[a] · (t − t_part)``.
        A = np.linalg.inv(lin)
        AR = A @ R                                                                 # (m, 3, 3)
        offset = np.einsum("mij,mj->mi", A, t - scene.part_transforms[:, :3, 3])   # (m, 3)
        self._face_n = np.concatenate([AR, -AR], axis=1).reshape(-1, 3)            # (6m, 3)
        self._face_c = np.concatenate([bounds[:, 1] - offset, offset - bounds[:, 0]], axis=1).ravel()
        self._face_part = np.repeat(np.arange(len(lin)), 6)
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        corner_px = np.array([[0, 0], [self.width - 1, 0], [0, self.height - 1], [self.width - 1, self.height - 1]])
        #: the longest ray direction (z = 1) through the image: |P| <= z · this
        self._ray_len = float(np.max(np.hypot(np.hypot((corner_px[:, 0] - cx) / fx, (corner_px[:, 1] - cy) / fy), 1.0)))

    def hidden(self, T_cam_centre: np.ndarray, rows: np.ndarray, cols: np.ndarray, z: np.ndarray,
               offset_m: float = RAY_OFFSET_M) -> np.ndarray:
        """``(n,) bool``: whether the surface points at pixels ``(rows, cols)`` ``(n,)``
        (sorted by pixel for speed) with planar depths ``z (n,)`` m cannot see the centre
        of ``T_cam_centre (4, 4)`` (its pose in the camera frame)."""
        n = len(rows)
        if self.scene.mesh is None or n == 0:
            return np.zeros(n, dtype=bool)
        z = np.asarray(z, dtype=np.float64)
        cast = np.flatnonzero(self.cast_mask(T_cam_centre, rows, cols, z, offset_m))
        blocked = np.zeros(n, dtype=bool)
        blocked[cast] = self._cast(T_cam_centre, rows[cast], cols[cast], z[cast], offset_m)
        return blocked

    def cast_mask(self, T_cam_centre: np.ndarray, rows: np.ndarray, cols: np.ndarray, z: np.ndarray,
                  offset_m: float = RAY_OFFSET_M) -> np.ndarray:
        """``(n,) bool``: the rays :meth:`hidden` casts (all where the box test does not
        apply); the others provably hit nothing."""
        z = np.asarray(z, dtype=np.float64)
        b = np.asarray(T_cam_centre, dtype=np.float64)[:3, 3]
        if self.prefilter and len(rows) >= self.min_rays and abs(b[1]) < 1e-9 and abs(b[2]) < 1e-9 \
                and abs(self.K[0, 1]) < 1e-12:
            self._prepare_boxes()
            if self.prefilter:
                return self._may_hit(b, rows, cols, z, offset_m)
        return np.ones(len(rows), dtype=bool)

    def _cast(self, T_cam_centre, rows, cols, z, offset_m) -> np.ndarray:
        """The reference: one ray per point (a point on a surface facing away from the centre
        is hidden: its ray starts inside the solid and leaves through it)."""
        K, T = self.K, self.T_world_cam
        P_cam = np.stack([(cols - K[0, 2]) / K[0, 0] * z, (rows - K[1, 2]) / K[1, 1] * z, z], axis=1)
        P_world = P_cam @ T[:3, :3].T + T[:3, 3]
        origins, dirs, dist = _shadow_rays((T @ T_cam_centre)[:3, 3], P_world, offset_m)
        return _blocked(self.scene, origins, dirs, dist, offset_m)

    def _may_hit(self, b: np.ndarray, rows, cols, z, offset_m) -> np.ndarray:
        """``(n,) bool``: rays that may meet a grown part box; the others hit nothing.
        ``b (3,)``: the centre in the camera frame, on its x axis."""
        K, n = self.K, len(rows)
        X, Y, Z = np.moveaxis(self._corners_cam - b, -1, 0)   # (m, 8) each: the centre's axes are the camera's
        z_near = Z.min(axis=1)
        in_front = z_near > 1e-9                             # else the box reaches behind the centre
        with np.errstate(divide="ignore", invalid="ignore"):
            xs, ys = K[0, 0] * X / Z + K[0, 2], K[1, 1] * Y / Z + K[1, 2]
        # (per row from the rays' first to their last: ``rows - v0`` indexes them)
        v0, v1 = int(rows.min()), int(rows.max())
        lo, hi = _row_intervals(np.where(in_front[:, None], xs, 0.0), np.where(in_front[:, None], ys, 0.0), v0, v1)
        # (1e-6 px: rounding of this projection; the box margin covers the geometry)
        lo[in_front] -= 1e-6
        hi[in_front] += 1e-6
        lo[~in_front], hi[~in_front] = -np.inf, np.inf       # no projection: every row, every column
        # The faces the centre is outside of, with n · r = α u + β v + γ per pixel.
        faces = np.flatnonzero(self._face_n @ b > self._face_c)
        nf = self._face_n[faces]
        alpha, beta = nf[:, 0] / K[0, 0], nf[:, 1] / K[1, 1]
        tests = dict(z_near=z_near, lo=lo, hi=hi, v0=v0, face_part=self._face_part[faces], alpha=alpha, beta=beta,
                     gamma=nf[:, 2] - alpha * K[0, 2] - beta * K[1, 2], nb=nf @ b, c=self._face_c[faces],
                     offset=offset_m / (z.max() * self._ray_len + np.linalg.norm(b)))
        landing = cols - K[0, 0] * b[0] / z                  # column of the ray's point in the centre's view
        parts = np.flatnonzero(z_near < z.max())
        if len(parts) * n <= self.DENSE_LIMIT:
            return self._meets(tests, parts, rows, cols, z, landing).any(axis=0)
        # Many rays: the parts whose landing intervals are narrow are painted into a grid of
        # landing bins per row holding the nearest such part's depth; a ray may meet one of
        # them only if it is deeper than its cell. The wide parts (a support, a wall: the
        # rays start on them) are tested one by one against every ray, leaving tests too.
        L0 = float(landing.min())
        n_bins = int(np.floor((float(landing.max()) - L0) * self.BINS_PER_PX)) + 1
        L1 = L0 + n_bins / self.BINS_PER_PX
        with np.errstate(invalid="ignore"):                  # (inf − inf of empty rows: no span)
            span = np.nan_to_num(np.minimum(hi, L1) - np.maximum(lo, L0), nan=0.0).clip(0.0, None)
        wide = ~in_front | (span.sum(axis=1) * self.BINS_PER_PX > 0.1 * n_bins * (v1 - v0 + 1))
        may = np.zeros(n, dtype=bool)
        for k in parts[wide[parts]]:
            may |= self._meets(tests, np.array([k]), rows, cols, z, landing)[0]
        narrow = parts[~wide[parts]]
        if len(narrow):
            grid = np.full((v1 - v0 + 1) * n_bins, np.inf)
            for k in narrow[np.argsort(-z_near[narrow])]:    # nearest last: each cell keeps the minimum
                r = np.flatnonzero(lo[k] <= hi[k])
                b_lo = np.floor((lo[k, r] - L0) * self.BINS_PER_PX).clip(0, n_bins - 1).astype(np.int64)
                b_hi = np.floor((hi[k, r] - L0) * self.BINS_PER_PX).clip(-1, n_bins - 1).astype(np.int64)
                keep = (hi[k, r] >= L0) & (lo[k, r] <= L1)
                cells = _ranges(r[keep] * n_bins + b_lo[keep], r[keep] * n_bins + b_hi[keep] + 1)
                grid[cells] = z_near[k]
            cell = (rows - v0) * n_bins + np.floor((landing - L0) * self.BINS_PER_PX).astype(np.int64)
            may |= z > grid[cell]
        return may

    @staticmethod
    def _leaves(tests: dict, faces: np.ndarray, rows, cols, z) -> np.ndarray:
        """``(len(faces), n) bool``: rays that start outside each face (an index into the
        faces of ``tests``) and move away from it."""
        nP = z * (tests["alpha"][faces, None] * cols + (tests["beta"][faces, None] * rows + tests["gamma"][faces, None]))
        away = tests["nb"][faces, None] - nP
        return (away >= 0) & (nP - tests["c"][faces, None] + tests["offset"] * away > 0)

    def _meets(self, tests: dict, parts: np.ndarray, rows, cols, z, landing) -> np.ndarray:
        """``(len(parts), n) bool``: whether each ray may meet each part's grown box: the
        box is nearer than the ray's point, covers its landing point (rectified centre
        ``tests["b"]``) and the ray does not leave it through a face.

        Leaving a face ``n · x ≤ c``: with ``P = z r`` (r the pixel's ray) the ray starts
        at ``P + offset d`` and ``n · d = (n · b − n · P) / |b − P|``, so it starts
        outside and moves away if ``n · b − n · P ≥ 0`` and ``n · P − c + offset
        (n · b − n · P) / reach > 0`` (``reach``: a bound on ``|b − P|``)."""
        meet = z > tests["z_near"][parts, None]
        r = rows - tests["v0"]
        meet &= landing >= tests["lo"][parts[:, None], r]
        meet &= landing <= tests["hi"][parts[:, None], r]
        if len(parts) == 1:   # leaving tests only for the rays still meeting the box
            faces = np.flatnonzero(tests["face_part"] == parts[0])
            if len(faces):
                still = np.flatnonzero(meet[0])
                meet[0, still[self._leaves(tests, faces, rows[still], cols[still], z[still]).any(axis=0)]] = False
            return meet
        row_of = np.searchsorted(parts, tests["face_part"])   # each face's row in ``meet``
        mine = (row_of < len(parts)) & (parts[np.minimum(row_of, len(parts) - 1)] == tests["face_part"])
        faces = np.flatnonzero(mine)
        if len(faces):
            leaves = self._leaves(tests, faces, rows, cols, z)
            for i, f in enumerate(faces):
                meet[row_of[f]] &= ~leaves[i]
        return meet


def near_nearer_surface(depth: np.ndarray, margin_px: int = 2, rel_tol: float = 0.01) -> np.ndarray:
    """``(h, w) bool``: pixels with a surface nearer by ``rel_tol`` of their depth within
    ``margin_px`` (the foot of every depth step)."""
    import cv2

    z = np.asarray(depth, dtype=np.float32)
    zz = np.where(z > 0, z, np.float32(np.inf))
    k = np.ones((2 * margin_px + 1, 2 * margin_px + 1), np.uint8)
    return (z > 0) & (cv2.erode(zz, k, borderType=cv2.BORDER_REPLICATE) < z * (1.0 - rel_tol))


def shadow_candidates_many(depth: np.ndarray, K: np.ndarray, offsets_cam, rel_tol: float = 0.01,
                           margin_px: int = 2, steps: np.ndarray | None = None) -> list[np.ndarray]:
    """``k`` masks ``(h, w) bool``, one per centre in ``offsets_cam`` (``(k, 3)`` m, camera
    frame; the work that does not depend on the centre is shared): pixels of a depth map
    ``(h, w)`` m that *could* be hidden from that centre; everything else is certainly
    visible from it, so only candidates need rays. Occluders the camera itself cannot see
    are not considered.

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
    K = np.asarray(K, dtype=np.float64)
    out: list[np.ndarray] = []
    if not np.any(valid):
        return [np.zeros(z.shape, dtype=bool) for _ in offsets_cam]
    shared = None  # the rows with a depth step, computed for the first rectified centre
    for offset in offsets_cam:
        b = np.asarray(offset, dtype=np.float64)
        if not (abs(b[1]) < 1e-9 and abs(b[2]) < 1e-9 and abs(K[0, 1]) < 1e-12):
            z_min = float(z[valid].min())
            wx = int(np.ceil(K[0, 0] * abs(b[0]) / z_min)) + 1
            wy = int(np.ceil(K[1, 1] * abs(b[1]) / z_min)) + 1
            zz = np.where(valid, z, np.float32(np.inf))
            near = cv2.erode(zz, np.ones((2 * wy + 1, 2 * wx + 1), np.uint8), borderType=cv2.BORDER_REPLICATE)
            out.append(valid & (near < z * (1.0 - rel_tol)))
            continue
        if abs(b[0]) < 1e-12:
            out.append(np.zeros(z.shape, dtype=bool))
            continue
        if shared is None:
            if steps is None:
                steps = near_nearer_surface(z, margin_px, rel_tol)
            # Only rows with a depth step can hold a hidden pixel: an occluder on the row
            # ends in a step (its silhouette) between itself and what it hides.
            rows = np.flatnonzero(steps.any(axis=1))
            vr = valid[rows]
            shared = (rows, vr, ~vr, np.where(vr, z[rows], np.float32(1.0)), np.arange(z.shape[1], dtype=np.float32))
        rows, vr, background, z_rows, u = shared
        hidden = np.zeros(z.shape, dtype=bool)
        if len(rows) == 0:
            out.append(hidden)
            continue
        # Column a point lands on in the displaced view (background pixels: never occluders).
        land = np.float32(K[0, 0] * b[0]) / z_rows
        np.subtract(u, land, out=land)
        np.copyto(land, np.float32(np.inf if b[0] > 0 else -np.inf), where=background)
        # (fmin / fmax: ``land`` holds no NaN, and their running extrema are ~1.5x faster
        # than minimum / maximum's, which test for NaN.)
        if b[0] > 0:   # occluders lie to the right and land at or left of the point
            after = np.fmin.accumulate(land[:, ::-1], axis=1)[:, ::-1]
            hidden[rows, :-1] = after[:, 1:] < land[:, :-1] + np.float32(0.5)
        else:          # mirror image: occluders to the left land at or right of it
            before = np.fmax.accumulate(land, axis=1)
            hidden[rows, 1:] = before[:, :-1] > land[:, 1:] - np.float32(0.5)
        hidden[rows] &= vr
        if margin_px > 0:
            k = np.ones((2 * margin_px + 1, 2 * margin_px + 1), np.uint8)
            hidden = cv2.dilate(hidden.view(np.uint8), k).view(bool) | steps
        out.append(hidden & valid)
    return out
