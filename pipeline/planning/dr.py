"""Domain-randomized fine-tuning sets (the OnePoseViaGen recipe) as scene specs:
:func:`plan_dr`.

Per novel catalog object, ``scenes_per_object`` BOP scenes (``scene_id`` sequential
from 1, objects in catalog order, ``im_id`` = view index). A scene holds:

* **targets** — the original model and ``variants.n`` texture variants of it
  (:mod:`pipeline.assets.variants`: same geometry, recoloured base colour, each its own
  BOP ``obj_id``), ``role="target"``, ``instance_id`` 1 … n, each resting on the floor
  y = 0 in one of its stable poses (:mod:`.placement`, drawn by probability) turned by
  a uniform yaw;
* **distractors** — ``distractors.n`` other catalog objects (own texture or a random
  procedural material) and BOP-like primitives (box, upright cylinder, sphere, sized
  in target diameters, random procedural materials), ``role="distractor"``, instance
  ids after the targets, resting on the floor around the targets;
* no two objects intersect: every footprint's bounding circle clears the others by
  ``placement.gap_m`` (conservative, so no mesh test is needed);
* a room: a floor (the spec ``support``, top at y = 0) and, with ``room.walls``, four
  wall boxes (``role="distractor"``, the last instance ids, listed in the tag
  ``wall_instance_ids``) beyond every camera, light and object, each surface kind with
  a random procedural material (:mod:`.materials`) per scene;
* ``views.n_views`` cameras on a shell around the targets' bounding sphere: elevation
  uniform by area in ``views.elevation_band``, azimuth uniform, distance such that the
  sphere spans ``fill`` (drawn per view) of the shorter image side but never nearer than
  ``views.min_distance_m``, looking at the targets' centre plus a jitter, image up
  along world up, and outside every object's bounding sphere;
* lights and world ambient per view (:func:`.lighting.plan_lights`, exposure bounded
  over the targets' bounding sphere).

Every draw comes from :func:`.benchmark.derive_rng` keyed by ``(seed, obj_id, purpose,
scene index, view)``: a subset of objects, fewer scenes or another worker count plans
the same scenes. Each spec's ``frame["tags"]`` records ``protocol``, ``catalog_id``,
``obj_id`` (the original's), ``variant_obj_ids``, ``variants`` (obj_id, kind, params of
each target model), ``scene_index``, ``view``,
``elevation_deg``, ``azimuth_deg``, ``distance_m``, ``fill``, ``n_distractors``,
``wall_instance_ids``.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import trimesh

from .. import __version__
from ..assets.catalog import Catalog, CatalogRecord
from ..assets.variants import ensure_variant, plan_variants, probe_colors
from ..errors import InputError
from ..frames import look_at_opencv
from ..resources import data_file
from ..scene_spec import CameraSpec, MaterialSpec, ObjectSpec, RenderSpec, SceneSpec, SurfaceSpec
from ..spec_geometry import load_canonical_mesh, primitive_mesh
from .benchmark import (
    MAX_IMAGES_PER_SCENE,
    BenchmarkPlan,
    _add_sensor_passes,
    apply_overrides,
    camera_intrinsics,
    derive_rng,
    load_template,
)
from .cameras import camera_distance
from .lighting import plan_lights
from .materials import sample_material
from .placement import Footprint, cached_stable_poses, footprint, place_on_floor, rest_transform

PROTOCOL = "onepose-dr"
DEFAULT_TEMPLATE = data_file("scene_templates/dr.yaml")
#: Subdirectory of the dataset holding every target's textured GLB and coloured PLY.
TEXTURED_MODELS_DIR = "models_textured"

# derive_rng purposes (fixed: changing one would change every dataset)
_RNG_VARIANT, _RNG_POOL, _RNG_LAYOUT, _RNG_FLOOR, _RNG_CAMERAS, _RNG_LIGHTS, _RNG_RENDER = 100, 101, 10, 11, 12, 13, 14


def load_dr_template(path: str | Path | None = None) -> dict:
    """The DR recipe as a dict (default: ``scene_templates/dr.yaml``)."""
    return load_template(path or DEFAULT_TEMPLATE)


# --- cameras ---------------------------------------------------------------------------
def shell_cameras(center, radius: float, K, width: int, height: int, n: int, rng: np.random.Generator,
                  elevation_band=(20.0, 80.0), fill=(0.5, 0.9), min_distance_m: float = 0.0,
                  look_jitter: float = 0.25, obstacles=(), clearance_m: float = 0.05) -> dict:
    """``n`` cameras around a sphere (``center (3,)`` m, ``radius`` m; world y up).

    ``obstacles``: ``[(centre (3,), radius)]`` bounding spheres no camera may enter
    (plus ``clearance_m``); a draw inside one is pushed outwards along its ray.
    Returns ``T_world_cam (n, 4, 4)`` (OpenCV axes), ``elevation_deg (n,)``,
    ``azimuth_deg (n,)``, ``distance_m (n,)`` (camera to ``center``), ``fill (n,)``,
    ``look_at (n, 3)``.
    """
    center = np.asarray(center, dtype=np.float64)
    lo, hi = (math.radians(float(v)) for v in elevation_band)
    out = {k: [] for k in ("T_world_cam", "elevation_deg", "azimuth_deg", "distance_m", "fill", "look_at")}
    for _ in range(int(n)):
        elev = math.asin(rng.uniform(math.sin(lo), math.sin(hi)))  # uniform by area on the zone
        azim = float(rng.uniform(0.0, 2.0 * math.pi))
        f = float(rng.uniform(*fill))
        direction = np.array([math.cos(elev) * math.cos(azim), math.sin(elev), math.cos(elev) * math.sin(azim)])
        dist = max(camera_distance(radius, K, width, height, f), float(min_distance_m))
        moved = True
        while moved:  # push out along the ray past any bounding sphere the camera lies in
            moved = False
            for c, r in obstacles:
                c = np.asarray(c, dtype=np.float64) - center
                b = float(direction @ c)
                disc = b * b - (float(c @ c) - (r + clearance_m) ** 2)
                if disc > 0 and b - math.sqrt(disc) < dist < b + math.sqrt(disc):
                    dist, moved = b + math.sqrt(disc) + 1e-6, True
        look = center + rng.normal(0.0, look_jitter * radius / math.sqrt(3.0), size=3)
        eye = center + direction * dist
        out["T_world_cam"].append(look_at_opencv(eye, look, up=(0.0, 1.0, 0.0)))
        out["elevation_deg"].append(math.degrees(elev))
        out["azimuth_deg"].append(math.degrees(azim) % 360.0)
        out["distance_m"].append(dist)
        out["fill"].append(f)
        out["look_at"].append(look)
    return {k: np.asarray(v, dtype=np.float64) for k, v in out.items()}


# --- per object ------------------------------------------------------------------------
def _variant_targets(catalog: Catalog, rec: CatalogRecord, tpl: dict, models_dir: Path) -> list:
    """The original and its texture variants: ``[{variant, obj_id, kind, params, glb_path,
    ply_path, render_path}]`` (files written under ``models_dir``)."""
    seed, vcfg = int(tpl["seed"]), tpl["variants"]
    src = catalog.glb_path(rec.id)
    records = plan_variants(int(rec.obj_id), int(vcfg["n"]), vcfg["kinds"],
                            lambda v: derive_rng(seed, rec.obj_id, _RNG_VARIANT, v), probe=probe_colors(src),
                            min_difference=float(vcfg.get("min_difference", 0.15)))
    for r in records:
        glb, ply = ensure_variant(src, r, models_dir)
        # the original renders from the catalog file itself (byte-identical to its copy)
        r.update(glb_path=str(glb.resolve()), ply_path=str(ply.resolve()),
                 render_path=str(Path(src).resolve()) if r["kind"] is None else str(glb.resolve()))
    return records


def _distractor_pool(catalog: Catalog, rec: CatalogRecord, n: int, rng: np.random.Generator) -> list:
    """Up to ``n`` other catalog objects ``(record, glb path, mesh)`` usable as distractors."""
    others = [r for r in catalog if r.id != rec.id]
    pool = []
    for i in sorted(int(k) for k in rng.permutation(len(others))[:max(0, n)]):
        r = others[i]
        path = str(Path(catalog.glb_path(r.id)).resolve())
        try:
            pool.append((r, path, load_canonical_mesh(path)))
        except InputError:
            continue  # a broken model only loses its use as a distractor
    return pool


def _choose_pose(key: str, mesh, rng: np.random.Generator, min_probability: float) -> np.ndarray:
    Ts, probs = cached_stable_poses(key, lambda: mesh, min_probability)
    return Ts[int(rng.choice(len(probs), p=probs))]


def _primitive(shape: str, diameter: float, rng: np.random.Generator, size_factor) -> tuple:
    """``(size [3] m, T_rest (4, 4), Footprint)`` of a primitive resting on the floor."""
    if shape == "box":
        size = diameter * rng.uniform(*size_factor, size=3)
        radius = math.hypot(size[0], size[2]) / 2.0
    elif shape == "cylinder":  # upright: the only resting pose that does not roll
        d, h = diameter * rng.uniform(*size_factor, size=2)
        size = np.array([d, h, d])
        radius = d / 2.0
    elif shape == "sphere":
        d = float(diameter * rng.uniform(*size_factor))
        size = np.array([d, d, d])
        radius = d / 2.0
    else:
        raise InputError(f"unknown distractor shape {shape!r} (known: box, cylinder, sphere)")
    T = np.eye(4)
    T[1, 3] = size[1] / 2.0
    return [float(v) for v in size], T, Footprint(float(radius), float(size[1]))


def plan_scene(ctx: dict, scene_index: int, scene_id: int) -> list:
    """The ``views.n_views`` specs of one scene (see the module docstring)."""
    tpl, rec = ctx["tpl"], ctx["rec"]
    seed, obj_id = int(tpl["seed"]), int(rec.obj_id)
    rng = derive_rng(seed, obj_id, _RNG_LAYOUT, scene_index)
    tcfg, dcfg, pcfg, vcfg = tpl["targets"], tpl["distractors"], tpl["placement"], tpl["views"]
    min_p = float(tcfg.get("min_pose_probability", 0.05))
    mesh = ctx["mesh"]

    # targets: stable pose + yaw, footprint circles apart
    t_rest = [_choose_pose(ctx["mesh_key"], mesh, rng, min_p) for _ in ctx["variants"]]
    t_fp = [footprint(mesh, T) for T in t_rest]
    r_mean = float(np.mean([f.radius for f in t_fp]))
    area = float(tcfg.get("spread", 1.6)) * math.sqrt(len(t_fp)) * r_mean
    gap = float(pcfg.get("gap_m", 0.005))
    attempts = int(pcfg.get("max_attempts", 200))
    xz, yaw, area = place_on_floor(t_fp, rng, gap, area, attempts)
    objects = []
    for k, (v, T_rest) in enumerate(zip(ctx["variants"], t_rest)):
        T = rest_transform(T_rest, xz[k, 0], xz[k, 1], yaw[k])
        objects.append(ObjectSpec(instance_id=k + 1, role="target", source="catalog", T_world_object=T.tolist(),
                                  catalog_id=rec.id, obj_id=int(v["obj_id"]), mesh_path=v["render_path"],
                                  material=MaterialSpec(kind="asset")))
    fixed = [(xz[k, 0], xz[k, 1], t_fp[k].radius) for k in range(len(t_fp))]

    # distractors: catalog objects and primitives around the targets
    pool, n_d = ctx["pool"], int(dcfg["n"])
    d_items = []  # (ObjectSpec fields, T_rest, footprint)
    for _ in range(n_d):
        if pool and rng.uniform() < float(dcfg.get("catalog_share", 0.5)):
            r, path, m = pool[int(rng.integers(len(pool)))]
            T_rest = _choose_pose(path, m, rng, min_p)
            material = (MaterialSpec(kind="asset") if rng.uniform() < float(dcfg.get("asset_material_share", 0.5))
                        else sample_material(rng, list(dcfg["materials"])))
            d_items.append(({"source": "catalog", "catalog_id": r.id, "obj_id": int(r.obj_id), "mesh_path": path,
                             "material": material}, T_rest, footprint(m, T_rest)))
        else:
            shapes = list(dcfg["shapes"])
            shape = shapes[int(rng.integers(len(shapes)))]
            size, T_rest, fp = _primitive(shape, ctx["diameter"], rng, dcfg["size_factor"])
            d_items.append(({"source": "primitive", "shape": shape, "size": size,
                             "material": sample_material(rng, list(dcfg["materials"]))}, T_rest, fp))
    dxz, dyaw, _ = place_on_floor([it[2] for it in d_items], rng, gap, float(dcfg.get("spread", 2.0)) * area,
                                  attempts, fixed=fixed)
    for j, (fields, T_rest, _fp) in enumerate(d_items):
        T = rest_transform(T_rest, dxz[j, 0], dxz[j, 1], dyaw[j])
        objects.append(ObjectSpec(instance_id=len(ctx["variants"]) + j + 1, role="distractor",
                                  T_world_object=T.tolist(), **fields))

    # the targets' bounding sphere, every object's sphere as a camera obstacle
    pts = np.concatenate([trimesh.transform_points(ctx["hull"], np.asarray(o.T_world_object)) for o in objects
                          if o.role == "target"])
    center = (pts.min(axis=0) + pts.max(axis=0)) / 2.0
    radius = float(np.linalg.norm(pts - center, axis=1).max())
    obstacles = []
    for p in _world_hulls(objects, ctx):
        c = (p.min(axis=0) + p.max(axis=0)) / 2.0
        obstacles.append((c, float(np.linalg.norm(p - c, axis=1).max())))
    K, width, height = ctx["K"], ctx["width"], ctx["height"]
    cams = shell_cameras(center, radius, K, width, height, int(vcfg["n_views"]),
                         derive_rng(seed, obj_id, _RNG_CAMERAS, scene_index),
                         elevation_band=tuple(vcfg["elevation_band"]), fill=tuple(vcfg["fill"]),
                         min_distance_m=float(vcfg.get("min_distance_m") or 0.0),
                         look_jitter=float(vcfg.get("look_jitter", 0.25)), obstacles=obstacles,
                         clearance_m=float(vcfg.get("object_clearance_m", 0.05)))

    lights_worlds = [plan_lights(center, radius, cams["T_world_cam"][k][:3, 3],
                                 derive_rng(seed, obj_id, _RNG_LIGHTS, scene_index, k), tpl.get("lights"))
                     for k in range(int(vcfg["n_views"]))]

    # room: floor and (optionally) four walls beyond every camera, light and object
    scfg, room = tpl["support"], tpl.get("room") or {}
    frng = derive_rng(seed, obj_id, _RNG_FLOOR, scene_index)
    eyes = cams["T_world_cam"][:, :3, 3]
    light_pos = np.array([np.asarray(l.T_world_light)[:3, 3] for ls, _ in lights_worlds for l in ls if l.kind != "sun"]
                         ).reshape(-1, 3)
    obj_pts = np.concatenate([p for p in _world_hulls(objects, ctx)])
    far = max(float(np.max(np.hypot(p[:, 0], p[:, 2]))) for p in (eyes, light_pos, obj_pts) if len(p))
    floor_material = sample_material(frng, list(scfg["materials"]))
    walls = bool(room.get("walls", False))
    half = float(room.get("margin", 1.15)) * far
    extent = max(float(frng.uniform(*scfg["extent_m"])), 2.0 * half + 0.5 if walls else 4.0 * far)
    thickness = float(scfg.get("thickness", 0.02))
    support = SurfaceSpec(size=[extent, thickness, extent], height=0.0, material=floor_material)
    if walls:
        wall_material = sample_material(frng, list(room.get("materials", scfg["materials"])))
        wall_height = float(room.get("height_factor", 1.5)) * float(eyes[:, 1].max())
        objects = objects + _walls(half, wall_height, float(room.get("thickness", 0.05)), len(objects) + 1, wall_material)

    rcfg, cam_cfg = tpl["render"], tpl["camera"]
    tags = {"protocol": PROTOCOL, "catalog_id": rec.id, "obj_id": obj_id,
            "variant_obj_ids": [int(v["obj_id"]) for v in ctx["variants"]], "scene_index": int(scene_index),
            # the recolourings are in the spec so a changed variant re-renders (the GLB path stays)
            "variants": [{"obj_id": int(v["obj_id"]), "kind": v["kind"], "params": v["params"]}
                         for v in ctx["variants"]],
            "n_distractors": n_d, "wall_instance_ids": [o.instance_id for o in objects[len(ctx["variants"]) + n_d:]]}
    specs = []
    for k in range(int(vcfg["n_views"])):
        T_world_cam = cams["T_world_cam"][k]
        lights, world = lights_worlds[k]
        specs.append(SceneSpec(
            frame={"split": str(tpl["split"]), "scene_id": int(scene_id), "im_id": k,
                   "tags": {**tags, "view": k, "elevation_deg": float(cams["elevation_deg"][k]),
                            "azimuth_deg": float(cams["azimuth_deg"][k]), "distance_m": float(cams["distance_m"][k]),
                            "fill": float(cams["fill"][k])}},
            camera=CameraSpec(K=K.tolist(), width=width, height=height, T_world_cam=T_world_cam.tolist(),
                              clip_start=float(cam_cfg.get("clip_start", 0.01)),
                              clip_end=float(cam_cfg.get("clip_end", 100.0))),
            objects=objects,
            lights=lights,
            render=RenderSpec(engine=str(rcfg["engine"]), samples=int(rcfg["samples"]), denoiser=rcfg.get("denoiser"),
                              seed=int(derive_rng(seed, obj_id, _RNG_RENDER, scene_index, k).integers(2**31)),
                              max_bounces=int(rcfg.get("max_bounces", 4)), exposure=float(rcfg.get("exposure", 0.0))),
            support=support,
            world=world,
            passes=list(tpl.get("passes", ["rgb", "depth", "instance", "amodal"])),
        ))
    return specs


def _hull_of(obj: ObjectSpec, ctx: dict) -> np.ndarray:
    """Convex-hull vertices ``(n, 3)`` m of a scene object in its own frame."""
    if obj.role == "target":
        return ctx["hull"]
    if obj.source == "catalog":
        return load_canonical_mesh(str(obj.mesh_path)).convex_hull.vertices
    return primitive_mesh(obj.shape, obj.size).vertices


def _world_hulls(objects: list, ctx: dict) -> list:
    """Hull vertices ``[(n, 3)]`` m of each object in the world."""
    return [trimesh.transform_points(_hull_of(o, ctx), np.asarray(o.T_world_object)) for o in objects]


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


def _check_template(tpl: dict) -> None:
    n_views = int(tpl["views"]["n_views"])
    if not 0 < n_views <= MAX_IMAGES_PER_SCENE:
        raise InputError(f"views.n_views must lie in 1..{MAX_IMAGES_PER_SCENE} (one BOP scene per layout), got {n_views}")
    if int(tpl["scenes_per_object"]) <= 0:
        raise InputError(f"scenes_per_object must be positive, got {tpl['scenes_per_object']}")
    if int(tpl["variants"]["n"]) < 0 or int(tpl["distractors"]["n"]) < 0:
        raise InputError("variants.n and distractors.n must not be negative")
    lo, hi = (float(v) for v in tpl["views"]["elevation_band"])
    if not 0.0 < lo <= hi < 90.0:
        raise InputError(f"views.elevation_band must lie inside (0, 90) degrees, got {[lo, hi]}")


def plan_dr(catalog: Catalog | str | Path, models_dir: str | Path, template: dict | None = None,
            overrides: dict | None = None, record_ids: list | None = None) -> BenchmarkPlan:
    """Plan the DR fine-tuning set of a catalog (see the module docstring).

    ``models_dir``: where the targets' textured GLBs / coloured PLYs are written (the
    dataset's :data:`TEXTURED_MODELS_DIR`; kept when their parameters are unchanged);
    ``template`` / ``overrides`` / ``record_ids`` as :func:`.benchmark.plan_benchmark`.
    Returns a :class:`~.benchmark.BenchmarkPlan` (the writer's interface): ``objects``
    has one entry per target model (original and variants, with ``variant``,
    ``base_obj_id``, ``variant_kind``, ``variant_params``), ``camera_plans`` is empty
    (the cameras are in ``scene_camera.json``). An object that cannot be planned is
    recorded in ``plan.failures`` and the others are planned.
    """
    if not isinstance(catalog, Catalog):
        catalog = Catalog.load(catalog)
    tpl = apply_overrides(template if template is not None else load_dr_template(), overrides)
    _check_template(tpl)
    models_dir = Path(models_dir)
    K, width, height = camera_intrinsics(tpl["camera"])
    seed = int(tpl["seed"])
    specs, objects, failures = [], [], []
    scene_id = 1
    n_scenes = int(tpl["scenes_per_object"])
    for rec in catalog:
        if record_ids is not None and rec.id not in record_ids:
            continue
        try:
            mesh_key = str(Path(catalog.glb_path(rec.id)).resolve())
            mesh = load_canonical_mesh(mesh_key)
            variants = _variant_targets(catalog, rec, tpl, models_dir)
            ctx = {"tpl": tpl, "rec": rec, "mesh": mesh, "mesh_key": mesh_key, "hull": mesh.convex_hull.vertices,
                   "diameter": float(rec.diameter), "variants": variants, "K": K, "width": width, "height": height,
                   "pool": _distractor_pool(catalog, rec, int(tpl["distractors"].get("catalog_pool", 8)),
                                            derive_rng(seed, rec.obj_id, _RNG_POOL))}
            obj_specs = []
            for s in range(n_scenes):
                obj_specs.extend(plan_scene(ctx, s, scene_id + s))
        except InputError as e:
            failures.append({"catalog_id": rec.id, "obj_id": int(rec.obj_id), "reason": str(e)})
            continue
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
    _add_sensor_passes(specs, tpl.get("output", {}))
    metadata = {"protocol": PROTOCOL, "seed": seed, "catalog": str(catalog.root.resolve()),
                "poseforge_version": __version__, "n_objects": len({o["base_obj_id"] for o in objects}),
                "n_target_models": len(objects), "n_images": len(specs),
                "n_scenes": len({(s.frame["split"], s.frame["scene_id"]) for s in specs}), "unreachable": []}
    return BenchmarkPlan(specs, {}, objects, tpl, metadata, failures)
