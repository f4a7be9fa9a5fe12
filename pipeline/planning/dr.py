"""Domain-randomized fine-tuning sets (the OnePoseViaGen recipe) as scene specs:
:func:`plan_dr`.

Per novel catalog object, ``scenes_per_object`` BOP scenes (``scene_id`` sequential
from 1, objects in catalog order, ``im_id`` = view index). Per object, a **variant
pool**: the original (variant 0) plus either the accepted files of ``--variants-from``
(:mod:`pipeline.assets.variant_import`: aligned by a similarity, shape-checked; a
rejected file is listed in ``plan.metadata["variant_rejections"]``, never used) topped
up to ``variants.n``, or ``variants.pool`` generated variants
(:mod:`pipeline.assets.variants`: ``baked`` procedural PBR textures and ``hsv`` /
``palette`` / ``tint`` recolourings). Variant ``v`` is BOP object
``obj_id + v · 10000`` (any pool size). A scene holds:

* **targets** — the original and ``variants.n`` variants drawn from the pool for this
  scene (seeded per scene), ``role="target"``, ``instance_id`` 1 … n;
* **distractors** — ``distractors.n`` of: BOP models of ``--distractors-from``
  (:mod:`pipeline.assets.bop_models`, at their own metric size, own texture or vertex
  colours; share ``distractors.bop_share``), other catalog objects (own texture or a
  procedural material), primitives (box, cylinder, sphere, extents
  ``distractors.size_factor`` x the target diameter), ``role="distractor"``, instance
  ids after the targets;
* placement (``placement.mode``): ``physics`` (default) — targets dropped over a disc
  in the middle, distractors around and above them, from random orientations, settled
  by Blender's rigid-body simulation (:mod:`.physics`, a worker subprocess, results
  cached under ``state_dir``), then checked with meshes (resting within
  ``placement.rest_tol_m``, interpenetration at most ``placement.penetration_tol_m``);
  a scene failing the check is dropped again (``placement.retries``) and finally placed
  ``separated`` (recorded). ``separated`` — each object in one of its stable poses
  (:mod:`.placement`) turned by a uniform yaw, footprint bounding circles
  ``placement.gap_m`` apart (no contact);
* a room: a floor (the spec ``support``, top at y = 0) and, with ``room.walls``, four
  wall boxes (``role="distractor"``, the last instance ids, listed in the tag
  ``wall_instance_ids``) beyond every camera, light and object; floor and walls wear a
  CC-Textures set of ``--textures-from`` (``textured`` material, share
  ``textures.share``) or a random procedural material (:mod:`.materials`);
* ``views.n_views`` cameras on a shell around the targets' bounding sphere: elevation
  uniform by area in ``views.elevation_band``, azimuth uniform, distance such that the
  sphere spans ``fill`` (drawn per view) of the shorter image side but never nearer than
  ``views.min_distance_m``, looking at the targets' centre plus a jitter, image up
  along world up, and outside every object's bounding sphere; with
  ``views.min_target_visib`` the views are picked from ``candidates_per_view`` times as
  many candidates, those where every target is at least that visible first (ray cast);
* lights and world ambient per view (:func:`.lighting.plan_lights`, exposure bounded
  over the targets' bounding sphere).

Every draw comes from :func:`.recipe.derive_rng` keyed by ``(seed, obj_id, purpose,
scene index, view)``: a subset of objects, fewer scenes or another worker count plans
the same scenes. Each spec's ``frame["tags"]`` records ``protocol``, ``catalog_id``,
``obj_id`` (the original's), ``variant_obj_ids``, ``variants`` (obj_id, variant, kind,
params of each target model), ``scene_index``, ``placement``, ``view``,
``elevation_deg``, ``azimuth_deg``, ``distance_m``, ``fill``,
``min_target_visib_planned``, ``n_distractors``, ``wall_instance_ids``.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from .. import __version__
from ..assets.bop_models import ensure_distractor_glb, has_colour, scan_bop_models
from ..assets.catalog import Catalog, CatalogRecord
from ..assets.pbr_textures import scan_texture_library, texture_material_params
from ..assets.variant_import import check_external_variant, find_external_variants
from ..assets.variants import (
    EXTERNAL_KIND,
    ensure_variant,
    plan_variants,
    probe_colors,
    variant_obj_id,
)
from ..core.errors import InputError
from ..core.frames import look_at_opencv
from ..core.memory import trim_heap
from ..geometry.spec_geometry import load_canonical_mesh, primitive_mesh
from ..scene.scene_spec import (
    CameraSpec,
    MaterialSpec,
    ObjectSpec,
    RenderSpec,
    SceneSpec,
    SurfaceSpec,
)
from .cameras import camera_distance
from .lighting import plan_lights
from .materials import sample_material
from .physics import (
    SettleCheck,
    SettleResult,
    cached_collision_parts,
    check_settled,
    collision_parts,
    drop_poses,
    settle,
)
from .placement import Footprint, cached_stable_poses, footprint, place_on_floor, rest_transform
from .plan import DRMetadata, PlacementLog, RecipePlan, Sources
from .recipe import (
    add_sensor_passes,
    camera_intrinsics,
    derive_rng,
    load_template_file,
    resolve_template,
)
from .recipe_schema import DR_PROTOCOL, SHIPPED_TEMPLATES, DRRecipe, DRViews, PlacementSettings

PROTOCOL = DR_PROTOCOL
DEFAULT_TEMPLATE = SHIPPED_TEMPLATES[DR_PROTOCOL]
#: Subdirectory of the dataset holding every target's textured GLB and coloured PLY.
TEXTURED_MODELS_DIR = "models_textured"

# derive_rng purposes (fixed: changing one would change every dataset)
_RNG_VARIANT, _RNG_POOL, _RNG_LAYOUT, _RNG_FLOOR, _RNG_CAMERAS, _RNG_LIGHTS, _RNG_RENDER = 100, 101, 10, 11, 12, 13, 14
_RNG_DRAW, _RNG_REDROP = 102, 15
#: Subdirectory of the dataset holding the BOP distractor models converted to GLB (m).
DISTRACTOR_MODELS_DIR = "models_distractors"


def load_dr_template(path: str | Path | None = None) -> dict:
    """The DR recipe template as a dict: ``scene_templates/dr.yaml`` with the keys the
    YAML at ``path`` sets in place of its own (checked: :class:`InputError` naming the
    file and the key)."""
    return load_template_file(DRRecipe, DEFAULT_TEMPLATE, path)


def dr_recipe(template: Mapping[str, Any] | None = None, overrides: Mapping[str, Any] | None = None) -> DRRecipe:
    """The typed recipe of ``template`` (any subset of the shipped keys; default: the
    shipped recipe) with ``overrides`` applied."""
    return resolve_template(DRRecipe, DEFAULT_TEMPLATE, template, overrides)[1]


class CollisionParts:
    """Collision parts (:func:`.physics.collision_parts`) of the objects of one run,
    computed once per model file or primitive size; a model's decomposition is also kept
    on disk under ``cache_dir`` (:func:`.physics.cached_collision_parts`) for reruns."""

    def __init__(self, cache_dir: Path):
        self.cache_dir = cache_dir
        self._parts: dict[Any, list] = {}

    def of(self, obj: ObjectSpec, mesh: trimesh.Trimesh) -> list:
        """The convex parts ``[(k, 3) m]`` of ``obj`` (its own frame) with mesh ``mesh``."""
        key = obj.mesh_path or (obj.shape, tuple(obj.size or ()))
        if key not in self._parts:
            self._parts[key] = (cached_collision_parts(mesh, self.cache_dir) if obj.mesh_path
                                else collision_parts(mesh))
        return self._parts[key]


@dataclass(frozen=True)
class ObjectContext:
    """What planning the scenes of one target object reads: the ``recipe``; the catalog
    record ``rec``, its canonical ``mesh`` and ``mesh_key`` (the model's resolved path:
    the stable-pose cache key); its variant pool ``variants`` (``[{variant, obj_id, kind,
    params, glb_path, ply_path, render_path}]``, the original first); the camera ``K (3,
    3)`` px, ``width``, ``height``; the distractor pools (``pool``: other catalog objects
    ``(record, glb path, mesh)``; ``bop_pool``: BOP models of ``--distractors-from``); the
    PBR sets of ``--textures-from`` (``textures``) and the run's collision ``parts``."""

    recipe: DRRecipe
    rec: CatalogRecord
    mesh: trimesh.Trimesh
    mesh_key: str
    variants: list[dict[str, Any]]
    K: np.ndarray
    width: int
    height: int
    pool: list[tuple]
    bop_pool: list[dict[str, Any]]
    textures: list
    parts: CollisionParts

    @property
    def diameter(self) -> float:
        """The target's bounding diameter, m."""
        return float(self.rec.diameter)


# --- cameras ---------------------------------------------------------------------------
def shell_cameras(center, radius: float, K, width: int, height: int, n: int, rng: np.random.Generator,
                  views: DRViews, obstacles=()) -> dict:
    """``n`` cameras around a sphere (``center (3,)`` m, ``radius`` m; world y up), as
    the recipe's ``views`` say (``elevation_band``, ``fill``, ``min_distance_m``,
    ``look_jitter``, ``object_clearance_m``).

    ``obstacles``: ``[(centre (3,), radius)]`` bounding spheres no camera may enter
    (plus ``views.object_clearance_m``); a draw inside one is pushed outwards along its ray.
    Returns ``T_world_cam (n, 4, 4)`` (OpenCV axes), ``elevation_deg (n,)``,
    ``azimuth_deg (n,)``, ``distance_m (n,)`` (camera to ``center``), ``fill (n,)``,
    ``look_at (n, 3)``.
    """
    center = np.asarray(center, dtype=np.float64)
    lo, hi = (math.radians(v) for v in views.elevation_band)
    clearance_m = views.object_clearance_m
    out: dict[str, list] = {k: [] for k in ("T_world_cam", "elevation_deg", "azimuth_deg", "distance_m", "fill", "look_at")}
    for _ in range(int(n)):
        elev = math.asin(rng.uniform(math.sin(lo), math.sin(hi)))  # uniform by area on the zone
        azim = float(rng.uniform(0.0, 2.0 * math.pi))
        f = float(rng.uniform(*views.fill))
        direction = np.array([math.cos(elev) * math.cos(azim), math.sin(elev), math.cos(elev) * math.sin(azim)])
        dist = max(camera_distance(radius, K, width, height, f), views.min_distance_m)
        moved = True
        while moved:  # push out along the ray past any bounding sphere the camera lies in
            moved = False
            for c, r in obstacles:
                c = np.asarray(c, dtype=np.float64) - center
                b = float(direction @ c)
                disc = b * b - (float(c @ c) - (r + clearance_m) ** 2)
                if disc > 0 and b - math.sqrt(disc) < dist < b + math.sqrt(disc):
                    dist, moved = b + math.sqrt(disc) + 1e-6, True
        # per-axis sigma: the offset's RMS length is look_jitter target radii
        look = center + rng.normal(0.0, views.look_jitter * radius / math.sqrt(3.0), size=3)
        eye = center + direction * dist
        out["T_world_cam"].append(look_at_opencv(eye, look, up=(0.0, 1.0, 0.0)))
        out["elevation_deg"].append(math.degrees(elev))
        out["azimuth_deg"].append(math.degrees(azim) % 360.0)
        out["distance_m"].append(dist)
        out["fill"].append(f)
        out["look_at"].append(look)
    return {k: np.asarray(v, dtype=np.float64) for k, v in out.items()}


# --- per object ------------------------------------------------------------------------
def _variant_targets(catalog: Catalog, rec: CatalogRecord, recipe: DRRecipe, models_dir: Path,
                     variants_from: str | Path | None) -> tuple:
    """The original and its variant pool: ``([{variant, obj_id, kind, params, glb_path,
    ply_path, render_path}], rejections)`` (files written under ``models_dir``).

    With ``variants_from`` the pool is the accepted external files of the object
    (variant index = position among its files, so ids stay put when a file is
    rejected), topped up with generated variants to ``variants.n``; else
    ``variants.pool`` (0: ``variants.n``) generated variants, kinds cycled."""
    seed, vcfg = recipe.seed, recipe.variants
    src = catalog.glb_path(rec.id)
    n_draw = vcfg.n
    records, rejections = [], []
    if variants_from:
        files = find_external_variants(variants_from, rec.id)
        if files:
            reference = load_canonical_mesh(str(Path(src).resolve()))
            for v, path in enumerate(files, start=1):
                res = check_external_variant(path, reference, float(rec.diameter), vcfg.tolerance)
                if not res.accepted:
                    rejections.append({"catalog_id": rec.id, "path": str(path), "reason": res.reason,
                                       "error": res.error_dict()})
                    continue
                records.append({"variant": v, "obj_id": variant_obj_id(rec.obj_id, v), "kind": EXTERNAL_KIND,
                                "params": {"source": str(Path(path).resolve()),
                                           "T_canonical_variant": res.T_canonical_variant,
                                           "scale": res.scale, "shape_error": res.error_dict()}})
        first = len(files) + 1
        n_generated = max(0, n_draw - len(records))
    else:
        first, n_generated = 1, vcfg.pool or n_draw
    generated = plan_variants(int(rec.obj_id), n_generated, list(vcfg.kinds),
                              lambda v: derive_rng(seed, rec.obj_id, _RNG_VARIANT, v), probe=probe_colors(src),
                              min_difference=vcfg.min_difference, first_variant=first,
                              diameter=float(rec.diameter), texture_size=vcfg.texture_size)
    records = [generated[0], *records, *generated[1:]]
    for r in records:
        glb, ply = ensure_variant(src, r, models_dir)
        # the original renders from the catalog file itself (byte-identical to its copy)
        r.update(glb_path=str(glb.resolve()), ply_path=str(ply.resolve()),
                 render_path=str(Path(src).resolve()) if r["kind"] is None else str(glb.resolve()))
    return records, rejections


def _distractor_pool(catalog: Catalog, rec: CatalogRecord, n: int, rng: np.random.Generator,
                     check=None) -> list:
    """Up to ``n`` other catalog objects ``(record, glb path, mesh)`` usable as distractors
    (``check(record, path)`` raises :class:`InputError` for one that is not)."""
    others = [r for r in catalog if r.id != rec.id]
    pool = []
    for i in sorted(int(k) for k in rng.permutation(len(others))[:max(0, n)]):
        r = others[i]
        path = str(Path(catalog.glb_path(r.id)).resolve())
        try:
            if check is not None:
                check(r, path)
            pool.append((r, path, load_canonical_mesh(path)))
        except InputError:
            continue  # a broken (or unshowable: km, µm) model only loses its use as a distractor
    return pool


def load_bop_distractors(models_dir: str | Path, out_root: str | Path) -> tuple:
    """BOP models as distractors: ``([{"obj_id", "glb", "mesh", "own_colour"}], problems)``
    (GLBs in metres written under ``out_root``; an unreadable model is a problem)."""
    models, problems = scan_bop_models(models_dir)
    pool = []
    for m in models:
        try:
            glb = str(ensure_distractor_glb(m, out_root).resolve())
            mesh = load_canonical_mesh(glb)
            pool.append({"obj_id": m.obj_id, "glb": glb, "mesh": mesh,
                         "own_colour": has_colour(trimesh.load_mesh(glb, process=False))})
        except InputError as e:
            problems.append({"path": m.ply, "reason": str(e)})
    return pool, problems


def _choose_pose(key: str, mesh, rng: np.random.Generator, min_probability: float) -> np.ndarray:
    Ts, probs = cached_stable_poses(key, lambda: mesh, min_probability)
    return Ts[int(rng.choice(len(probs), p=probs))]


def _primitive(shape: str, diameter: float, rng: np.random.Generator,
               size_factor: Sequence[float]) -> tuple[list[float], np.ndarray, Footprint]:
    """``(size [3] m, T_rest (4, 4), Footprint)`` of a primitive resting on the floor,
    extents ``size_factor`` ``(lo, hi)`` x the target ``diameter`` (so about the targets' size)."""
    lo, hi = size_factor
    if shape == "box":
        size = diameter * rng.uniform(lo, hi, size=3)
        radius = math.hypot(size[0], size[2]) / 2.0
    elif shape == "cylinder":  # upright: the only resting pose that does not roll
        d, h = diameter * rng.uniform(lo, hi, size=2)
        size = np.array([d, h, d])
        radius = d / 2.0
    elif shape == "sphere":
        d = float(diameter * rng.uniform(lo, hi))
        size = np.array([d, d, d])
        radius = d / 2.0
    else:
        raise InputError(f"unknown distractor shape {shape!r} (known: box, cylinder, sphere)")
    T = np.eye(4)
    T[1, 3] = size[1] / 2.0
    return [float(v) for v in size], T, Footprint(float(radius), float(size[1]))


def _draw_targets(ctx: ObjectContext, scene_index: int) -> list:
    """The original and ``variants.n`` variants drawn from the pool for one scene
    (seeded per scene, so scenes differ; in pool order)."""
    pool = ctx.variants
    n = min(ctx.recipe.variants.n, len(pool) - 1)
    if n <= 0:
        return pool[:1]
    if n == len(pool) - 1:
        return list(pool)
    rng = derive_rng(ctx.recipe.seed, int(ctx.rec.obj_id), _RNG_DRAW, scene_index)
    return [pool[0]] + [pool[i] for i in sorted(int(k) for k in rng.choice(np.arange(1, len(pool)), n, replace=False))]


def _draw_distractors(ctx: ObjectContext, rng: np.random.Generator, min_p: float) -> list:
    """``[(ObjectSpec fields, T_rest (4, 4), footprint, mesh)]`` of one scene's distractors:
    BOP models (``--distractors-from``, own metric size), other catalog objects, primitives."""
    dcfg = ctx.recipe.distractors
    pool, bop = ctx.pool, ctx.bop_pool
    items = []
    for _ in range(dcfg.n):
        u = rng.uniform()
        if bop and u < dcfg.bop_share:
            b = bop[int(rng.integers(len(bop)))]
            T_rest = _choose_pose(b["glb"], b["mesh"], rng, min_p)
            material = (MaterialSpec(kind="asset") if b["own_colour"]
                        else sample_material(rng, list(dcfg.materials)))
            items.append(({"source": "catalog", "catalog_id": f"bop:{b['obj_id']}", "mesh_path": b["glb"],
                           "material": material}, T_rest, footprint(b["mesh"], T_rest), b["mesh"]))
        elif pool and rng.uniform() < dcfg.catalog_share:
            r, path, m = pool[int(rng.integers(len(pool)))]
            T_rest = _choose_pose(path, m, rng, min_p)
            material = (MaterialSpec(kind="asset") if rng.uniform() < dcfg.asset_material_share
                        else sample_material(rng, list(dcfg.materials)))
            items.append(({"source": "catalog", "catalog_id": r.id, "obj_id": int(r.obj_id), "mesh_path": path,
                           "material": material}, T_rest, footprint(m, T_rest), m))
        else:
            shapes = list(dcfg.shapes)
            shape = shapes[int(rng.integers(len(shapes)))]
            size, T_rest, fp = _primitive(shape, ctx.diameter, rng, dcfg.size_factor)
            items.append(({"source": "primitive", "shape": shape, "size": size,
                           "material": sample_material(rng, list(dcfg.materials))}, T_rest, fp,
                          primitive_mesh(shape, size)))
    return items


def layout_scene(ctx: ObjectContext, scene_index: int, mode: str | None = None) -> dict:
    """Targets and distractors of one scene: ``{"targets", "objects" (ObjectSpecs in
    instance order), "meshes", "n_distractors", "drop"}``. ``separated``: resting poses
    with footprint circles apart (final). ``physics``: drop poses (``drop`` holds the
    settle request; :func:`apply_settled` puts the settled poses in)."""
    recipe, rec = ctx.recipe, ctx.rec
    seed, obj_id = recipe.seed, int(rec.obj_id)
    rng = derive_rng(seed, obj_id, _RNG_LAYOUT, scene_index)
    tcfg, pcfg = recipe.targets, recipe.placement
    mode = mode or pcfg.mode
    min_p = tcfg.min_pose_probability
    mesh = ctx.mesh
    targets = _draw_targets(ctx, scene_index)

    t_rest = [_choose_pose(ctx.mesh_key, mesh, rng, min_p) for _ in targets]
    t_fp = [footprint(mesh, T) for T in t_rest]
    d_items = _draw_distractors(ctx, rng, min_p)
    r_mean = float(np.mean([f.radius for f in t_fp]))
    area = tcfg.spread * math.sqrt(len(t_fp)) * r_mean
    meshes = [mesh] * len(targets) + [it[3] for it in d_items]
    if mode == "physics":
        poses = _drop_starts(meshes, len(targets), rng, area, recipe.distractors.spread)
    elif mode == "separated":
        gap, attempts = pcfg.gap_m, pcfg.max_attempts
        xz, yaw, area = place_on_floor(t_fp, rng, gap, area, attempts)
        poses = [rest_transform(T_rest, xz[k, 0], xz[k, 1], yaw[k]) for k, T_rest in enumerate(t_rest)]
        fixed = [(xz[k, 0], xz[k, 1], t_fp[k].radius) for k in range(len(t_fp))]
        dxz, dyaw, _ = place_on_floor([it[2] for it in d_items], rng, gap,
                                      recipe.distractors.spread * area, attempts, fixed=fixed)
        poses += [rest_transform(it[1], dxz[j, 0], dxz[j, 1], dyaw[j]) for j, it in enumerate(d_items)]
    else:
        raise InputError(f"placement.mode must be separated or physics, got {mode!r}")
    objects = []
    for k, v in enumerate(targets):
        objects.append(ObjectSpec(instance_id=k + 1, role="target", source="catalog",
                                  T_world_object=np.asarray(poses[k]).tolist(), catalog_id=rec.id,
                                  obj_id=int(v["obj_id"]), mesh_path=v["render_path"],
                                  material=MaterialSpec(kind="asset")))
    for j, it in enumerate(d_items):
        objects.append(ObjectSpec(instance_id=len(targets) + j + 1, role="distractor",
                                  T_world_object=np.asarray(poses[len(targets) + j]).tolist(), **it[0]))
    out = {"targets": targets, "objects": objects, "meshes": meshes, "n_distractors": len(d_items), "mode": mode,
           "drop": None}
    if mode == "physics":
        out["drop_radius_m"] = area  # from the targets' resting footprints: a re-drop reuses it
        out["drop"] = {"key": f"{rec.id}/{scene_index}", "floor_half_m": 50.0,
                       "objects": [{"id": o.instance_id, "T_start": o.T_world_object,
                                    "parts": [np.round(p, 6).tolist() for p in ctx.parts.of(o, m)]}
                                   for o, m in zip(objects, meshes, strict=True)]}
    return out


def _drop_starts(meshes: list, n_targets: int, rng: np.random.Generator, radius_m: float,
                 distractor_spread: float) -> list:
    """Start poses ``[(4, 4)]`` of a physics drop: the first ``n_targets`` meshes over the
    disc ``radius_m`` in the middle, the distractors over ``distractor_spread`` times it,
    around and above them (:func:`_stack_above`)."""
    starts = drop_poses(meshes[:n_targets], rng, radius_m)
    if len(meshes) > n_targets:
        starts += drop_poses(meshes[n_targets:], rng, distractor_spread * radius_m)
    return _stack_above(meshes, starts)


def _stack_above(meshes: list, starts: list) -> list:
    """Distractor start poses lifted above the targets' (two groups dropped apart would
    overlap): every start's lowest point above the highest point of all earlier ones
    whose footprint boxes overlap."""
    out: list[np.ndarray] = []
    boxes: list[tuple[np.ndarray, np.ndarray]] = []  # world bounds (lo, hi) of the starts so far
    for m, T in zip(meshes, starts, strict=True):
        T = np.array(T, dtype=np.float64)
        v = trimesh.transform_points(np.asarray(m.vertices), T)
        lo, hi = v.min(axis=0), v.max(axis=0)
        lift = 0.0
        for blo, bhi in boxes:
            if np.all(lo[[0, 2]] <= bhi[[0, 2]]) and np.all(blo[[0, 2]] <= hi[[0, 2]]):
                lift = max(lift, bhi[1] + 0.005 - lo[1])
        T[1, 3] += lift
        lo[1], hi[1] = lo[1] + lift, hi[1] + lift
        boxes.append((lo, hi))
        out.append(T)
    return out


@dataclass(frozen=True)
class LayoutCheck:
    """A settled physics layout, checked (:func:`apply_settled`): ``settle`` the mesh
    check (:class:`.physics.SettleCheck`); ``moving`` the instance ids still faster than
    ``placement.rest_speed_m_s`` when the simulation stopped; ``target_spread`` the radius
    of the targets' bounding sphere in target diameters; ``scattered`` whether it exceeds
    ``placement.max_target_spread``."""

    settle: SettleCheck
    moving: list[int]
    target_spread: float
    scattered: bool

    @property
    def ok(self) -> bool:
        """The layout is usable: resting, not interpenetrating, still, together."""
        return bool(self.settle.ok and not self.moving and not self.scattered)


def apply_settled(layout: dict, settled: SettleResult, placement: PlacementSettings) -> LayoutCheck:
    """Put a settle result's poses into a physics layout and check them with meshes
    (:func:`.physics.check_settled`, with the recipe's ``placement`` tolerances); returns
    the check (``ok`` False: do not use; the layout keeps its start poses then)."""
    Ts = [np.asarray(settled.T[str(o.instance_id)], dtype=np.float64) for o in layout["objects"]]
    settle_check = check_settled(layout["meshes"], Ts, rest_tol_m=placement.rest_tol_m,
                                 penetration_tol_m=placement.penetration_tol_m)
    moving = [int(k) for k, v in settled.speed_m_s.items() if v > placement.rest_speed_m_s]
    # targets that rolled apart would be small in every view: their bounding sphere
    # (radius, in target diameters) must stay within max_target_spread
    n_t = len(layout["targets"])
    hull = np.asarray(layout["meshes"][0].convex_hull.vertices)
    pts = np.concatenate([trimesh.transform_points(hull, T) for T in Ts[:n_t]])
    c = (pts.min(axis=0) + pts.max(axis=0)) / 2.0
    diameter = 2.0 * float(np.linalg.norm(hull - (hull.min(axis=0) + hull.max(axis=0)) / 2.0, axis=1).max())
    spread = float(np.linalg.norm(pts - c, axis=1).max()) / max(diameter, 1e-9)
    check = LayoutCheck(settle_check, moving, spread, spread > placement.max_target_spread)
    if check.ok:
        for o, T in zip(layout["objects"], Ts, strict=True):
            o.T_world_object = T.tolist()
    return check


def scene_specs(ctx: ObjectContext, layout: dict, scene_index: int, scene_id: int,
                extra_tags: dict | None = None) -> list:
    """The ``views.n_views`` specs of one laid-out scene: cameras, lights, room."""
    recipe, rec = ctx.recipe, ctx.rec
    seed, obj_id = recipe.seed, int(rec.obj_id)
    vcfg = recipe.views
    objects, targets, n_d = list(layout["objects"]), layout["targets"], layout["n_distractors"]
    hulls = _world_hulls(objects, layout["meshes"])
    # the targets' bounding sphere, every object's sphere as a camera obstacle
    pts = np.concatenate([h for o, h in zip(objects, hulls, strict=True) if o.role == "target"])
    center = (pts.min(axis=0) + pts.max(axis=0)) / 2.0
    radius = float(np.linalg.norm(pts - center, axis=1).max())
    obstacles = []
    for p in hulls:
        c = (p.min(axis=0) + p.max(axis=0)) / 2.0
        obstacles.append((c, float(np.linalg.norm(p - c, axis=1).max())))
    K, width, height = ctx.K, ctx.width, ctx.height
    n_views, min_visib = vcfg.n_views, vcfg.min_target_visib
    n_cand = n_views * vcfg.candidates_per_view if min_visib > 0 else n_views
    cams = shell_cameras(center, radius, K, width, height, n_cand,
                         derive_rng(seed, obj_id, _RNG_CAMERAS, scene_index), vcfg, obstacles=obstacles)
    planned_visib = None
    if min_visib > 0:
        keep, planned_visib = _select_visible_views(objects, layout["meshes"], cams["T_world_cam"], K, width, height,
                                                    n_views, min_visib, vcfg.visibility_downscale)
        cams = {k: v[keep] for k, v in cams.items()}

    lights_worlds = [plan_lights(center, radius, cams["T_world_cam"][k][:3, 3],
                                 derive_rng(seed, obj_id, _RNG_LIGHTS, scene_index, k), recipe.lights)
                     for k in range(n_views)]

    # room: floor and (optionally) four walls beyond every camera, light and object
    scfg, room = recipe.support, recipe.room
    frng = derive_rng(seed, obj_id, _RNG_FLOOR, scene_index)
    eyes = cams["T_world_cam"][:, :3, 3]
    light_pos = np.array([np.asarray(l.T_world_light)[:3, 3] for ls, _ in lights_worlds for l in ls if l.kind != "sun"]
                         ).reshape(-1, 3)
    obj_pts = np.concatenate(hulls)
    far = max(float(np.max(np.hypot(p[:, 0], p[:, 2]))) for p in (eyes, light_pos, obj_pts) if len(p))
    floor_material = _surface_material(ctx, frng, list(scfg.materials))
    walls = room.walls
    half = room.margin * far
    extent = max(float(frng.uniform(*scfg.extent_m)), 2.0 * half + 0.5 if walls else 4.0 * far)
    thickness = scfg.thickness
    support = SurfaceSpec(size=[extent, thickness, extent], height=0.0, material=floor_material)
    if walls:
        wall_material = _surface_material(ctx, frng, list(room.materials))
        wall_height = room.height_factor * float(eyes[:, 1].max())
        objects = objects + _walls(half, wall_height, room.thickness, len(objects) + 1, wall_material)

    rcfg, cam_cfg = recipe.render, recipe.camera
    tags = {"protocol": PROTOCOL, "catalog_id": rec.id, "obj_id": obj_id,
            "variant_obj_ids": [int(v["obj_id"]) for v in targets], "scene_index": int(scene_index),
            # the variants are in the spec so a changed variant re-renders (the GLB path stays)
            "variants": [{"obj_id": int(v["obj_id"]), "variant": int(v["variant"]), "kind": v["kind"],
                          "params": v["params"]} for v in targets],
            "n_distractors": n_d, "wall_instance_ids": [o.instance_id for o in objects[len(targets) + n_d:]],
            "placement": layout["mode"], **(extra_tags or {})}
    specs = []
    for k in range(n_views):
        T_world_cam = cams["T_world_cam"][k]
        lights, world = lights_worlds[k]
        view_tags = {"view": k, "elevation_deg": float(cams["elevation_deg"][k]),
                     "azimuth_deg": float(cams["azimuth_deg"][k]), "distance_m": float(cams["distance_m"][k]),
                     "fill": float(cams["fill"][k])}
        if planned_visib is not None:
            view_tags["min_target_visib_planned"] = float(planned_visib[k])
        specs.append(SceneSpec(
            frame={"split": recipe.split, "scene_id": int(scene_id), "im_id": k,
                   "tags": {**tags, **view_tags}},
            camera=CameraSpec(K=K.tolist(), width=width, height=height, T_world_cam=T_world_cam.tolist(),
                              clip_start=cam_cfg.clip_start, clip_end=cam_cfg.clip_end),
            objects=objects,
            lights=lights,
            render=RenderSpec(engine=rcfg.engine, samples=rcfg.samples, denoiser=rcfg.denoiser,
                              seed=int(derive_rng(seed, obj_id, _RNG_RENDER, scene_index, k).integers(2**31)),
                              max_bounces=rcfg.max_bounces, exposure=rcfg.exposure),
            support=support,
            world=world,
            passes=list(recipe.passes),
        ))
    return specs


def _select_visible_views(objects: list, meshes: list, T_world_cams: np.ndarray, K, width: int, height: int,
                          n_views: int, min_visib: float, downscale: int) -> tuple:
    """Pick ``n_views`` of the candidate cameras ``T_world_cams (m, 4, 4)`` in draw order,
    those where every target is at least ``min_visib`` visible first (then the best of
    the rest): the visible fraction of each target from Embree ray casts at
    1/``downscale`` resolution (the scene without floor: the cameras are above it),
    visible pixels over the pixels of the target rendered alone. Returns
    ``(indices (n_views,), min visible fraction of each kept view (n_views,))``."""
    from ..geometry.raycast import RaycastScene

    # 1/downscale of the image, but never under 80 px wide (small targets need pixels)
    s = max(1.0 / max(1, int(downscale)), min(1.0, 80.0 / width))
    w, h = max(1, int(round(width * s))), max(1, int(round(height * s)))
    Ks = np.asarray(K, dtype=np.float64).copy()
    Ks[0] *= w / width
    Ks[1] *= h / height
    Ks[0, 2] = (Ks[0, 2] + 0.5) * w / width - 0.5
    Ks[1, 2] = (Ks[1, 2] + 0.5) * h / height - 0.5
    Ts = [np.asarray(o.T_world_object) for o in objects]
    full = RaycastScene(meshes, Ts, [o.instance_id for o in objects])
    targets = [(o.instance_id, RaycastScene([m], [T], [o.instance_id]))
               for o, m, T in zip(objects, meshes, Ts, strict=True) if o.role == "target"]
    min_visible: list[float] = []
    for T in T_world_cams:
        inst = full.render(Ks, T, w, h).instance
        fr = []
        for iid, alone in targets:
            amodal = int((alone.render(Ks, T, w, h).instance == iid).sum())
            fr.append(int((inst == iid).sum()) / amodal if amodal else 0.0)
        min_visible.append(min(fr) if fr else 1.0)
    full.release()  # the BVHs now, not when the garbage collector gets to them
    for _, alone in targets:
        alone.release()
    scores = np.asarray(min_visible)
    good = [i for i in range(len(scores)) if scores[i] >= min_visib]
    rest = sorted((i for i in range(len(scores)) if scores[i] < min_visib), key=lambda i: (-scores[i], i))
    keep = np.asarray(sorted((good + rest)[:n_views]), dtype=np.int64)
    return keep, scores[keep]


def _surface_material(ctx: ObjectContext, rng: np.random.Generator, presets: list) -> MaterialSpec:
    """A floor/wall material: a PBR set of ``--textures-from`` (share ``textures.share``),
    else a procedural preset."""
    lib, tcfg = ctx.textures, ctx.recipe.textures
    if lib and rng.uniform() < tcfg.share:
        m = lib[int(rng.integers(len(lib)))]
        return MaterialSpec(kind="textured", preset=m.name, params=texture_material_params(m, rng, tcfg.tile_m))
    return sample_material(rng, presets)


def _world_hulls(objects: list, meshes: list) -> list:
    """Hull vertices ``[(n, 3)]`` m of each object in the world."""
    return [trimesh.transform_points(np.asarray(m.convex_hull.vertices), np.asarray(o.T_world_object))
            for o, m in zip(objects, meshes, strict=True)]


def _walls(half: float, height: float, thickness: float, first_id: int, material: MaterialSpec) -> list:
    """Four wall boxes (``role="distractor"``, ids from ``first_id``) standing on the floor,
    their inner faces ``half`` m from the vertical axis through the origin."""
    walls = []
    span = 2.0 * (half + thickness)
    for k, (x, z) in enumerate(((1, 0), (-1, 0), (0, 1), (0, -1))):
        T = np.eye(4)
        T[:3, 3] = (x * (half + thickness / 2.0), height / 2.0, z * (half + thickness / 2.0))
        size = [thickness, height, span] if x else [span, height, thickness]
        walls.append(ObjectSpec(instance_id=first_id + k, role="distractor", source="primitive", shape="box",
                                size=[float(v) for v in size], T_world_object=T.tolist(), material=material))
    return walls


def _check_target_size(diameter: float, recipe: DRRecipe, K, width: int, height: int, path: str) -> None:
    """:class:`InputError` for a target no view can show: so large that the cameras
    framing it (``views.fill``) stand beyond ``camera.clip_end``, or so small that it
    spans less than a pixel from the nearest camera (``views.min_distance_m``)."""
    views = recipe.views
    nearest = max(camera_distance(diameter / 2.0, K, width, height, max(views.fill)), views.min_distance_m)
    clip_end = recipe.camera.clip_end
    if nearest + diameter / 2.0 > clip_end:
        raise InputError(f"model is {diameter:.4g} m across: cameras framing it stand {nearest:.4g} m away, "
                         f"beyond camera.clip_end {clip_end:g} m (ingest it at its metric scale)", path)
    px = diameter * float(np.asarray(K)[0, 0]) / max(nearest, 1e-12)
    if px < 1.0:
        raise InputError(f"model is {diameter:.4g} m across: {px:.2g} px wide from the nearest camera "
                         f"({nearest:.3g} m; ingest it at its metric scale)", path)


def plan_dr(catalog: Catalog | str | Path, models_dir: str | Path, template: Mapping[str, Any] | None = None,
            overrides: Mapping[str, Any] | None = None, record_ids: list | None = None,
            variants_from: str | Path | None = None,
            distractors_from: str | Path | None = None, textures_from: str | Path | None = None,
            state_dir: str | Path | None = None, blender: str | None = None) -> RecipePlan:
    """Plan the DR fine-tuning set of a catalog (see the module docstring).

    ``models_dir``: where the targets' textured GLBs / coloured PLYs are written (the
    dataset's :data:`TEXTURED_MODELS_DIR`; kept when their parameters are unchanged);
    ``template`` / ``overrides`` / ``record_ids`` as :func:`.benchmark.plan_benchmark`.
    ``variants_from``: folder of external variants (``<catalog_id>/*.glb|*.obj``);
    ``distractors_from``: a BOP ``models/`` folder (converted GLBs go beside
    ``models_dir`` in :data:`DISTRACTOR_MODELS_DIR`); ``textures_from``: CC-Textures
    folder for floor and walls. ``state_dir``: where settled physics layouts are cached
    (default ``models_dir/../.poseforge``); ``blender``: binary for the physics job.
    Returns a :class:`~.plan.RecipePlan` (the writer's interface): ``objects``
    has one entry per target model (original and the whole variant pool, with
    ``variant``, ``base_obj_id``, ``variant_kind``, ``variant_params``),
    ``camera_plans`` is empty (the cameras are in ``scene_camera.json``). An object
    that cannot be planned is recorded in ``plan.failures`` and the others are
    planned; rejected external variants, unusable texture sets / BOP models and scenes
    whose physics check failed are listed in ``plan.metadata``.
    """
    tpl, recipe = resolve_template(DRRecipe, DEFAULT_TEMPLATE, template, overrides)
    if not isinstance(catalog, Catalog):
        catalog = Catalog.load(catalog)
    models_dir = Path(models_dir)
    state_dir = Path(state_dir) if state_dir else models_dir.parent / ".poseforge"
    K, width, height = camera_intrinsics(recipe.camera)
    seed = recipe.seed
    textures, texture_problems = scan_texture_library(textures_from) if textures_from else ([], [])
    bop_pool, bop_problems = (load_bop_distractors(distractors_from, models_dir.parent / DISTRACTOR_MODELS_DIR)
                              if distractors_from else ([], []))
    if distractors_from and not bop_pool:
        raise InputError("no usable BOP model for distractors", distractors_from)
    mode = recipe.placement.mode
    specs, objects, failures, rejections, placement_log = [], [], [], [], []
    scene_id = 1
    n_scenes = recipe.scenes_per_object
    parts = CollisionParts(state_dir / "collision")

    def shown(r: CatalogRecord, path: str) -> None:  # a model some DR view can show (else InputError)
        _check_target_size(float(r.diameter), recipe, K, width, height, path)

    for rec in catalog:
        if record_ids is not None and rec.id not in record_ids:
            continue
        try:
            mesh_key = str(Path(catalog.glb_path(rec.id)).resolve())
            mesh = load_canonical_mesh(mesh_key)
            shown(rec, mesh_key)
            variants, rejected = _variant_targets(catalog, rec, recipe, models_dir, variants_from)
            rejections.extend(rejected)
            pool = _distractor_pool(catalog, rec, recipe.distractors.catalog_pool,
                                    derive_rng(seed, rec.obj_id, _RNG_POOL), shown)
            ctx = ObjectContext(recipe, rec, mesh, mesh_key, variants, K, width, height, pool, bop_pool, textures,
                                parts)
            layouts = [layout_scene(ctx, s, mode) for s in range(n_scenes)]
            if mode == "physics":
                placement_log.extend(_settle_layouts(ctx, layouts, state_dir / "physics", blender))
            obj_specs = []
            for s, layout in enumerate(layouts):
                obj_specs.extend(scene_specs(ctx, layout, s, scene_id + s))
        except InputError as e:
            failures.append({"catalog_id": rec.id, "obj_id": int(rec.obj_id), "reason": str(e)})
            continue
        trim_heap()  # what planning it freed goes back to the system: the peak stays one object's
        scene_ids = list(range(scene_id, scene_id + n_scenes))
        specs.extend(obj_specs)
        for v in variants:
            objects.append({"catalog_id": rec.id, "obj_id": int(v["obj_id"]), "scene_ids": scene_ids,
                            "category": rec.category, "symmetry": str(rec.symmetry_obj),
                            "size": [float(x) for x in rec.size], "diameter": float(rec.diameter),
                            "glb_path": v["glb_path"], "ply_path": v["ply_path"], "models_info": rec.models_info(),
                            "variant": int(v["variant"]), "base_obj_id": int(rec.obj_id),
                            "variant_kind": v["kind"], "variant_params": v["params"]})
        scene_id += n_scenes
    add_sensor_passes(specs, recipe.output)
    metadata = DRMetadata(
        protocol=PROTOCOL, seed=seed, catalog=str(catalog.root.resolve()), poseforge_version=__version__,
        n_objects=len({o["base_obj_id"] for o in objects}), n_images=len(specs),
        n_scenes=len({(s.frame["split"], s.frame["scene_id"]) for s in specs}), unreachable=[],
        n_target_models=len(objects), variant_rejections=rejections, texture_problems=texture_problems,
        distractor_problems=bop_problems, placement=PlacementLog(mode, placement_log),
        sources=Sources(variants_from=str(variants_from) if variants_from else None,
                        distractors_from=str(distractors_from) if distractors_from else None,
                        textures_from=str(textures_from) if textures_from else None,
                        n_texture_sets=len(textures), n_bop_distractors=len(bop_pool)))
    return RecipePlan(specs, {}, objects, tpl, metadata, failures)


def _settle_layouts(ctx: ObjectContext, layouts: list, cache_dir: Path, blender: str | None) -> list:
    """Settle every physics layout of one object (one Blender job per round); a scene
    failing the mesh check is dropped again from new start poses (``placement.retries``
    rounds), then placed ``separated``. Returns one log entry per scene."""
    pcfg = ctx.recipe.placement
    settings = pcfg.physics.to_dict()
    log: list[dict[str, Any] | None] = [None] * len(layouts)
    pending = list(range(len(layouts)))
    for attempt in range(pcfg.retries + 1):
        if not pending:
            break
        if attempt:
            for s in pending:  # new drop: other start poses, same objects
                rng = derive_rng(ctx.recipe.seed, int(ctx.rec.obj_id), _RNG_REDROP, s, attempt)
                _redrop(layouts[s], rng, ctx)
        results = settle([layouts[s]["drop"] for s in pending], cache_dir, settings, blender)
        still = []
        for s, res in zip(pending, results, strict=True):
            check = apply_settled(layouts[s], res, pcfg)
            # the log is JSON (dataset.json "placement"): instance ids, penetrations as dicts
            not_resting = [i + 1 for i in check.settle.not_resting]
            penetrations = [asdict(p) for p in check.settle.penetrations]
            history = (log[s] or {}).get("failed_attempts", [])
            if not check.ok:
                history = history + [{"not_resting": not_resting, "penetrations": penetrations, "moving": check.moving,
                                      "target_spread": round(check.target_spread, 3)}]
            log[s] = {"failed_attempts": history, "scene_index": s, "attempts": attempt + 1, "ok": check.ok,
                      "seconds": res.seconds, "max_penetration_m": check.settle.max_penetration_m,
                      "not_resting": not_resting, "penetrations": penetrations, "moving": check.moving,
                      "stacked": check.settle.stacked, "target_spread": round(check.target_spread, 3)}
            if not check.ok:
                still.append(s)
        pending = still
    for s in pending:  # physics never gave a clean layout: fall back, and say so
        layouts[s] = layout_scene(ctx, s, "separated")
        layouts[s]["mode"] = "separated-fallback"
        entry = log[s]
        assert entry is not None  # every pending scene was settled at least once
        entry["fallback"] = "separated"
    return log


def _redrop(layout: dict, rng: np.random.Generator, ctx: ObjectContext) -> None:
    """New start poses for a physics layout, over the drop disc :func:`layout_scene`
    chose for it (from the targets' resting footprints); same objects, same meshes."""
    meshes, n_t = layout["meshes"], len(layout["targets"])
    starts = _drop_starts(meshes, n_t, rng, float(layout["drop_radius_m"]), ctx.recipe.distractors.spread)
    for o, d, T in zip(layout["objects"], layout["drop"]["objects"], starts, strict=True):
        o.T_world_object = np.asarray(T).tolist()
        d["T_start"] = o.T_world_object
