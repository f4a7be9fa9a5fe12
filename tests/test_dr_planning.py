"""DR planning without Blender: texture variants (same geometry, other colours),
objects resting on the floor in stable, non-overlapping poses, cameras that see the
targets from the allowed shell, determinism, the recipe's defaults and the CLI."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest
import shapely
import trimesh
from dr_fixtures import make_dr_catalog
from scipy.spatial import ConvexHull

from pipeline.assets.variants import VARIANT_ID_STRIDE, recolor, variant_obj_id
from pipeline.commands import render
from pipeline.core.errors import InputError
from pipeline.core.frames import invert_transform, project_points
from pipeline.geometry.raycast import RaycastScene
from pipeline.geometry.spec_geometry import load_canonical_mesh, object_mesh, raycast_scene_for_spec
from pipeline.planning.benchmark import load_template
from pipeline.planning.dr import load_dr_template, plan_dr
from pipeline.planning.plan import RecipePlan

# separated placement: these tests need no Blender (physics placement: test_dr_physics.py)
OVERRIDES = {"scenes_per_object": 3, "views.n_views": 12, "camera.resolution": [128, 96],
             "placement.mode": "separated", "variants.texture_size": 128}


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("dr_plan")
    cat = make_dr_catalog(root / "catalog")
    plan = plan_dr(cat, root / "models", overrides=OVERRIDES)
    return cat, plan, root


def _first_views(plan):
    return [specs[0] for _, specs in sorted(plan.scenes().items())]


def _world_vertices(obj):
    return trimesh.transform_points(object_mesh(obj).vertices, np.asarray(obj.T_world_object))


def test_plan_layout(setup):
    cat, plan, _ = setup
    assert len(plan.specs) == 3 * 3 * 12 and plan.metadata.n_scenes == 9 and not plan.failures
    assert sorted(plan.scenes()) == list(range(1, 10))
    pool = plan.template["variants"]["pool"]
    assert {o["obj_id"] for o in plan.objects} == {b + v * VARIANT_ID_STRIDE for b in (1, 2, 3) for v in range(pool + 1)}
    drawn = {}
    for spec in plan.specs:
        assert spec.frame["split"] == "train_pbr"
        targets = spec.targets
        assert [o.instance_id for o in spec.objects] == list(range(1, 19))
        assert len(targets) == 4 and spec.frame["tags"]["n_distractors"] == 10
        assert spec.frame["tags"]["wall_instance_ids"] == [15, 16, 17, 18]
        base = spec.frame["tags"]["obj_id"]
        ids = [t.obj_id for t in targets]
        # the original, then 3 distinct variants of the pool drawn for this scene
        assert ids[0] == base and len(set(ids)) == 4 and ids == sorted(ids)
        assert all((i - base) % VARIANT_ID_STRIDE == 0 and 1 <= (i - base) // VARIANT_ID_STRIDE <= pool for i in ids[1:])
        assert spec.frame["tags"]["variant_obj_ids"] == ids
        drawn.setdefault(spec.frame["scene_id"], ids)
        assert drawn[spec.frame["scene_id"]] == ids  # one draw per scene, every view the same
    # scenes draw different variants (seeded per scene): 3 scenes per object, pool of 8
    for base in (1, 2, 3):
        assert len({tuple(v) for v in drawn.values() if v[0] == base}) >= 2
        assert all(o.role == "distractor" for o in spec.objects[4:])
        assert all(o.catalog_id != targets[0].catalog_id for o in spec.objects[4:] if o.source == "catalog")
    sources = {o.source for s in _first_views(plan) for o in s.objects[4:]}
    assert sources == {"catalog", "primitive"}


def test_dr_plan_is_the_shared_plan_type_and_round_trips(setup, tmp_path):
    import ast

    import pipeline.planning.dr as dr_module

    _, plan, _ = setup
    assert type(plan) is RecipePlan
    # the DR recipe builds on the recipe core, not on the benchmark recipe
    tree = ast.parse(Path(dr_module.__file__).read_text(encoding="utf-8"))
    imported = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.level == 1}
    assert "benchmark" not in imported and {"plan", "recipe"} <= imported
    plan.save(tmp_path / "plan_dr.json")
    back = RecipePlan.load(tmp_path / "plan_dr.json")
    assert back.to_dict() == json.loads((tmp_path / "plan_dr.json").read_text())
    assert [s.key for s in back.specs] == [s.key for s in plan.specs] and back.objects == plan.objects


def test_objects_rest_on_the_floor_in_stable_poses_without_overlap(setup):
    _, plan, _ = setup
    for spec in _first_views(plan):
        footprints = []
        for obj in spec.objects:
            v = _world_vertices(obj)
            assert abs(v[:, 1].min()) < 1e-6, (spec.key, obj.instance_id)  # touches the floor, not below it
            if obj.source == "catalog":
                # statically stable: the centre of mass lies over the contact polygon
                mesh = object_mesh(obj)
                com = trimesh.transform_points(mesh.center_mass[None], np.asarray(obj.T_world_object))[0]
                contact = v[v[:, 1] < 1e-6][:, [0, 2]]
                hull = ConvexHull(contact)
                assert shapely.Polygon(contact[hull.vertices]).buffer(1e-9).contains(shapely.Point(com[0], com[2]))
            footprints.append(shapely.MultiPoint(v[:, [0, 2]].tolist()).convex_hull)
        # the room: walls enclose every object and camera of the scene
        walls = [o for o in spec.objects if o.instance_id in spec.frame["tags"]["wall_instance_ids"]]
        inner = min(abs(np.asarray(o.T_world_object)[a, 3]) - o.size[a] / 2 for o in walls
                    for a in (0, 2) if abs(np.asarray(o.T_world_object)[a, 3]) > 1e-9)
        scene_specs = plan.scenes()[spec.frame["scene_id"]]
        eyes = np.array([np.asarray(s.camera.T_world_cam)[:3, 3] for s in scene_specs])
        inside = np.concatenate([eyes] + [_world_vertices(o) for o in spec.objects if o not in walls])
        assert np.abs(inside[:, [0, 2]]).max() < inner
        assert all(np.abs(np.asarray(l.T_world_light)[[0, 2], 3]).max() < inner for s in scene_specs for l in s.lights)
        # nothing stacks, so disjoint footprints (exact convex polygons) mean disjoint solids
        n_walls = len(spec.frame["tags"]["wall_instance_ids"])
        for i in range(len(footprints)):
            for j in range(i + 1, len(footprints) - n_walls if i >= len(footprints) - n_walls else len(footprints)):
                assert footprints[i].distance(footprints[j]) > 1e-4, (spec.key, i + 1, j + 1)


def test_cameras_see_the_targets_from_the_shell(setup):
    _, plan, _ = setup
    tpl = plan.template["views"]
    lo, hi = tpl["elevation_band"]
    hidden = 0
    for spec in plan.specs:
        K, T = np.asarray(spec.camera.K), np.asarray(spec.camera.T_world_cam)
        w, h = spec.camera.width, spec.camera.height
        eye = T[:3, 3]
        T_cam_world = invert_transform(T)
        tags = spec.frame["tags"]
        assert lo - 1e-9 <= tags["elevation_deg"] <= hi + 1e-9
        centres = []
        for t in spec.targets:
            v = _world_vertices(t)
            centres.append((v.min(0) + v.max(0)) / 2)
        centres = np.asarray(centres)
        c = (np.concatenate([_world_vertices(t) for t in spec.targets]).min(0)
             + np.concatenate([_world_vertices(t) for t in spec.targets]).max(0)) / 2
        assert np.linalg.norm(eye - c) >= tpl["min_distance_m"] - 1e-9  # the D415's range
        elev = np.degrees(np.arcsin((eye - c)[1] / np.linalg.norm(eye - c)))
        assert lo - 1e-6 <= elev <= hi + 1e-6
        walls = spec.frame["tags"]["wall_instance_ids"]
        for obj in spec.objects:  # never inside an object's bounding sphere, always inside the room
            if obj.instance_id in walls:
                T_w, half_size = np.asarray(obj.T_world_object), np.asarray(obj.size) / 2
                assert np.any(np.abs(eye - T_w[:3, 3]) > half_size + 1e-3)  # outside the wall box
                continue
            v = _world_vertices(obj)
            oc = (v.min(0) + v.max(0)) / 2
            assert np.linalg.norm(eye - oc) > np.linalg.norm(v - oc, axis=1).max()
        pc = trimesh.transform_points(centres, T_cam_world)
        assert np.all(pc[:, 2] > 0)
        uv = project_points(K, pc)
        assert np.all((uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)), spec.key
        inst = raycast_scene_for_spec(spec).render(K, T, w, h).instance
        seen = [int((inst == t.instance_id).sum()) for t in spec.targets]
        assert max(seen) > 0
        hidden += sum(s == 0 for s in seen)
    assert hidden <= 0.1 * 4 * len(plan.specs)  # distractors hide a target now and then, not often


def test_views_are_chosen_so_every_target_is_visible(setup):
    _, plan, _ = setup
    thr = plan.template["views"]["min_target_visib"]
    planned, measured = [], []
    for spec in plan.specs:
        K, T = np.asarray(spec.camera.K), np.asarray(spec.camera.T_world_cam)
        w, h = spec.camera.width, spec.camera.height
        objs = [o for o in spec.objects if o.instance_id not in spec.frame["tags"]["wall_instance_ids"]]
        inst = RaycastScene([object_mesh(o) for o in objs], [np.asarray(o.T_world_object) for o in objs],
                            [o.instance_id for o in objs]).render(K, T, w, h).instance
        fr = []
        for t in spec.targets:
            alone = RaycastScene([object_mesh(t)], [np.asarray(t.T_world_object)], [t.instance_id]).render(K, T, w, h)
            amodal = (alone.instance == t.instance_id).sum()
            fr.append((inst == t.instance_id).sum() / amodal if amodal else 0.0)
        planned.append(spec.frame["tags"]["min_target_visib_planned"])
        measured.append(min(fr))
    planned, measured = np.asarray(planned), np.asarray(measured)
    # the planner's coarse estimate agrees with a full-resolution ray cast ...
    assert np.median(np.abs(planned - measured)) < 0.05
    # ... and almost every kept view shows every target at least min_target_visib visible
    assert np.mean(measured >= thr - 0.05) >= 0.9, np.sort(measured)[:10]


def test_planning_is_deterministic_and_independent_of_the_subset(setup):
    cat, plan, root = setup
    again = plan_dr(cat, root / "models", overrides=OVERRIDES)
    assert [s.to_dict() for s in again.specs] == [s.to_dict() for s in plan.specs]
    mug_full = [s.to_dict() for s in plan.specs if s.frame["tags"]["catalog_id"] == "mug"][:24]
    mug_alone = plan_dr(cat, root / "models", overrides={**OVERRIDES, "scenes_per_object": 2}, record_ids=["mug"])
    for a, b in zip(mug_full, [s.to_dict() for s in mug_alone.specs], strict=True):
        assert a["frame"]["scene_id"] - 3 == b["frame"]["scene_id"]  # numbered from 1 in the subset
        a["frame"]["scene_id"] = b["frame"]["scene_id"]
        assert a == b
    other = plan_dr(cat, root / "models", overrides={**OVERRIDES, "seed": 1}, record_ids=["mug"])
    assert other.specs[0].to_dict()["objects"] != mug_alone.specs[0].to_dict()["objects"]


def _mean_color(path):
    scene = trimesh.load(str(path), force="scene", process=False)
    cols = []
    for g in scene.geometry.values():
        img = getattr(g.visual.material, "baseColorTexture", None)
        if img is not None:
            cols.append(np.asarray(img.convert("RGB"), dtype=np.float64).reshape(-1, 3).mean(0) / 255)
        else:
            cols.append(np.asarray(g.visual.material.baseColorFactor[:3], dtype=np.float64) / 255)
    return np.mean(cols, axis=0)


def _corners(mesh):
    """Triangle corner positions ``(k, 3, 3)``: geometry independent of vertex splits."""
    return np.asarray(mesh.vertices)[np.asarray(mesh.faces)]


def test_variants_differ_in_texture_not_geometry(setup):
    cat, plan, _ = setup
    kinds = plan.template["variants"]["kinds"]
    for rid in ("crate", "mug"):
        entries = sorted((o for o in plan.objects if o["catalog_id"] == rid), key=lambda o: o["variant"])
        pool = len(entries) - 1
        assert [o["variant_kind"] for o in entries] == [None] + [kinds[i % len(kinds)] for i in range(pool)]
        ref = load_canonical_mesh(str(cat.glb_path(rid)))
        ref_ply = trimesh.load(str(cat.ply_path(rid)), process=False)
        ply_colors = []
        for o in entries:
            assert o["models_info"] == cat.records[rid].models_info()
            m = load_canonical_mesh(o["glb_path"])
            ply = trimesh.load(o["ply_path"], process=False)
            if o["variant_kind"] == "baked":
                # a new texture on new UVs: vertices split at chart seams, triangles unchanged
                np.testing.assert_allclose(_corners(m), _corners(ref), atol=1e-6)
                np.testing.assert_allclose(_corners(ply), _corners(ref_ply), atol=1e-3)  # mm
                # (load_canonical_mesh is geometry alone: the texture is read with its materials)
                visual = trimesh.load(o["glb_path"], force="scene", process=False).to_geometry().visual
                tex = visual.material.baseColorTexture
                assert tex is not None and visual.uv.min() >= 0 and visual.uv.max() <= 1
            else:
                np.testing.assert_array_equal(m.vertices, ref.vertices)
                np.testing.assert_array_equal(m.faces, ref.faces)
                np.testing.assert_allclose(ply.vertices, ref_ply.vertices, atol=1e-3)  # mm
                np.testing.assert_array_equal(ply.faces, ref_ply.faces)
            ply_colors.append(np.asarray(ply.visual.vertex_colors[:, :3], dtype=np.float64).mean(0) / 255)
        if rid == "crate":
            glb_colors = [_mean_color(o["glb_path"]) for o in entries]
            np.testing.assert_allclose(glb_colors[0], np.array([135, 40, 135]) / 255, atol=1e-6)  # the checker's mean
        recoloured = [i for i, o in enumerate(entries) if o["variant_kind"] in (None, "hsv", "palette", "tint")]
        for a in recoloured:
            for b in recoloured:
                if a < b:
                    assert np.abs(ply_colors[a] - ply_colors[b]).max() > 0.08, (rid, a, b)
    assert variant_obj_id(7, 2) == 20007
    assert variant_obj_id(7, 100) == 1000007  # pools past 99 variants: ids keep the scheme
    with pytest.raises(InputError):
        variant_obj_id(VARIANT_ID_STRIDE, 1)
    with pytest.raises(InputError):
        variant_obj_id(7, 10**6)  # past int32


def test_recolourings_against_reference_values():
    red = np.array([1.0, 0.0, 0.0])
    np.testing.assert_allclose(recolor(red, "hsv", {"hue_shift": 0.5, "sat_scale": 1.0, "sat_add": 0.0,
                                                    "val_scale": 1.0}), [0.0, 1.0, 1.0], atol=1e-12)
    grey = np.full((2, 2, 3), 0.5)  # a grey gets tinted: hue 0 + 1/3 turn → green-ish
    g = recolor(grey, "hsv", {"hue_shift": 1 / 3, "sat_scale": 1.0, "sat_add": 0.5, "val_scale": 1.0})
    np.testing.assert_allclose(g[0, 0], [0.25, 0.5, 0.25], atol=1e-9)
    pal = {"colors": [[0.0, 0.0, 0.5], [0.5, 0.0, 0.0], [1.0, 1.0, 0.0]]}
    np.testing.assert_allclose(recolor(np.array([[0, 0, 0], [1, 1, 1.0]]), "palette", pal), [[0, 0, 0.5], [1, 1, 0]])
    np.testing.assert_allclose(recolor(np.array([0.5, 1.0, 0.2]), "tint", {"color": [1.0, 0.5, 0.0], "gain": 1.0,
                                                                          "gamma": 2.0}), [0.25, 0.25, 0.0])


def test_recipe_defaults():
    tpl = load_dr_template()
    assert tpl["protocol"] == "onepose-dr" and tpl["split"] == "train_pbr"
    assert tpl["scenes_per_object"] * tpl["views"]["n_views"] == 40000 and tpl["views"]["n_views"] == 100
    assert tpl["variants"]["n"] + 1 == 4 and tpl["distractors"]["n"] == 10
    assert tpl["placement"]["mode"] == "physics" and "baked" in tpl["variants"]["kinds"]
    assert tpl["views"]["min_distance_m"] == load_template()["views"]["min_distance_m"]


def _parse(argv):
    parser = argparse.ArgumentParser(prog="poseforge")
    render.add_parser(parser.add_subparsers(dest="command"))
    return parser.parse_args(argv)


def test_cli_flags_and_errors(setup, tmp_path):
    cat, _, _ = setup
    args = _parse(["render", "dr", "--catalog", "c", "--out", "o", "--scenes", "7", "--views", "5", "--variants", "0",
                   "--distractors", "0", "--resolution", "320x240", "--seed", "3", "--depth", "parametric"])
    o = render.dr_template_overrides(args)
    assert (o["scenes_per_object"], o["views.n_views"], o["variants.n"], o["distractors.n"]) == (7, 5, 0, 0)
    assert o["camera.resolution"] == [320, 240] and o["seed"] == 3 and o["output.depth_model"] == "parametric"
    assert args.func is render.run_dr
    p = plan_dr(cat, tmp_path / "m", overrides={**OVERRIDES, "variants.n": 0, "distractors.n": 0}, record_ids=["mug"])
    assert all(len(s.targets) == 1 and len(s.objects) == 1 + 4 for s in p.specs)  # + the walls
    with pytest.raises(InputError, match="n_views"):
        plan_dr(cat, tmp_path / "m", overrides={"views.n_views": 1001})
    with pytest.raises(InputError, match="nothing to render"):
        render.run_dr(_parse(["render", "dr", "--catalog", str(cat.root), "--out", str(tmp_path / "o"),
                              "--objects", "nosuch", "--quiet"]))


def test_render_chunks_hold_whole_scenes_and_summaries_add_up(setup):
    from pipeline.api.render import scene_chunks
    from pipeline.jobs.runner import FrameFailure, FrameTiming, RenderSummary
    from pipeline.jobs.summary import merge_render_summaries

    _, plan, _ = setup
    chunks = scene_chunks(plan, 30)  # 12 images per scene → 3 scenes (36) per chunk
    assert [len(c) for c in chunks] == [36, 36, 36]
    assert [s.key for c in chunks for s in c] == [s.key for s in plan.specs]
    assert scene_chunks(plan, None) == [plan.specs]
    a = RenderSummary(total=3, rendered=2, skipped=1, wall_s=1.5, workers=2, failures=[FrameFailure("b", "e", 2)],
                      seconds={"build": 1.0, "render": 2.0, "write": 0.5}, frames=[FrameTiming("x", 0, 1.0, 0, 0, 0)])
    b = RenderSummary(total=2, rendered=1, skipped=1, wall_s=0.5, workers=2, failures=[FrameFailure("a", "e", 2)],
                      seconds={"build": 0.5, "render": 1.0, "write": 0.25}, frames=[FrameTiming("y", 0, 1.0, 0, 0, 0)])
    m = merge_render_summaries([a, b])
    assert (m.total, m.rendered, m.skipped, m.wall_s, m.workers) == (5, 3, 2, 2.0, 2)
    assert m.seconds == {"build": 1.5, "render": 3.0, "write": 0.75} and [f.key for f in m.failures] == ["a", "b"]
    assert [f.key for f in m.frames] == ["x", "y"]
