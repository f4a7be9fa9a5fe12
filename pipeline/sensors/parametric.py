"""Parametric stereo depth: a fast numpy model of what a D4xx-like active stereo camera
measures, computed from the ground-truth depth and the scene geometry (no extra render).

Per RGB pixel with a ground-truth surface point ``P``:

1. edge effects on the true depth: background pixels next to a depth step take the
   foreground depth (edge fattening, ``edge_fattening_px`` ≈ the probability for the
   first pixel) or a depth between both (flying pixels, ``flying_pixel_fraction``);
2. disparity in the IR pair ``d = fx_ir · B / z_left`` (full IR resolution), plus Gaussian
   noise ``σ_d`` and quantization to ``subpixel_px``; the measured point moves along the
   left-IR ray, so depth noise is ``σ_z = z² σ_d / (fx_ir · B)``;
3. invalid (0) where ``d`` leaves the search range (nearer than ``fx_ir · B / search``),
   beyond the maximum depth, outside the field of view of either IR camera or the
   projector (hence the D4xx's band without depth on the left), where the left IR camera,
   the right IR camera or the projector cannot see ``P`` (occlusion shadows, ray cast),
   and at grazing incidence (``grazing_angle_deg``);
4. output quantized to ``unit_m`` and registered to the RGB frame (it *is* computed per
   RGB pixel, so registration is exact).
"""
from __future__ import annotations

import dataclasses
import functools
import os

import numpy as np

from ..core.errors import InputError
from ..core.frames import invert_transform
from .profile import load_profile
from .shadows import ShadowCaster, near_nearer_surface, shadow_candidates_many


def one_sided_gradient(depth: np.ndarray, axis: int) -> np.ndarray:
    """``∂z/∂u`` (axis 1) or ``∂z/∂v`` (axis 0) of a depth map ``(h, w)`` m per pixel, from
    the neighbour with the smaller depth change, so a surface next to a depth step keeps
    its own slope."""
    z = np.asarray(depth, dtype=np.float32)
    n = z.shape[axis]

    def along(a, b):  # the slice a:b along ``axis``
        return tuple(slice(a, b) if i == axis else slice(None) for i in range(z.ndim))

    if n < 3:
        fwd = np.diff(z, axis=axis, append=np.take(z, [-1], axis=axis))
        bwd = np.diff(z, axis=axis, prepend=np.take(z, [0], axis=axis))
        return np.where(np.abs(fwd) <= np.abs(bwd), fwd, bwd)
    # One difference serves both sides: fwd[i] = d[i], bwd[i] = d[i - 1] inside; at the
    # two ends the missing side is z - z, as with a replicated border.
    d = np.diff(z, axis=axis)
    a = np.abs(d)
    g = np.empty_like(z)
    inner = g[along(1, -1)]
    inner[...] = d[along(0, -1)]
    np.copyto(inner, d[along(1, None)], where=a[along(1, None)] <= a[along(0, -1)])
    first, last = z[along(0, 1)], z[along(-1, None)]
    d0, d1 = d[along(0, 1)], d[along(-1, None)]
    zero0, zero1 = first - first, last - last
    g[along(0, 1)] = np.where(np.abs(d0) <= np.abs(zero0), d0, zero0)
    g[along(-1, None)] = np.where(np.abs(zero1) <= np.abs(d1), zero1, d1)
    return g


@functools.lru_cache(maxsize=8)
def _ray_terms(K_key: tuple, h: int, w: int):
    """``r_x (1, w)``, ``r_y (h, 1)`` and ``|r|² (h, w)`` float32 of the pixel rays of a
    camera (``K_key``: its ``K`` flattened); cached, read-only: every frame shares them."""
    K = np.asarray(K_key, dtype=np.float64).reshape(3, 3)
    rx = ((np.arange(w) - K[0, 2]) / K[0, 0]).astype(np.float32)[None, :]
    ry = ((np.arange(h) - K[1, 2]) / K[1, 1]).astype(np.float32)[:, None]
    r2 = rx * rx + ry * ry + np.float32(1.0)
    for a in (rx, ry, r2):
        a.setflags(write=False)
    return rx, ry, r2


def _normal_terms(depth: np.ndarray, K: np.ndarray):
    """``|n|²`` and ``|r|²`` ``(h, w) float32`` of :func:`incidence_cos` (``cos = z / (|n| |r|)``).
    (In place, each value gets the float32 operations of ``n_z = f_x z_u r_x + f_y z_v
    r_y + z``, ``|n|² = (f_x z_u)² + (f_y z_v)² + n_z²`` in this order.)"""
    z = np.asarray(depth, dtype=np.float32)
    h, w = z.shape
    K = np.asarray(K, dtype=np.float64)
    rx, ry, r2 = _ray_terms(tuple(K.ravel()), h, w)
    gx = one_sided_gradient(z, 1)
    gx *= np.float32(K[0, 0])
    gy = one_sided_gradient(z, 0)
    gy *= np.float32(K[1, 1])
    nz = gx * rx
    nz += gy * ry
    nz += z
    gx *= gx
    gy *= gy
    gx += gy
    nz *= nz
    gx += nz
    return gx, r2


def incidence_cos(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``(h, w) float32``: cosine between each pixel's viewing ray and the surface normal
    of a planar depth map ``(h, w)`` m (pinhole ``K (3, 3)``), 0 where there is no surface.

    With ``r = ((u − cx)/fx, (v − cy)/fy, 1)`` and ``P = z r`` the normal is
    ``n ∝ (−fx z_u, −fy z_v, fx z_u r_x + fy z_v r_y + z)`` and ``n · r = z``.
    """
    z = np.asarray(depth, dtype=np.float32)
    n2, r2 = _normal_terms(z, K)
    return np.where(z > 0, z / np.maximum(np.sqrt(n2 * r2), 1e-20), 0.0).astype(np.float32)


def grazing_mask(depth: np.ndarray, K: np.ndarray, max_angle_deg: float) -> np.ndarray:
    """``(h, w) bool``: surface pixels seen more than ``max_angle_deg`` from their normal
    (:func:`incidence_cos` below ``cos(max_angle)``, compared squared: no square roots)."""
    z = np.asarray(depth, dtype=np.float32)
    n2, r2 = _normal_terms(z, K)
    c2 = np.float32(np.cos(np.deg2rad(float(max_angle_deg))) ** 2)
    n2 *= c2
    n2 *= r2                                  # c2 · n2 · r2
    return (z > 0) & (z * z < n2)


@functools.lru_cache(maxsize=32)
def _view_from_left(T_left_x_bytes: bytes) -> tuple[np.ndarray, bool]:
    """``T_x_left (4, 4)`` (read-only) of a view at ``T_left_x`` (its float64 bytes) and
    whether it is a pure translation (cached: a profile's views are fixed)."""
    T = invert_transform(np.frombuffer(T_left_x_bytes, dtype=np.float64).reshape(4, 4))
    T.setflags(write=False)
    return T, bool(np.allclose(T[:3, :3], np.eye(3)))


def edge_effects(depth: np.ndarray, rng: np.random.Generator, fattening: float, flying_fraction: float,
                 jump_m: float) -> np.ndarray:
    """Depth ``(h, w) float32`` m with stereo edge artifacts: a pixel whose 3x3
    neighbourhood holds a surface nearer by more than ``jump_m`` (or that has no surface)
    takes that foreground depth with probability ``min(fattening, 1)`` (edge fattening of
    ``fattening`` px on average), else with probability ``flying_fraction`` a depth drawn
    uniformly between foreground and background (flying pixel)."""
    import cv2

    z = np.asarray(depth, dtype=np.float32)
    zz = np.where(z > 0, z, np.float32(np.inf))
    fg = cv2.erode(zz, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)
    edge = np.flatnonzero(np.isfinite(fg) & (fg < zz - np.float32(jump_m)))
    out = z.copy()
    if len(edge) == 0:
        return out
    z_bg, z_fg = z.ravel()[edge], fg.ravel()[edge]
    u, t = rng.random(len(edge)), rng.random(len(edge))
    p_fat = min(max(float(fattening), 0.0), 1.0)
    fat = u < p_fat
    fly = ~fat & (u < p_fat + (1.0 - p_fat) * float(flying_fraction)) & (z_bg > 0)
    new = np.where(fat, z_fg, np.where(fly, z_fg + t * (z_bg - z_fg), z_bg))
    out.ravel()[edge] = new
    return out


def geometry_key(spec) -> str | None:
    """What :func:`pipeline.geometry.spec_geometry.raycast_scene_for_spec` builds the scene from:
    every field of the objects and the support but their materials, and the version
    (inode, size, mtime) of each catalog mesh file; ``None`` if one cannot be read."""
    parts = []
    for obj in list(spec.objects) + ([spec.support] if spec.support is not None else []):
        d = dataclasses.asdict(obj)
        d.pop("material", None)
        path = d.get("mesh_path")
        if path is not None:
            try:
                st = os.stat(path)
            except OSError:
                return None
            d["mesh_version"] = (st.st_ino, st.st_size, st.st_mtime_ns)
        parts.append(d)
    return repr(parts)


class ParametricStereoDepth:
    """The ``parametric`` depth model (see the module docstring).

    ``profile``: path, mapping or ``None`` (D415); ``shadows``: ray-cast occlusion
    shadows from the scene geometry (``True``) or skip them.
    """

    name = "parametric"
    needs_passes: tuple = ()

    def __init__(self, profile=None, shadows: bool = True, **_):
        self.profile = load_profile(profile)
        self.shadows = bool(shadows)

    def ir_spec(self, spec):
        """``None``: the parametric model computes from ground truth, no IR pair rendered."""
        return None

    def _left_ray_factors(self, K: np.ndarray, h: int, w: int) -> np.ndarray:
        """``(3, h·w) float32``: ``R r`` per RGB pixel (``r`` its ray at z = 1, ``R`` the
        RGB → left IR rotation), so that ``P_left = z · factor + t`` (cached per camera:
        every frame of a dataset shares it)."""
        key = (tuple(np.asarray(K, dtype=np.float64).ravel()), h, w)
        if getattr(self, "_ray_cache", (None,))[0] != key:
            rx = np.broadcast_to((np.arange(w) - K[0, 2]) / K[0, 0], (h, w)).ravel()
            ry = np.broadcast_to(((np.arange(h) - K[1, 2]) / K[1, 1])[:, None], (h, w)).ravel()
            rays = np.stack([rx, ry, np.ones_like(rx)])
            self._ray_cache = (key, (self.profile.T_left_rgb[:3, :3] @ rays).astype(np.float32))
        return self._ray_cache[1]

    @staticmethod
    def _and_in_views(ok: np.ndarray, P_left: np.ndarray, views) -> None:
        """``ok (n,) bool &=`` whether points ``(3, n)`` of the left IR frame lie inside the
        image of each view ``(T_left_x, K_x, (w, h), rows)``: the camera (or projector) at
        ``T_left_x`` with intrinsics ``K_x`` (pixel edges at ±0.5; ``rows=False`` skips
        the vertical test, e.g. for the right camera of a rectified pair, whose rows are
        the left camera's).

        ``fx X`` is compared with ``(edge − cx) Z`` (no division). Views that differ by a
        shift in x only (the D4xx's cameras and projector) share ``Z``, and usually their
        image bounds, so each product of ``Z`` with a bound is computed once.
        """
        f = np.float32
        shared: dict[tuple, np.ndarray] = {}  # (what, z key[, factor]) -> an array shared by views

        def times_z(Z, z_key, c):
            key = (z_key, float(c))
            if key not in shared:
                shared[key] = c * Z
            return shared[key]

        for i_view, (T_left_x, K_x, (w, h), rows) in enumerate(views):
            z_key: float | tuple[str, int]  # a plain offset is shared between views, a rotation is not
            T, shift_only = _view_from_left(np.asarray(T_left_x, dtype=np.float64).tobytes())
            if shift_only:                           # the usual case: only a translation
                X, Y, Z = (P_left[i] + f(T[i, 3]) if T[i, 3] else P_left[i] for i in range(3))
                z_key = float(T[2, 3])
            else:
                X, Y, Z = T[:3, :3].astype(f) @ P_left + T[:3, 3:4].astype(f)
                z_key = ("view", i_view)
            if ("positive", z_key) not in shared:
                shared[("positive", z_key)] = Z > 1e-6
                ok &= shared[("positive", z_key)]
            fX = f(K_x[0, 0]) * X
            ok &= fX >= times_z(Z, z_key, f(-0.5 - K_x[0, 2]))
            ok &= fX < times_z(Z, z_key, f(w - 0.5 - K_x[0, 2]))
            if rows:
                fY = f(K_x[1, 1]) * Y
                ok &= fY >= times_z(Z, z_key, f(-0.5 - K_x[1, 2]))
                ok &= fY < times_z(Z, z_key, f(h - 0.5 - K_x[1, 2]))

    def simulate(self, frame, spec, rng: np.random.Generator) -> np.ndarray:
        """Measured depth ``(h, w) float32`` m in the RGB camera (``spec.camera``), 0 = invalid."""
        p = self.profile
        par, dep = p["parametric"], p["depth"]
        K = np.asarray(spec.camera.K, dtype=np.float64)
        z_true = np.asarray(frame.depth, dtype=np.float32)
        if z_true.shape != (int(spec.camera.height), int(spec.camera.width)):
            raise InputError(f"{spec.key}: ground-truth depth is {z_true.shape[1]}x{z_true.shape[0]}, "
                             f"the spec's camera {spec.camera.width}x{spec.camera.height}")

        z = edge_effects(z_true, rng, par["edge_fattening_px"], par["flying_pixel_fraction"], par["depth_jump_m"])
        h, w = z.shape
        idx = np.flatnonzero(z > 0)          # work on surface pixels only (float32 suffices:
        zv = z.ravel()[idx]                  # 1e-7 relative is < 1 µm at 10 m)
        # Each point in the left IR (depth) frame: P_left = R P + t with P = z r.
        T_left_rgb = p.T_left_rgb
        # (np.take keeps the rows contiguous; a fancy index [:, idx] returns them strided,
        # which slows every later row operation several-fold. In place, row by row: the
        # same z · factor + t as one expression, without its temporaries.)
        factors = self._left_ray_factors(K, h, w)
        t_left = T_left_rgb[:3, 3].astype(np.float32)
        P_left = np.empty((3, len(idx)), dtype=np.float32)
        for i in range(3):
            np.take(factors[i], idx, out=P_left[i])
            P_left[i] *= zv
            P_left[i] += t_left[i]
        z_left = P_left[2]
        ok = z_left > 1e-6
        # Inside both IR images and the projector's pattern; the right image's edge is what
        # leaves the D4xx's band without depth on the left of the depth image.
        ir_size = (p["ir"]["width"], p["ir"]["height"])
        proj = p["projector"]
        self._and_in_views(ok, P_left, [
            (np.eye(4), p.K_ir(), ir_size, True),
            (p.T_left_right, p.K_ir(), ir_size, False),  # rectified pair
            (p.T_left_projector, p.K_projector(), (proj["width"], proj["height"]), True),
        ])

        # Disparity noise and quantization at the full IR resolution. (In place: each value
        # gets the same float32 operations, in the same order, as written out in full.)
        fB = np.float32(p.fx_ir * p.baseline_m)
        d = np.where(ok, z_left, np.float32(1.0))
        np.divide(fB, d, out=d)                                    # d = fB / z_left
        noise = rng.standard_normal(len(idx), dtype=np.float32)
        noise *= np.float32(dep["sigma_disparity_px"])
        d += noise
        q = np.float32(dep["subpixel_px"])
        d /= q
        np.rint(d, out=d)
        d *= q                                                     # d = rint(d / q) q
        ok &= (d > 0) & (d <= np.float32(dep["disparity_search_px"]))
        z_left_meas = np.where(ok, d, np.float32(1.0))
        np.divide(fB, z_left_meas, out=z_left_meas)
        ok &= z_left_meas <= np.float32(p.max_depth_m)

        # The measured point lies on the left-IR ray, P' = c + s (P − c) with c the left IR
        # centre in the RGB frame, so its RGB depth is c_z + s (z − c_z).
        c_z = np.float32(invert_transform(T_left_rgb)[2, 3])
        z_meas = np.where(ok, z_left, np.float32(1.0))
        np.divide(z_left_meas, z_meas, out=z_meas)                 # s
        z_meas *= zv - c_z
        z_meas += c_z
        ok &= z_meas > 0
        z_meas[~ok] = 0.0
        z_out = np.zeros(h * w, dtype=np.float32)
        z_out[idx] = z_meas
        z_out = z_out.reshape(h, w)
        valid = z_out > 0

        # Grazing incidence on the true surface (judged from the RGB viewpoint: the IR
        # cameras are a few centimetres away, which changes the angle negligibly).
        valid &= ~grazing_mask(z_true, K, par["grazing_angle_deg"])

        if self.shadows:
            valid &= ~self.shadow_mask(z_true, spec, where=valid)
        unit = np.float32(dep["unit_m"])
        z_out /= unit
        np.rint(z_out, out=z_out)
        z_out *= unit
        z_out[~valid] = 0.0
        return z_out

    def _raycast_scene(self, spec):
        """The spec's :class:`pipeline.geometry.raycast.RaycastScene`, kept while the geometry stays
        the same (the views of one scene): building it and its BVH costs several ms."""
        from ..geometry.spec_geometry import raycast_scene_for_spec

        key = geometry_key(spec)
        cached = getattr(self, "_scene_cache", None)
        if key is None or cached is None or cached[0] != key:
            cached = (key, raycast_scene_for_spec(spec))
            self._scene_cache = cached
        return cached[1]

    def shadow_mask(self, depth: np.ndarray, spec, scene=None, exhaustive: bool = False,
                    where: np.ndarray | None = None) -> np.ndarray:
        """``(h, w) bool``: RGB pixels whose true surface point the left IR camera, the
        right IR camera or the projector cannot see (ray cast against the spec's geometry,
        ``scene``: its :class:`pipeline.geometry.raycast.RaycastScene` if already built).

        Rays are cast only from the pixels :func:`shadow_candidates_many` flags (the depth map
        says they may be hidden), not again from pixels an earlier centre already hides,
        and only where they can meet a part of the scene (:class:`ShadowCaster`);
        ``where (h, w) bool`` limits the test to those pixels (the others come back
        False). ``exhaustive`` casts one ray from every surface pixel to every centre (the
        reference the pre-tests are checked against)."""
        p = self.profile
        K = np.asarray(spec.camera.K, dtype=np.float64)
        T_world_rgb = np.asarray(spec.camera.T_world_cam, dtype=np.float64)
        T_rgb_left = invert_transform(p.T_left_rgb)
        scene = self._raycast_scene(spec) if scene is None else scene
        h, w = depth.shape
        shadow = np.zeros((h, w), dtype=bool)
        caster = ShadowCaster(scene, K, T_world_rgb, (h, w), prefilter=not exhaustive)
        todo = depth > 0 if where is None else (depth > 0) & where
        # The widest baseline first: the pixels it hides need no ray to the other centres.
        T_rgb_centres = [T_rgb_left @ T_left_x for T_left_x in (p.T_left_right, p.T_left_projector, np.eye(4))]
        if exhaustive:
            candidates = [todo] * len(T_rgb_centres)
        else:
            candidates = shadow_candidates_many(depth, K, [T[:3, 3] for T in T_rgb_centres], steps=near_nearer_surface(depth))
        for T_rgb_x, cand in zip(T_rgb_centres, candidates):
            if not exhaustive:
                cand &= todo
                cand &= ~shadow
            flat = np.flatnonzero(cand)
            if len(flat) == 0:
                continue
            rows, cols = np.divmod(flat, w)  # (10x faster than a 2-D nonzero)
            hidden = caster.hidden(T_rgb_x, rows, cols, depth.ravel()[flat])
            shadow.ravel()[flat[hidden]] = True
        return shadow
