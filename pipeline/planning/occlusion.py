"""Occluders placed between camera and target until a visible fraction is measured.

Visibility is BOP's: visible pixels of the target / pixels of its full silhouette
(not cut by the image border, :func:`pipeline.geometry.silhouette.full_silhouette`).
It is *measured* by ray casting the target's silhouette pixels against the occluder
(and the support surface), never estimated.

Placement: one occluder per occluded frame, like a neighbouring object in BOP clutter —
preferably another ``catalog`` object (its own textures, its natural size when that is
a neighbour's), else a ``box`` or ``cylinder`` block (depth 0.5–1 × its width, not a
slab) with a textured procedural material (:func:`.materials.fit_to_object`). Sizes are
relative to the target: ``size_factor`` target bounding diameters, never above
``max_size_factor`` but for the last resort below (the recipe's ``occluders``,
:class:`.recipe_schema.OccluderSettings`).

* **grounded** (preferred): the occluder stands on the support right in front of the
  target (its far face a ``gap`` from the target's bounding sphere), so it is at about
  the target's distance from the camera; tall enough to hide the target's top if the
  size cap allows;
* **floating**: the last two tries, or when the camera is too steep for a block to
  stand between the target and the camera's foot point: the occluder hovers on the
  line of sight at the target's distance, facing the camera (lifted clear of the
  support if it would dip into it); the very last try is a box grown past the cap.

The occluder then slides sideways (perpendicular to the view, parallel to the ground)
by ``s`` metres; visibility grows from ``vis(0)`` (centred) to the unoccluded value, and
bisection on ``s`` finds the target within the tolerance. A too-small occluder grows
(× ``growth``) and another shape is tried; after ``max_attempts`` the closest result is
kept and the frame is flagged ``reached = False`` (the dataset report lists it).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import trimesh

from ..core.errors import InputError
from ..core.frames import invert_transform, make_transform
from ..geometry.raycast import RaycastScene, release_mesh
from ..geometry.silhouette import full_silhouette
from ..geometry.spec_geometry import primitive_mesh
from ..scene.scene_spec import MaterialSpec, ObjectSpec
from .materials import fit_to_object
from .recipe_schema import OccluderSettings, VisibilitySettings


@dataclass
class TargetView:
    """The target as one camera sees it, everything in world coordinates.

    ``K (3, 3)``, ``T_world_cam (4, 4)``; ``rows, cols (n,)``: in-image pixels where the
    target is the first surface hit without occluders (support surface considered);
    ``dirs (n, 3)``: their world ray directions scaled so the ray parameter equals planar
    depth; ``depth (n,)`` m: the target's planar depth there; ``count_all``: its full
    silhouette pixels; ``base_visibility``: ``n / count_all``.
    """

    K: np.ndarray
    T_world_cam: np.ndarray
    width: int
    height: int
    rows: np.ndarray
    cols: np.ndarray
    dirs: np.ndarray
    depth: np.ndarray
    count_all: int

    @property
    def base_visibility(self) -> float:
        return len(self.rows) / self.count_all if self.count_all else 0.0

    @property
    def eye(self) -> np.ndarray:
        return np.asarray(self.T_world_cam, dtype=np.float64)[:3, 3]


@dataclass
class OccluderPlan:
    """Result of :func:`plan_occluder`. ``obj``: the occluder's spec (``None`` for an
    unoccluded frame); ``planned``: the visible fraction measured with it; ``mode``:
    ``none`` | ``grounded`` | ``floating``; ``attempts``: placements tried."""

    target: float
    planned: float
    reached: bool
    obj: ObjectSpec | None = None
    mode: str = "none"
    shape: str | None = None
    attempts: int = 0
    offset_m: float = 0.0
    info: dict = field(default_factory=dict)

    def tags(self) -> dict:
        """Plain-data record for ``spec.frame["tags"]``."""
        return {"visibility_target": float(self.target), "visibility_planned": float(self.planned),
                "visibility_reached": bool(self.reached), "occluder_mode": self.mode,
                "occluder_shape": self.shape, "occluder_attempts": int(self.attempts)}


def target_view(target_mesh: trimesh.Trimesh, T_world_target, K, T_world_cam, width: int, height: int,
                support: trimesh.Trimesh | None = None, scene: RaycastScene | None = None) -> TargetView:
    """Ray-cast the target (and the support, as an occluder) once for one camera.
    ``scene``: ``RaycastScene([target_mesh])``, built once for all of a target's views
    (default: built here)."""
    T_world_target = np.asarray(T_world_target, dtype=np.float64)
    T_world_cam = np.asarray(T_world_cam, dtype=np.float64)
    T_cam_target = invert_transform(T_world_cam) @ T_world_target
    sil = full_silhouette(scene if scene is not None else RaycastScene([target_mesh]), target_mesh.vertices, K,
                          T_cam_target[:3, :3], T_cam_target[:3, 3], width, height)
    rows, cols = np.nonzero(sil.mask)
    depth = sil.depth[rows, cols]
    Kinv = np.linalg.inv(np.asarray(K, dtype=np.float64))
    pix = np.stack([cols, rows, np.ones_like(cols)], axis=1).astype(np.float64)
    dirs = pix @ Kinv.T @ T_world_cam[:3, :3].T
    if support is not None and len(rows):
        t_sup = _hit_parameter(support, np.eye(4), T_world_cam[:3, 3], dirs)
        keep = ~(t_sup < depth - 1e-6)
        rows, cols, dirs, depth = rows[keep], cols[keep], dirs[keep], depth[keep]
    return TargetView(np.asarray(K, dtype=np.float64), T_world_cam, int(width), int(height),
                      rows, cols, dirs, depth, sil.count_all)


def _hit_parameter(mesh: trimesh.Trimesh, T_world_mesh, eye, dirs) -> np.ndarray:
    """Ray parameter ``(n,)`` of the first hit of rays ``eye + t dirs`` with ``mesh``
    placed by the rigid ``T_world_mesh``; ``inf`` where missed. The rays are moved into
    the mesh frame, so one BVH serves every placement."""
    T_inv = invert_transform(np.asarray(T_world_mesh, dtype=np.float64))
    o = T_inv[:3, :3] @ np.asarray(eye, dtype=np.float64) + T_inv[:3, 3]
    d = np.asarray(dirs, dtype=np.float64) @ T_inv[:3, :3].T
    t = np.full(len(d), np.inf)
    if len(d) == 0:
        return t
    tri = mesh.ray.intersects_first(np.broadcast_to(o, d.shape), d)
    hit = tri >= 0
    if hit.any():
        # Distance from the hit triangle's plane: cheaper than trimesh's hit locations.
        n = mesh.face_normals[tri[hit]]
        p0 = np.asarray(mesh.vertices)[np.asarray(mesh.faces)[tri[hit], 0]]  # (mesh.triangles: all of them)
        dd = d[hit]
        t[hit] = np.einsum("ij,ij->i", p0 - o, n) / np.einsum("ij,ij->i", dd, n)
    return t


def visibility_with(view: TargetView, mesh: trimesh.Trimesh, T_world_mesh) -> float:
    """Visible fraction of the target with ``mesh`` at the rigid pose ``T_world_mesh``."""
    if view.count_all == 0:
        return 0.0
    t = _hit_parameter(mesh, T_world_mesh, view.eye, view.dirs)
    visible = ~(t < view.depth - 1e-6)
    return float(visible.sum()) / view.count_all


@dataclass
class _Family:
    """A one-parameter family of occluder placements ``T(s) = T0`` shifted by ``s · axis``."""

    mesh: trimesh.Trimesh
    T0: np.ndarray
    axis: np.ndarray
    s_max: float
    mode: str
    size: list
    scale: float = 1.0

    def at(self, s: float) -> np.ndarray:
        T = self.T0.copy()
        T[:3, 3] += s * self.axis
        return T


def _frame_facing(u: np.ndarray, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """Rotation ``(3, 3)`` with columns (lateral, up', u): local z along ``u``."""
    up = np.asarray(up, dtype=np.float64)
    a = np.cross(-u, up)
    if np.linalg.norm(a) < 1e-9:
        a = np.array([1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    y = np.cross(u, a)
    return np.stack([a, y / np.linalg.norm(y), u], axis=1)


def _ground_room(view: TargetView, center: np.ndarray, radius: float, params: OccluderSettings) -> float:
    """Metres left, along the ground towards the camera, for an occluder standing in
    front of the target beyond the minimal block depth (negative: too steep a view)."""
    eye = view.eye
    hv = eye - center
    hv[1] = 0.0
    return _grounded_room(float(np.linalg.norm(hv)), radius, params) - 2.0 * radius * params.size_factor[0] * params.aspect[0]


def _grounded_room(dist_h: float, radius: float, params: OccluderSettings) -> float:
    """Room (m, along the ground) for a standing occluder between the target's bounding
    sphere (plus the gap) and the camera's foot point, kept ``camera_clearance`` × the
    horizontal camera distance short of the foot point. Measured on the ground, since a
    steep camera is high above anything standing there."""
    return dist_h * (1.0 - params.camera_clearance) - radius * (1.0 + params.gap_factor)


def _occluder_family(view: TargetView, center: np.ndarray, radius: float, ground_y: float | None,
                     shape: str, growth: float, rng: np.random.Generator,
                     catalog_mesh: trimesh.Trimesh | None, params: OccluderSettings, grounded: bool,
                     uncapped: bool = False) -> _Family:
    """One occluder (shape, size, anchor pose) and its sideways slide.

    Sizes are those of a neighbouring object: a primitive's width is ``size_factor`` ×
    the target's bounding diameter (× ``growth``), its depth ``aspect`` × its width (a
    block, not a slab), its height what hides the target's top from this camera; a
    catalog object keeps its natural size when that lies in the ``size_factor`` band and
    is scaled into it (or up to the height needed) otherwise. No occluder's bounding
    diameter exceeds ``max_size_factor`` target diameters (× ``growth`` when ``uncapped``:
    the last resort). ``grounded``: it stands on the support right in front of
    the target (its far face ``gap`` from the target's bounding sphere), at about the
    target's distance from the camera; else it floats on the line of sight at that same
    distance, facing the camera.
    """
    eye = view.eye
    diameter = 2.0 * radius
    gap = radius * params.gap_factor
    cap = params.max_size_factor * diameter * (max(1.0, growth) if uncapped else 1.0)
    width = diameter * growth * rng.uniform(*params.size_factor)
    depth = width * rng.uniform(*params.aspect)
    dist = float(np.linalg.norm(eye - center))
    hv = eye - center
    hv[1] = 0.0
    dist_h = float(np.linalg.norm(hv))
    if grounded:
        u = hv / dist_h
        room = _grounded_room(dist_h, radius, params)
    else:
        u = (eye - center) / dist
        room = dist - (radius + gap) - params.camera_clearance * dist
    R = _frame_facing(u)
    scale = 1.0
    if shape == "catalog" and catalog_mesh is not None:
        ext = np.maximum(np.asarray(catalog_mesh.extents, dtype=np.float64), 1e-9)
        natural = float(np.linalg.norm(ext))
        lo, hi = (f * diameter * growth for f in params.size_factor)
        scale = float(np.clip(natural, lo, hi)) / natural
        scale = min(scale, cap / natural, max(room, 1e-6) / ext[2])
        size = [float(v) for v in ext * scale]
    else:
        if shape == "cylinder":
            depth = width  # its depth is its diameter
        depth = min(depth, max(room, 1e-6))
        # Little room towards the camera: narrower too, so it stays a block, not a slab.
        width = min(width, depth / params.aspect[0])
        if grounded:  # about the target's height: a neighbour, not a wall (grown if needed)
            height = 2.0 * (center[1] - ground_y) * growth * rng.uniform(*params.height_factor)
        else:
            height = width * rng.uniform(0.8, 1.25)
        # Within the size cap: the height gives way first (a block, not a tower).
        height = max(min(height, float(np.sqrt(max(cap ** 2 - width ** 2 - depth ** 2, 0.0)))), 0.25 * width)
        shape = shape if shape == "cylinder" else "box"
        size = [width, height, depth]
    depth = size[2]
    centre = center + u * (radius + gap + depth / 2.0)
    if grounded:
        assert ground_y is not None  # plan_occluder grounds occluders only on a support
        centre[1] = ground_y + size[1] / 2.0
    if shape == "catalog" and catalog_mesh is not None:
        mesh = catalog_mesh.copy()
        mesh.apply_scale(scale)
    else:
        mesh = primitive_mesh(shape, size)
    T0 = make_transform(R, centre)
    if ground_y is not None:
        # A floating occluder tilted towards a steep camera may dip into the support: lift
        # it clear (the slide is horizontal, so this holds for every s).
        low = float((np.asarray(mesh.vertices) @ R.T + centre)[:, 1].min())
        if low < ground_y:
            T0[1, 3] += ground_y - low
    sign = 1.0 if rng.uniform() < 0.5 else -1.0
    lateral = R[:, 0] * sign
    s_max = float(max(size[0], size[2]) / 2.0 + 3.0 * radius)
    return _Family(mesh, T0, lateral, s_max, mode="grounded" if grounded else "floating",
                   size=[float(v) for v in size], scale=scale)


def _pick_catalog_occluder(pool: Sequence[tuple], rng: np.random.Generator, center: np.ndarray, radius: float,
                           ground_y: float | None, growth: float, params: OccluderSettings) -> tuple:
    """A random pool entry among those that, scaled into the size band, stand at least
    ``height_factor[0]`` × the target's height (a flat tray cannot hide a bottle); any
    entry when none does or there is no support."""
    tall = list(pool)
    if ground_y is not None:
        target_height = 2.0 * (center[1] - ground_y)
        hi = params.size_factor[1] * 2.0 * radius * growth
        # the tallest it can be: scaled to the band's upper end
        tall = [e for e in pool if float(np.asarray(e[3].extents)[1]) * hi / max(float(np.linalg.norm(e[3].extents)), 1e-9)
                >= params.height_factor[0] * target_height] or list(pool)
    return tall[int(rng.integers(len(tall)))]


def _release_families(families: list, keep: _Family | None = None) -> list:
    """Release the meshes (and Embree BVHs) of ``families`` but ``keep``'s
    (:func:`pipeline.geometry.raycast.release_mesh`: a placement tried and lost is freed
    at once, not when the garbage collector gets to it); → the families still alive."""
    for fam in families:
        if fam is not keep:
            release_mesh(fam.mesh)
    return [f for f in families if f is keep]


#: Bisection on the slide stops this near the target visible fraction (tighter than the
#: recipe's tolerance, so a frame lands well inside it) ...
AIM = 0.02
#: ... or after this many halvings.
BISECTION_STEPS = 14


def plan_occluder(
    view: TargetView,
    target_visibility: float,
    center,
    radius: float,
    rng: np.random.Generator,
    instance_id: int,
    ground_y: float | None = None,
    catalog_occluders: Sequence[tuple] = (),
    material: MaterialSpec | None = None,
    *,
    settings: OccluderSettings,
    visibility: VisibilitySettings,
) -> OccluderPlan:
    """Place one occluder so the target's visible fraction is ``target_visibility ± tol``.

    ``view``: :func:`target_view` of the target; ``center (3,)`` / ``radius``: its
    bounding sphere (world, m); ``ground_y``: height of the support's top (``None``:
    no support, occluders float); ``catalog_occluders``: ``(catalog_id, obj_id,
    mesh_path, mesh)`` candidates for the ``catalog`` shape (other catalog objects);
    ``material``: the material of a primitive occluder (catalog occluders keep their
    own, ``kind="asset"``); ``settings``: the recipe's ``occluders``; ``visibility``: its
    ``visibility`` (``tolerance``, ``max_attempts``). Deterministic for a given ``rng`` state.
    """
    p = settings
    tol, aim = visibility.tolerance, AIM
    base = view.base_visibility
    center = np.asarray(center, dtype=np.float64)
    if target_visibility >= base - aim or target_visibility >= 1.0 - 1e-9:
        return OccluderPlan(target_visibility, base, abs(base - target_visibility) <= tol, info={"base": base})
    shapes = [s for s in p.shapes if s != "catalog" or len(catalog_occluders)]
    weights = np.asarray([p.shape_weights[p.shapes.index(s)] for s in shapes], dtype=np.float64)
    weights /= weights.sum()
    n_attempts = visibility.max_attempts
    # Standing on the support needs room between the target and the camera's foot point.
    can_ground = ground_y is not None and _ground_room(view, center, radius, p) > 0.0
    best = None  # (error, vis, family, s, shape, catalog entry)

    def better(cand, old) -> bool:
        """Within tolerance first, then standing on the support, then the smaller error."""
        rank = lambda c: (c[0] > tol, c[2].mode != "grounded", c[0])
        return old is None or rank(cand) < rank(old)

    growth = 1.0
    attempts = 0
    alive: list[_Family] = []  # the families whose meshes (and BVHs) are not released yet
    for attempts in range(1, n_attempts + 1):
        alive = _release_families(alive, best[2] if best is not None else None)
        drawn = shapes[int(rng.choice(len(shapes), p=weights))]
        # Neighbours on the support first, of one kind per frame (a catalog neighbour that
        # hid too little comes back larger rather than turning into a box), then blocks,
        # which can be as tall as the size cap allows; only the last try floats on the
        # line of sight (and every try, where the view is too steep for a standing one):
        # a box grown past the cap, which can always hide enough.
        last = attempts == n_attempts and attempts > 1
        grounded = can_ground and attempts <= max(1, n_attempts - 1)
        if attempts == 1:
            first_shape = drawn
        shape = drawn if not grounded else (first_shape if attempts <= max(1, n_attempts - 3) else "box")
        if not grounded and best is not None and best[2].mode == "grounded":
            if best[0] <= tol:
                break  # a neighbour on the support within tolerance beats any floating one
            growth = 1.0  # a floating occluder starts from a neighbour's size again
        if last:
            shape, growth = "box", max(growth, 1.0) * p.growth ** 2
        entry = None
        if shape == "catalog":
            entry = _pick_catalog_occluder(catalog_occluders, rng, center, radius, ground_y, growth, p)
        fam = _occluder_family(view, center, radius, ground_y, shape, growth, rng,
                               entry[3] if entry else None, p, grounded, uncapped=last)
        alive.append(fam)
        vis0 = visibility_with(view, fam.mesh, fam.at(0.0))
        cand = (abs(vis0 - target_visibility), vis0, fam, 0.0, shape, entry)
        if better(cand, best):
            best = cand
        if vis0 > target_visibility + aim:  # even centred it hides too little: grow
            growth *= p.growth
            continue
        lo, hi = 0.0, fam.s_max
        vis_hi = visibility_with(view, fam.mesh, fam.at(hi))
        for _ in range(3):  # a wide occluder may need a longer slide to uncover enough
            if vis_hi >= target_visibility - aim:
                break
            hi *= 2.0
            vis_hi = visibility_with(view, fam.mesh, fam.at(hi))
        if vis_hi < target_visibility - aim:
            continue
        for _ in range(BISECTION_STEPS):
            mid = 0.5 * (lo + hi)
            vis = visibility_with(view, fam.mesh, fam.at(mid))
            cand = (abs(vis - target_visibility), vis, fam, mid, shape, entry)
            if better(cand, best):
                best = cand
            if abs(vis - target_visibility) <= aim:
                break
            if vis < target_visibility:
                lo = mid
            else:
                hi = mid
        if best is not None and best[0] <= aim:  # (never None here: the first try sets it)
            break
    if best is None:  # the loop above ran no attempt
        raise InputError(f"occluder max_attempts must be at least 1, got {n_attempts}")
    err, vis, fam, s, shape, entry = best
    _release_families(alive)
    T = fam.at(s)
    if shape == "catalog" and entry is not None:
        T = T @ np.diag([fam.scale, fam.scale, fam.scale, 1.0])  # uniform scale in the pose
        obj = ObjectSpec(instance_id=instance_id, role="occluder", source="catalog", T_world_object=T.tolist(),
                         catalog_id=entry[0], obj_id=entry[1], mesh_path=str(entry[2]),
                         material=MaterialSpec(kind="asset"))  # another object keeps its own look
    else:
        obj = ObjectSpec(instance_id=instance_id, role="occluder", source="primitive", T_world_object=T.tolist(),
                         shape=shape, size=fam.size, material=fit_to_object(material, max(fam.size)) if material else MaterialSpec())
    return OccluderPlan(target_visibility, vis, err <= tol, obj, fam.mode, shape, attempts, float(s),
                        info={"base": base, "size": fam.size, "scale": fam.scale})
