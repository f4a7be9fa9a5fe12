"""plan_benchmark: the protocol's specs, occlusion levels hit (re-measured by ray casting
the planned scene, independently of the planner's bookkeeping), plausible occluders,
lights within the exposure bound, determinism, unreachable targets flagged."""
import json

import numpy as np
import pytest
import trimesh
from benchmark_fixtures import make_catalog, small_overrides

from pipeline.annotation import full_silhouette
from pipeline.core.frames import object_pose_in_camera
from pipeline.core.io_utils import dumps_json
from pipeline.geometry.raycast import RaycastScene
from pipeline.geometry.spec_geometry import object_mesh, raycast_scene_for_spec
from pipeline.planning.benchmark import benchmark_recipe, load_template, plan_benchmark
from pipeline.planning.lighting import exposure_bounds
from pipeline.planning.plan import RecipePlan
from pipeline.planning.recipe import apply_overrides, camera_intrinsics
from pipeline.scene.scene_spec import SceneSpec


@pytest.fixture(scope="module")
def catalog(tmp_path_factory):
    return make_catalog(tmp_path_factory.mktemp("cat"))


@pytest.fixture(scope="module")
def plan(catalog):
    return plan_benchmark(catalog, overrides=small_overrides(n_views=3, resolution=(160, 120)))


def measured_visibility(spec: SceneSpec) -> float:
    """BOP visibility of the target re-measured from the whole planned scene."""
    cam = spec.camera
    K, T = np.asarray(cam.K), np.asarray(cam.T_world_cam)
    inst = raycast_scene_for_spec(spec).render(K, T, cam.width, cam.height).instance
    target = spec.targets[0]
    mesh = object_mesh(target)
    R, t = object_pose_in_camera(T, np.asarray(target.T_world_object))
    sil = full_silhouette(RaycastScene([mesh]), mesh.vertices, K, R, t, cam.width, cam.height)
    return float((inst == target.instance_id).sum()) / sil.count_all


def test_template_defaults_and_overrides():
    tpl = load_template()
    assert tpl["views"]["n_candidates"] == 500 and tpl["views"]["n_views"] == 20
    assert tpl["views"]["elevation_band"] == [15.0, 75.0]
    assert tpl["visibility"]["levels"] == [1.0, 0.75, 0.5, 0.25] and tpl["visibility"]["tolerance"] == 0.05
    assert tpl["output"]["depth_scale_mm"] == 0.1
    out = apply_overrides(tpl, {"views.n_views": 4, "camera": {"resolution": [64, 48]}})
    assert out["views"]["n_views"] == 4 and out["camera"]["resolution"] == [64, 48]
    assert out["camera"]["hfov_deg"] == tpl["camera"]["hfov_deg"] and tpl["views"]["n_views"] == 20
    K, w, h = camera_intrinsics(benchmark_recipe(out).camera)
    assert (w, h) == (64, 48) and K[0, 2] == 31.5 and K[0, 0] == pytest.approx(32 / np.tan(np.radians(30)))
    from pipeline.core.errors import InputError
    with pytest.raises(InputError, match="unknown template key"):
        apply_overrides(tpl, {"nonsense.x": 1})


def test_one_scene_per_object_and_im_id_is_view_times_level(plan, catalog):
    assert plan.metadata.n_objects == 3 and len(plan.specs) == 3 * 3 * 4
    scenes = plan.scenes()
    assert sorted(scenes) == [1, 2, 3]
    for sid, specs in scenes.items():
        assert [s.frame["im_id"] for s in specs] == list(range(12))
        assert {s.frame["tags"]["catalog_id"] for s in specs} == {plan.objects[sid - 1]["catalog_id"]}
        for s in specs:
            tags = s.frame["tags"]
            assert s.frame["im_id"] == tags["view"] * 4 + tags["level"]
            assert tags["occlusion_level"] == pytest.approx(1 - [1.0, 0.75, 0.5, 0.25][tags["level"]])
            assert 15.0 <= tags["elevation_deg"] <= 75.0
            cams = plan.camera_plans[tags["catalog_id"]]
            assert cams["kept_indices"][tags["view"]] == tags["candidate_index"]
            SceneSpec.from_dict(json.loads(dumps_json(s.to_dict())))  # JSON round trip validates


def test_visibility_levels_are_hit_in_the_planned_scene(plan):
    errors = []
    for s in plan.specs:
        tags = s.frame["tags"]
        vis = measured_visibility(s)
        # The plan's record is the measurement, and the measurement hits the level.
        assert vis == pytest.approx(tags["visibility_planned"], abs=1e-9)
        assert tags["visibility_reached"]
        errors.append(abs(vis - tags["visibility_target"]))
        assert abs(vis - tags["visibility_target"]) <= 0.05, (s.key, vis)
        assert (len(s.objects) == 1) == (tags["visibility_target"] == 1.0)
    assert np.median(errors) < 0.03
    assert plan.metadata.unreachable == []


def test_occluders_stand_between_camera_and_target_without_touching_it(plan):
    shapes, modes = set(), set()
    for s in plan.specs:
        if len(s.objects) < 2:
            continue
        target, occ = s.objects
        assert occ.role == "occluder" and occ.instance_id == 2
        shapes.add(occ.shape or "catalog")
        mesh = object_mesh(occ).copy()
        mesh.apply_transform(np.asarray(occ.T_world_object))
        # No interpenetration: the occluder keeps out of the target's bounding sphere.
        c = np.asarray(target.T_world_object)[:3, 3]
        r = plan.camera_plans[target.catalog_id]["radius_m"]
        _, dist, _ = trimesh.proximity.closest_point(mesh, c[None])
        assert dist[0] >= r
        eye = np.asarray(s.camera.T_world_cam)[:3, 3]
        d_occ = np.linalg.norm(mesh.vertices.mean(axis=0) - eye)
        assert d_occ < np.linalg.norm(c - eye)  # in front of the target
        modes.add(s.frame["tags"]["occluder_mode"])
        assert mesh.vertices[:, 1].min() >= -1e-6  # never sinks into the support
        if s.frame["tags"]["occluder_mode"] == "grounded":
            assert mesh.vertices[:, 1].min() == pytest.approx(0.0, abs=1e-6)  # stands on the support
        # Catalog occluders carry a uniform scale in their pose.
        if occ.source == "catalog":
            S = np.linalg.svd(np.asarray(occ.T_world_object)[:3, :3], compute_uv=False)
            assert np.allclose(S, S[0])
    assert len(shapes) >= 2
    assert "grounded" in modes  # standing on the support (steep views: see the next test)


def test_views_too_steep_to_stand_an_occluder_get_a_floating_one(catalog):
    over = small_overrides(n_views=2, resolution=(160, 120), **{"views.elevation_band": [70.0, 75.0]})
    p = plan_benchmark(catalog, overrides=over, record_ids=["mug"])
    occluded = [s for s in p.specs if len(s.objects) == 2]
    assert {s.frame["tags"]["occluder_mode"] for s in occluded} == {"floating"}
    for s in occluded:
        assert abs(measured_visibility(s) - s.frame["tags"]["visibility_target"]) <= 0.05
        mesh = object_mesh(s.objects[1]).copy()
        mesh.apply_transform(np.asarray(s.objects[1].T_world_object))
        assert mesh.vertices[:, 1].min() >= -1e-6  # lifted clear of the support


def test_lights_respect_the_exposure_bound_and_scene_is_shared_across_levels(plan):
    tpl = plan.template
    for s in plan.specs:
        target = s.targets[0]
        c = np.asarray(target.T_world_object)[:3, 3]
        r = plan.camera_plans[target.catalog_id]["radius_m"]
        b = exposure_bounds(s.lights, s.world, c, r)
        assert b.upper <= tpl["lights"]["max_value"] + 1e-9 and b.key_center >= 0.2
        assert s.support.material.kind == "procedural"
    by_view = {}
    for s in plan.specs:
        key = (s.frame["scene_id"], s.frame["tags"]["view"])
        sig = dumps_json([[l.__dict__ for l in s.lights], s.world, s.support.material.params, s.camera.T_world_cam])
        by_view.setdefault(key, set()).add(sig)
    assert all(len(v) == 1 for v in by_view.values())


def test_deterministic_and_independent_of_planning_order(catalog, plan):
    again = plan_benchmark(catalog, overrides=small_overrides(n_views=3, resolution=(160, 120)))
    a, b = dumps_json(again.to_dict()), dumps_json(plan.to_dict())
    if a != b:  # bit-identical, not just close: show where it drifts
        import difflib
        pytest.fail("\n".join(list(difflib.unified_diff(a.splitlines(), b.splitlines(), lineterm=""))[:40]))
    only_mug = plan_benchmark(catalog, overrides=small_overrides(n_views=3, resolution=(160, 120)), record_ids=["mug"])
    full_mug = [s for s in plan.specs if s.frame["tags"]["catalog_id"] == "mug"]
    # Same draws for the object whatever else is planned (scene id aside).
    strip = lambda s: dumps_json({**s.to_dict(), "frame": {**s.frame, "scene_id": 0}})
    assert [strip(s) for s in only_mug.specs] == [strip(s) for s in full_mug]
    other_seed = plan_benchmark(catalog, overrides={**small_overrides(n_views=3, resolution=(160, 120)), "seed": 1})
    assert dumps_json(other_seed.specs[0].to_dict()) != dumps_json(plan.specs[0].to_dict())


def test_plan_round_trips_through_json(plan, tmp_path):
    plan.save(tmp_path / "plan.json")
    back = RecipePlan.load(tmp_path / "plan.json")
    assert [s.to_dict() for s in back.specs] == [json.loads(dumps_json(s.to_dict())) for s in plan.specs]
    assert back.objects == json.loads(dumps_json(plan.objects))


def test_unreachable_targets_are_flagged(catalog):
    over = small_overrides(n_views=1, resolution=(160, 120), **{
        "occluders.size_factor": [0.02, 0.03], "occluders.shapes": ["box"], "occluders.shape_weights": [1.0],
        "occluders.max_size_factor": 0.04, "visibility.max_attempts": 1})
    p = plan_benchmark(catalog, overrides=over, record_ids=["lpart"])
    flagged = [s for s in p.specs if not s.frame["tags"]["visibility_reached"]]
    assert flagged, "a sliver of an occluder cannot hide 75 % of the object"
    assert {u["key"] for u in p.metadata.unreachable} == {s.key for s in flagged}
    for s in flagged:
        assert abs(s.frame["tags"]["visibility_planned"] - s.frame["tags"]["visibility_target"]) > 0.05
        assert s.frame["tags"]["visibility_planned"] == pytest.approx(measured_visibility(s), abs=1e-9)


def test_broken_model_is_a_planning_failure_not_a_crash(tmp_path):
    cat = make_catalog(tmp_path / "cat", ("lpart", "crate"))
    cat.glb_path("crate").write_bytes(b"not a glb")
    p = plan_benchmark(cat, overrides=small_overrides(n_views=1, resolution=(96, 72)))
    assert [f["catalog_id"] for f in p.failures] == ["crate"]
    assert {s.frame["tags"]["catalog_id"] for s in p.specs} == {"lpart"}


def test_scenes_split_at_the_image_limit(catalog, monkeypatch):
    import pipeline.planning.benchmark as B
    monkeypatch.setattr(B, "MAX_IMAGES_PER_SCENE", 5)  # stands in for BOP's 1000
    p = plan_benchmark(catalog, overrides=small_overrides(n_views=2, resolution=(96, 72)), record_ids=["lpart", "mug"])
    keys = [(s.frame["tags"]["catalog_id"], s.frame["scene_id"], s.frame["im_id"]) for s in p.specs]
    assert [k for k in keys if k[0] == "lpart"] == [("lpart", 1, i) for i in range(5)] + [("lpart", 2, i) for i in range(3)]
    assert {k[1] for k in keys if k[0] == "mug"} == {3, 4}
    assert p.objects[0]["scene_ids"] == [1, 2] and p.objects[1]["scene_ids"] == [3, 4]
    assert all(len(v) <= 5 for v in p.scenes().values())


def _occluder_scale(occ) -> float:
    return float(np.linalg.svd(np.asarray(occ.T_world_object)[:3, :3], compute_uv=False)[0])


def check_clutter_like(plan) -> tuple:
    """Clutter-like occlusion: the occluder stands right by the target (not near the
    lens), is sized like a neighbouring object; primitives carry a textured material.
    Measured from the planned geometry. Returns ``(kinds, modes)`` of the occluded frames."""
    occ_cfg = plan.template["occluders"]
    n_attempts = plan.template["visibility"]["max_attempts"]
    kinds, checked = [], 0
    for s in plan.specs:
        if len(s.objects) < 2:
            continue
        target, occ = s.objects
        tags = s.frame["tags"]
        r = plan.camera_plans[target.catalog_id]["radius_m"]
        c = np.asarray(target.T_world_object)[:3, 3]
        mesh = object_mesh(occ).copy()
        mesh.apply_transform(np.asarray(occ.T_world_object))
        eye = np.asarray(s.camera.T_world_cam)[:3, 3]
        # Distance to the target: the occluder's surface within one target radius of the
        # target's bounding sphere (a neighbour), and its centre at about the target's
        # distance from the camera (within half the view distance).
        _, dist, _ = trimesh.proximity.closest_point(mesh, c[None])
        assert r <= dist[0] <= 2.0 * r, (s.key, dist[0] / r)
        lo, hi = mesh.bounds
        ratio = np.linalg.norm((lo + hi) / 2.0 - eye) / np.linalg.norm(c - eye)
        assert 0.5 <= ratio < 1.0, (s.key, ratio)
        # Size relative to the target: its own bounding diagonal (uniform scale of a
        # catalog pose included) within the neighbour band and under the cap; only the
        # last-resort box may exceed it.
        size = np.linalg.norm(object_mesh(occ).extents) * _occluder_scale(occ) / (2.0 * r)
        assert size >= 0.5 * occ_cfg["size_factor"][0], (s.key, size)
        if tags["occluder_attempts"] < n_attempts:
            assert size <= occ_cfg["max_size_factor"] + 1e-6, (s.key, size)
        if occ.source == "primitive":
            w, h, d = occ.size
            if tags["occluder_attempts"] < n_attempts:
                assert min(w, d) >= 0.5 * max(w, d) - 1e-9, s.key  # a block or can, not a slab
            m = occ.material
            assert m.kind == "procedural" and m.preset in occ_cfg["materials"] and m.preset != "plastic"
            la, lb = (0.2126 * x[0] + 0.7152 * x[1] + 0.0722 * x[2] for x in (m.params["color_a"], m.params["color_b"]))
            assert abs(la - lb) >= 0.35 * max(la, lb) - 1e-9  # a visible pattern, not a flat colour
            if m.preset != "tiles":  # 2-6 pattern features across the object
                assert 2.0 - 1e-6 <= m.params["scale"] * max(occ.size) <= 6.0 + 1e-6
        kinds.append("catalog" if occ.source == "catalog" else occ.shape)
        checked += 1
    modes = [s.frame["tags"]["occluder_mode"] for s in plan.specs if len(s.objects) == 2]
    return kinds, modes


def test_occluders_are_neighbours_near_the_target_not_walls_near_the_camera(plan):
    kinds, modes = check_clutter_like(plan)
    assert len(kinds) == 3 * 3 * 3  # every occluded frame (3 objects × 3 views × 3 levels < 1)
    assert kinds.count("catalog") / len(kinds) >= 0.3, kinds  # other catalog objects first (was 0.15)
    assert modes.count("grounded") / len(modes) >= 0.75, modes  # standing on the support, mostly


@pytest.fixture(scope="module")
def samples_catalog(tmp_path_factory):
    """The 8 built-in samples in their true canonical frames (what a reviewed ingest
    gives), written as a catalog without running ingest."""
    from pipeline.assets.catalog import Catalog, CatalogRecord
    from pipeline.assets.samples import SAMPLE_NAMES, build_sample, joined_mesh, sample_truth

    cat = Catalog(tmp_path_factory.mktemp("samples_cat"))
    for obj_id, name in enumerate(SAMPLE_NAMES, start=1):
        truth = sample_truth(name)
        mesh = joined_mesh(build_sample(name))
        mesh.apply_transform(np.asarray(truth["T_true_canonical"]))
        lo, hi = mesh.bounds
        mesh.apply_translation(-(lo + hi) / 2.0)
        cat.model_dir(name).mkdir(parents=True)
        cat.glb_path(name).write_bytes(trimesh.Scene(mesh).export(file_type="glb"))
        mm = mesh.copy()
        mm.apply_scale(1000.0)
        mm.export(cat.ply_path(name))
        hull = mesh.convex_hull.vertices
        diam = float(np.max(np.linalg.norm(hull[:, None] - hull[None], axis=2)))
        cat.records[name] = CatalogRecord(id=name, obj_id=obj_id, source_path=f"/samples/{name}.glb",
                                          source_sha256=f"{obj_id:064x}", T_canonical=np.eye(4).tolist(),
                                          size=[float(v) for v in mesh.extents], diameter=diam)
    cat.save()
    return cat


def test_on_the_samples_levels_are_hit_by_neighbouring_occluders(samples_catalog):
    """The protocol's camera distances (0.5 m minimum) on the 8 samples: every level
    within ±5 % (re-measured by ray casting the planned scene) with clutter-like occluders."""
    over = {"views.n_views": 2, "views.n_candidates": 60, "camera.resolution": [160, 120], "render.samples": 1}
    plan = plan_benchmark(samples_catalog, overrides=over)
    assert len(plan.objects) == 8 and len(plan.specs) == 8 * 2 * 4
    for s in plan.specs:
        tags = s.frame["tags"]
        vis = measured_visibility(s)
        assert vis == pytest.approx(tags["visibility_planned"], abs=1e-9)
        assert abs(vis - tags["visibility_target"]) <= 0.05, (s.key, vis)
    kinds, modes = check_clutter_like(plan)
    assert len(kinds) == 8 * 2 * 3
    assert kinds.count("catalog") / len(kinds) >= 0.2, kinds  # 75 % occlusion often needs a block
    assert modes.count("grounded") / len(modes) >= 0.85, modes


def test_textured_material_fits_the_object_and_stays_within_the_schema():
    from pipeline.planning.materials import check_params, fit_to_object, sample_material

    rng = np.random.default_rng(3)
    for _ in range(40):
        m = sample_material(rng, ["wood", "metal", "fabric", "tiles", "concrete", "marble", "paper"])
        fitted = fit_to_object(m, 0.08)
        check_params(fitted.preset, fitted.params)
        if fitted.preset == "tiles":
            assert 0.15 * 0.08 - 1e-12 <= fitted.params["tile_size"] <= 0.4 * 0.08 + 1e-12
        else:
            assert 2.0 / 0.08 - 1e-9 <= fitted.params["scale"] <= 6.0 / 0.08 + 1e-9
        # the drawn values keep their place: the same material fits the same way
        assert fit_to_object(m, 0.08).params == fitted.params
        assert m.params != fitted.params or m.preset == "tiles"
