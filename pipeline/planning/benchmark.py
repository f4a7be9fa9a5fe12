"""The ObjaversePose benchmark protocol as scene specs: :func:`plan_benchmark`.

Per catalog object one BOP scene (``scene_id`` sequential from 1 in ``obj_id`` order,
another scene id whenever a scene would exceed 1000 images). In a scene,
``im_id = view × n_levels + level``: every kept view of the camera ring
(:mod:`.cameras`) is rendered at every visibility level, with the same support
material, lights and world for all levels of a view — only the occluder changes, so a
level's difficulty is the occlusion alone.

World layout: the support's top is the plane y = 0; the object stands upright on it
(canonical frame, box centre at y = size_y / 2, no rotation), so its camera ring in
the canonical frame is the ring in the world shifted up by size_y / 2. Occluders are
``role="occluder"``, ``instance_id=2``; a catalog occluder's ``T_world_object`` carries
a uniform scale (a similarity, not a rigid transform).

Each spec's ``frame["tags"]`` records: ``protocol``, ``catalog_id``, ``obj_id``,
``category``, ``symmetry``, ``view`` (kept-view index), ``candidate_index``,
``elevation_deg``, ``azimuth_deg``, ``level`` (index), ``occlusion_level`` (1 −
target visibility), ``visibility_target``, ``visibility_planned`` (measured by ray
casting the planned scene), ``visibility_reached``, ``occluder_mode``,
``occluder_shape``, ``occluder_attempts``.

Which records: the template's ``records`` section — ``split`` (the held-out ``test``
records by default: the benchmark is open-set; ``train`` or ``all``) and
``require_reviewed`` (refuse models whose frame or symmetry provenance is still
``auto``, :func:`check_reviewed`); unreviewed models are listed in
``metadata["unreviewed"]`` either way. Occluder pools are drawn from the whole catalog.

Reproducing a benchmark elsewhere: ``metadata["assets"]`` pins every model used (targets
and occluders: ids, split, source sha256, sha256 of ``model.glb`` / ``model.ply``);
:func:`reproduction_record` adds the template's name and sha256, the CLI overrides, the
seed and the occluder pools (``dataset.json["reproduce"]``); :func:`plan_from_dataset`
re-plans exactly that benchmark from another catalog holding the same files (obj_ids
and splits as recorded), refusing when a model's sha256 differs.

The executor renders every ``plan.specs[i]`` into
:func:`pipeline.scene.frame_key.raw_frame_dir` ``(raw_root, spec)``
and then calls :func:`pipeline.bop.writer.write_benchmark_dataset`.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from .. import __version__
from ..assets.catalog import Catalog, CatalogRecord
from ..core.errors import InputError
from ..core.frames import make_transform
from ..core.io_utils import read_json, sha256_file
from ..core.memory import trim_heap
from ..geometry.raycast import RaycastScene, release_mesh
from ..geometry.spec_geometry import load_canonical_mesh
from ..scene.scene_spec import (
    CameraSpec,
    MaterialSpec,
    ObjectSpec,
    RenderSpec,
    SceneSpec,
    SurfaceSpec,
)
from .cameras import benchmark_views
from .lighting import plan_lights
from .materials import sample_material
from .occlusion import plan_occluder, target_view
from .plan import BenchmarkMetadata, RecipePlan, Selection
from .recipe import (
    add_sensor_passes,
    camera_intrinsics,
    derive_rng,
    load_template_file,
    resolve_template,
)
from .recipe_schema import (
    BENCHMARK_PROTOCOL,
    MAX_IMAGES_PER_SCENE,
    RECORD_SPLITS,
    SHIPPED_TEMPLATES,
    BenchmarkRecipe,
    RecipeSource,
)

PROTOCOL = BENCHMARK_PROTOCOL
DEFAULT_TEMPLATE = SHIPPED_TEMPLATES[BENCHMARK_PROTOCOL]
TARGET_INSTANCE = 1
OCCLUDER_INSTANCE = 2
#: Provenance fields a person must have reviewed (value other than ``auto``) for a model
#: to count as reviewed: its canonical frame and its symmetry.
REVIEWED_FIELDS = ("pose", "symmetry")


# --- template -------------------------------------------------------------------------
def load_template(path: str | Path | None = None) -> dict:
    """The recipe template as a dict: ``scene_templates/benchmark.yaml`` with the keys
    the YAML at ``path`` sets in place of its own (checked: :class:`InputError` naming
    the file and the key)."""
    return load_template_file(BenchmarkRecipe, DEFAULT_TEMPLATE, path)


def benchmark_recipe(template: Mapping[str, Any] | None = None,
                     overrides: Mapping[str, Any] | None = None) -> BenchmarkRecipe:
    """The typed recipe of ``template`` (any subset of the shipped keys; default: the
    shipped recipe) with ``overrides`` applied."""
    return resolve_template(BenchmarkRecipe, DEFAULT_TEMPLATE, template, overrides)[1]


def template_sha256(path: str | Path | None = None) -> str:
    """sha256 of a template file's bytes (default: the shipped benchmark recipe)."""
    return sha256_file(Path(path) if path else DEFAULT_TEMPLATE)


def object_views(recipe: BenchmarkRecipe, size, diameter: float, obj_id: int) -> dict:
    """The camera ring of object ``obj_id`` under ``recipe``: :func:`.cameras.benchmark_views`
    with the recipe's ``camera`` intrinsics, its ``views`` section and the per-object seed
    ``derive_rng(seed, obj_id, 0)``; ``size (3,)`` m canonical box, ``diameter`` m. What
    :func:`plan_object` renders and the review UI previews."""
    K, width, height = camera_intrinsics(recipe.camera)
    return benchmark_views(np.asarray(size, dtype=np.float64), diameter, K, width, height, recipe.views,
                           seed=int(derive_rng(recipe.seed, obj_id, 0).integers(2**31)))


def unreviewed_fields(rec: CatalogRecord) -> list:
    """The :data:`REVIEWED_FIELDS` of a record whose provenance is still ``auto``."""
    prov = rec.provenance or {}
    return [k for k in REVIEWED_FIELDS if prov.get(k, "auto") == "auto"]


def asset_entry(catalog: Catalog, rec: CatalogRecord, role: str) -> dict:
    """What pins one model of a benchmark: ids, the source file's sha256 and the sha256
    of the catalog's model files (``model.glb`` renders, ``model.ply`` is evaluated).
    ``role``: ``target`` or ``occluder``. A model file that cannot be read has ``None``."""
    files: dict[str, str | None] = {}
    for name, path in (("model.glb", catalog.glb_path(rec.id)), ("model.ply", catalog.ply_path(rec.id))):
        try:
            files[name] = sha256_file(path)
        except OSError:
            files[name] = None
    return {"catalog_id": rec.id, "obj_id": int(rec.obj_id), "role": role, "split": rec.split,
            "source_path": rec.source_path,
            "source_sha256": rec.source_sha256, "files_sha256": files,
            "provenance": dict(rec.provenance or {}), "unreviewed": unreviewed_fields(rec)}


def _object_entry(catalog: Catalog, rec: CatalogRecord, scene_ids: list, occluder_pool: list) -> dict:
    return {"catalog_id": rec.id, "obj_id": int(rec.obj_id), "scene_ids": scene_ids, "category": rec.category,
            "symmetry": str(rec.symmetry_obj), "size": [float(v) for v in rec.size],
            "diameter": float(rec.diameter), "glb_path": str(catalog.glb_path(rec.id)),
            "ply_path": str(catalog.ply_path(rec.id)), "models_info": rec.models_info(),
            "occluder_pool": list(occluder_pool), "unreviewed": unreviewed_fields(rec)}


def _catalog_pool(catalog: Catalog, rec: CatalogRecord, n: int, rng: np.random.Generator,
                  pool_ids: list | None = None) -> list:
    """Up to ``n`` other catalog objects as ``(id, obj_id, glb_path, mesh)`` occluders,
    drawn from the whole catalog (whatever split), or exactly ``pool_ids`` when given (a
    re-render of a recorded benchmark)."""
    if pool_ids is not None:
        chosen = [catalog.get(i) for i in pool_ids]
    else:
        others = [r for r in catalog if r.id != rec.id]
        if not others or n <= 0:
            return []
        picks = rng.permutation(len(others))[:n]
        chosen = [others[i] for i in sorted(int(k) for k in picks)]
    pool = []
    for r in chosen:
        try:
            pool.append((r.id, int(r.obj_id), str(catalog.glb_path(r.id)), load_canonical_mesh(str(catalog.glb_path(r.id)))))
        except InputError:
            continue  # a broken model only loses its use as an occluder
    return pool


def _support_mesh(extent: float, thickness: float) -> trimesh.Trimesh:
    m = trimesh.creation.box(extents=(extent, thickness, extent))
    m.apply_translation((0.0, -thickness / 2.0, 0.0))
    return m


def plan_object(catalog: Catalog, rec: CatalogRecord, recipe: BenchmarkRecipe, scene_id_start: int,
                pool_ids: list | None = None) -> tuple:
    """Specs and camera plan of one object: ``(specs, camera_plan, scene_ids, pool ids)``.
    ``pool_ids``: the catalog ids of its occluder pool (default: drawn from the seed)."""
    seed = recipe.seed
    K, width, height = camera_intrinsics(recipe.camera)
    levels = recipe.visibility.levels
    mesh = load_canonical_mesh(str(catalog.glb_path(rec.id)))
    size = np.asarray(rec.size, dtype=np.float64)
    cams = object_views(recipe, size, rec.diameter, rec.obj_id)
    radius = cams["radius_m"]
    center = np.array([0.0, size[1] / 2.0, 0.0])
    T_world_obj = make_transform(np.eye(3), center)
    sup = recipe.support
    extent = max(sup.min_extent, sup.extent_radii * radius)
    thickness = sup.thickness
    support_mesh = _support_mesh(extent, thickness)
    target_scene = RaycastScene([mesh])  # one BVH for all of its views
    occ = recipe.occluders
    pool = _catalog_pool(catalog, rec, occ.catalog_pool, derive_rng(seed, rec.obj_id, 1), pool_ids)
    rcfg, cam_cfg = recipe.render, recipe.camera
    target_tags = {"protocol": PROTOCOL, "catalog_id": rec.id, "obj_id": int(rec.obj_id), "category": rec.category,
                   "symmetry": str(rec.symmetry_obj)}
    per_scene = MAX_IMAGES_PER_SCENE
    specs = []
    n_levels = len(levels)
    for k, cand in enumerate(cams["kept_indices"]):
        T_world_cam = T_world_obj @ cams["T_object_cam"][k]
        eye = T_world_cam[:3, 3]
        lights, world = plan_lights(center, radius, eye, derive_rng(seed, rec.obj_id, 2, k), recipe.lights)
        support_material = sample_material(derive_rng(seed, rec.obj_id, 3, k), list(sup.materials))
        view = target_view(mesh, T_world_obj, K, T_world_cam, width, height, support=support_mesh,
                           scene=target_scene)
        for j, vis in enumerate(levels):
            rng = derive_rng(seed, rec.obj_id, 4, k, j)
            material = sample_material(rng, list(occ.materials))
            plan = plan_occluder(view, vis, center, radius, rng, OCCLUDER_INSTANCE, ground_y=0.0,
                                 catalog_occluders=pool, material=material, settings=occ,
                                 visibility=recipe.visibility)
            index = k * n_levels + j
            target = ObjectSpec(instance_id=TARGET_INSTANCE, role="target", source="catalog",
                                T_world_object=T_world_obj.tolist(), catalog_id=rec.id, obj_id=int(rec.obj_id),
                                mesh_path=str(catalog.glb_path(rec.id)), material=MaterialSpec(kind="asset"))
            tags = {**target_tags, "view": k, "candidate_index": int(cand),
                    "elevation_deg": float(cams["elevation_deg"][cand]), "azimuth_deg": float(cams["azimuth_deg"][cand]),
                    "level": j, "occlusion_level": float(round(1.0 - vis, 6)), **plan.tags()}
            spec = SceneSpec(
                frame={"split": recipe.split, "scene_id": scene_id_start + index // per_scene,
                       "im_id": index % per_scene, "tags": tags},
                camera=CameraSpec(K=K.tolist(), width=width, height=height, T_world_cam=T_world_cam.tolist(),
                                  clip_start=cam_cfg.clip_start, clip_end=cam_cfg.clip_end),
                objects=[target] + ([plan.obj] if plan.obj is not None else []),
                lights=lights,
                render=RenderSpec(engine=rcfg.engine, samples=rcfg.samples, denoiser=rcfg.denoiser,
                                  seed=int(derive_rng(seed, rec.obj_id, 5, k, j).integers(2**31)),
                                  max_bounces=rcfg.max_bounces, exposure=rcfg.exposure),
                support=SurfaceSpec(size=[extent, thickness, extent], height=0.0, material=support_material),
                world=world,
                passes=list(recipe.passes),
            )
            specs.append(spec)
    target_scene.release()  # its BVH now, not when the garbage collector gets to it
    release_mesh(support_mesh)
    n_scenes = max(1, -(-len(specs) // per_scene))
    return specs, cams, list(range(scene_id_start, scene_id_start + n_scenes)), [e[0] for e in pool]


def select_records(catalog: Catalog, split: str, record_ids: list | None = None) -> tuple:
    """The records a benchmark renders: ``(records, excluded)``.

    ``split``: one of :data:`RECORD_SPLITS` (a record's ``split`` field; ``all`` keeps
    every record); ``record_ids``: only these catalog ids (unknown ids raise
    :class:`InputError` naming ``catalog.json``). ``excluded``: the requested ids the
    split left out, so a caller can say so rather than drop them silently.
    """
    if split not in RECORD_SPLITS:
        raise InputError(f"unknown split {split!r} (known: {', '.join(RECORD_SPLITS)})")
    if record_ids is not None:
        unknown = [i for i in record_ids if i not in catalog.records]
        if unknown:
            raise InputError(f"no record {', '.join(map(repr, unknown))} in the catalog", catalog.root / "catalog.json")
    wanted = None if record_ids is None else set(record_ids)
    chosen, excluded = [], []
    for rec in catalog:
        if wanted is not None and rec.id not in wanted:
            continue
        if split != "all" and rec.split != split:
            if wanted is not None:
                excluded.append(rec.id)
            continue
        chosen.append(rec)
    return chosen, excluded


def check_reviewed(catalog: Catalog, records: list) -> None:
    """Raise :class:`InputError` listing every record whose frame or symmetry provenance
    is still ``auto`` (``--require-reviewed``)."""
    pending = [(r.id, unreviewed_fields(r)) for r in records if unreviewed_fields(r)]
    if pending:
        listed = "; ".join(f"{rid} ({', '.join(f)} auto)" for rid, f in pending[:20])
        more = f"; and {len(pending) - 20} more" if len(pending) > 20 else ""
        raise InputError(f"{len(pending)} of {len(records)} models are not reviewed: {listed}{more} "
                         "(confirm them with `poseforge annotate --confirm`, or drop --require-reviewed)",
                         catalog.root / "catalog.json")


def plan_benchmark(catalog: Catalog | str | Path, template: Mapping[str, Any] | None = None,
                   overrides: Mapping[str, Any] | None = None, record_ids: list | None = None,
                   occluder_pools: dict | None = None, source: RecipeSource | None = None) -> RecipePlan:
    """Plan the ObjaversePose benchmark of a catalog (see the module docstring).

    ``catalog``: a :class:`Catalog` or its folder; ``template``: the recipe dict (any
    subset of the shipped recipe's keys, in place of its values; default: the shipped
    recipe); ``overrides``: nested or dotted keys applied on top (CLI flags);
    ``source``: where ``template`` came from, for error messages; ``record_ids``: restrict to these catalog ids (further filtered by the
    template's ``records.split``: held-out ``test`` records by default);
    ``occluder_pools``: catalog id → the catalog ids of its occluder pool (a re-render of
    a recorded benchmark; default: drawn from the seed). With ``records.require_reviewed``
    unreviewed models are refused (:func:`check_reviewed`). An object whose model cannot
    be loaded is recorded in ``plan.failures`` and the others are planned.
    Deterministic: the same catalog, template and seed give the same plan.
    """
    tpl, recipe = resolve_template(BenchmarkRecipe, DEFAULT_TEMPLATE, template, overrides, source)
    if not isinstance(catalog, Catalog):
        catalog = Catalog.load(catalog)
    if not catalog.root.is_absolute():
        # Workers run in another folder: every model path the specs name is absolute.
        resolved = Catalog(catalog.root.resolve())
        resolved.records = catalog.records
        catalog = resolved
    records, excluded = select_records(catalog, recipe.records.split, record_ids)
    if recipe.records.require_reviewed:
        check_reviewed(catalog, records)
    specs, camera_plans, objects, failures = [], {}, [], []
    scene_id = 1
    for rec in records:
        try:
            pool_ids = None if occluder_pools is None else occluder_pools.get(rec.id, [])
            obj_specs, cams, scene_ids, pool = plan_object(catalog, rec, recipe, scene_id, pool_ids)
        except InputError as e:
            failures.append({"catalog_id": rec.id, "obj_id": int(rec.obj_id), "reason": str(e)})
            continue
        trim_heap()  # what planning it freed goes back to the system: the peak stays one object's
        specs.extend(obj_specs)
        camera_plans[rec.id] = cams
        objects.append(_object_entry(catalog, rec, scene_ids, pool))
        scene_id = scene_ids[-1] + 1
    add_sensor_passes(specs, recipe.output)
    unreachable = [{"key": s.key, "catalog_id": s.frame["tags"]["catalog_id"],
                    "target": s.frame["tags"]["visibility_target"], "planned": s.frame["tags"]["visibility_planned"]}
                   for s in specs if not s.frame["tags"]["visibility_reached"]]
    target_ids = [o["catalog_id"] for o in objects]
    occluder_ids = sorted({i for o in objects for i in o["occluder_pool"]} - set(target_ids))
    assets = ([asset_entry(catalog, catalog.get(i), "target") for i in target_ids]
              + [asset_entry(catalog, catalog.get(i), "occluder") for i in occluder_ids])
    metadata = BenchmarkMetadata(
        protocol=PROTOCOL, seed=recipe.seed, catalog=str(catalog.root.resolve()), poseforge_version=__version__,
        n_objects=len(objects), n_images=len(specs),
        n_scenes=len({(s.frame["split"], s.frame["scene_id"]) for s in specs}), unreachable=unreachable,
        selection=Selection(recipe.records.split, record_ids, excluded),
        unreviewed=[{"catalog_id": o["catalog_id"], "obj_id": o["obj_id"], "fields": o["unreviewed"]}
                    for o in objects if o["unreviewed"]],
        assets=assets)
    return RecipePlan(specs, camera_plans, objects, tpl, metadata, failures)


# --- re-rendering a recorded benchmark ------------------------------------------------
def reproduction_record(plan: RecipePlan, template_source: dict, cli_overrides: dict) -> dict:
    """What ``dataset.json`` must hold for :func:`plan_from_dataset` to re-plan ``plan``.

    ``template_source``: ``{"name", "path", "sha256"}`` of the recipe file the run read;
    ``cli_overrides``: the template keys the command line set (``None`` values dropped).
    Attach it with :func:`with_reproduction`.
    """
    md = benchmark_metadata(plan)
    return {"version": 1, "template": template_source,
            "cli_overrides": {k: v for k, v in (cli_overrides or {}).items() if v is not None},
            "seed": plan.recipe.seed, "selection": md.selection.to_dict(), "assets": md.assets,
            "occluder_pools": {o["catalog_id"]: list(o["occluder_pool"]) for o in plan.objects}}


def benchmark_metadata(plan: RecipePlan) -> BenchmarkMetadata:
    """``plan.metadata`` of a benchmark plan (:class:`InputError` for another kind)."""
    if not isinstance(plan.metadata, BenchmarkMetadata):
        raise InputError(f"not a benchmark plan (protocol {plan.metadata.protocol!r})")
    return plan.metadata


def with_reproduction(plan: RecipePlan, record: dict) -> None:
    """Attach a :func:`reproduction_record` to ``plan`` (its metadata's ``reproduce``,
    copied into ``dataset.json``)."""
    plan.metadata = replace(benchmark_metadata(plan), reproduce=record)


def _restricted_catalog(dataset_path: Path, catalog: Catalog, assets: list) -> tuple:
    """``(catalog view, old id → new id)``: the recorded assets found in ``catalog`` (by
    source sha256, else by catalog id), carrying the recorded obj_ids, after checking that
    every model file has the recorded sha256. Raises :class:`InputError` listing every
    asset that is missing or differs."""
    view = Catalog(catalog.root)
    id_map, problems = {}, []
    for a in assets:
        rec = catalog.by_sha256(a.get("source_sha256") or "") or catalog.records.get(a.get("catalog_id"))
        if rec is None:
            problems.append(f"{a.get('catalog_id')}: no record with source sha256 {str(a.get('source_sha256'))[:12]}…")
            continue
        for name, want in (a.get("files_sha256") or {}).items():
            path = catalog.glb_path(rec.id) if name == "model.glb" else catalog.ply_path(rec.id)
            try:
                have = sha256_file(path)
            except OSError:
                have = None
            if have != want:
                problems.append(f"{rec.id}: {name} sha256 {str(have)[:12]}… differs from the recorded "
                                f"{str(want)[:12]}… ({path})")
        copy_rec = CatalogRecord.from_dict(rec.to_dict())
        # The benchmark's object ids and splits, whatever this catalog numbered or split.
        copy_rec.obj_id = int(a["obj_id"])
        copy_rec.split = str(a.get("split", copy_rec.split))
        view.records[rec.id] = copy_rec
        id_map[a["catalog_id"]] = rec.id
    if problems:
        raise InputError(f"cannot re-render {dataset_path}: {len(problems)} asset(s) missing or different in "
                         f"{catalog.root}: " + "; ".join(problems), dataset_path)
    return view, id_map


def plan_from_dataset(dataset_json: str | Path, catalog: Catalog | str | Path) -> tuple:
    """Re-plan the benchmark a ``dataset.json`` records, from ``catalog``:
    ``(plan, reproduction record)``.

    The recorded resolved recipe, seed, target list, obj_ids and occluder pools are used
    as they are; every model must be in ``catalog`` with the recorded sha256 (source and
    model files), else :class:`InputError` names the dataset file and lists them.
    """
    dataset_json = Path(dataset_json)
    if dataset_json.is_dir():
        dataset_json = dataset_json / "dataset.json"
    data = read_json(dataset_json)
    rep = data.get("reproduce") if isinstance(data, dict) else None
    if not isinstance(rep, dict) or not rep.get("assets") or not isinstance(data.get("parameters"), dict):
        raise InputError("no reproduction record (assets, recipe) in this dataset.json: written by an older "
                         "poseforge or not a benchmark", dataset_json)
    if not isinstance(catalog, Catalog):
        catalog = Catalog.load(catalog)
    view, id_map = _restricted_catalog(dataset_json, catalog, rep["assets"])
    targets = [id_map[a["catalog_id"]] for a in rep["assets"] if a.get("role") == "target"]
    pools = {id_map[k]: [id_map[i] for i in v] for k, v in (rep.get("occluder_pools") or {}).items()}
    plan = plan_benchmark(view, template=data["parameters"], record_ids=targets, occluder_pools=pools,
                          source=RecipeSource(dataset_json, "parameters"))
    return plan, rep


def read_objects_file(path: str | Path, catalog: Catalog) -> list:
    """Catalog ids listed in an objects file, in file order, duplicates dropped.

    One object per line: a catalog id, a source file's sha256 (64 hex digits) or an
    Objaverse uid (the record id of an Objaverse ingest, or the stem of its source
    file); ``#`` starts a comment; blank lines are skipped. Every line that names no
    record is listed in one :class:`InputError` naming the file.
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise InputError("objects file not found", path) from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"cannot read the objects file: {e}", path) from None
    by_stem: dict[str, str] = {}
    for rec in catalog:
        by_stem.setdefault(Path(rec.source_path).stem, rec.id)
    ids: list[str] = []
    unknown: list[str] = []
    for lineno, line in enumerate(lines, start=1):
        token = line.split("#", 1)[0].strip()
        if not token:
            continue
        found = catalog.records.get(token) or catalog.by_sha256(token.lower())
        rid = found.id if found is not None else by_stem.get(token)
        if rid is None:
            unknown.append(f"line {lineno}: {token!r}")
        elif rid not in ids:
            ids.append(rid)
    if unknown:
        raise InputError(f"{len(unknown)} entries match no record of {catalog.root / 'catalog.json'} "
                         f"(by catalog id, source sha256 or Objaverse uid): " + "; ".join(unknown[:20]), path)
    if not ids:
        raise InputError("the objects file lists no object", path)
    return ids
