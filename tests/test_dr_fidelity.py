"""`poseforge render dr` with every OnePoseViaGen ingredient, end to end (1 scene x 2
views, 96x72, 2 spp): external texture variants (three re-textured copies of the model
in their own frames and scales, one wrong shape that must be rejected), BOP distractors
from a BOP models folder, CC-Textures floor and walls, physics placement. Checked:
`poseforge validate`, the files re-read, the variants' geometry against the catalog
model, the rendered floor against its texture set, and the settled layout of the
rendered spec against the mesh test."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from dr_fixtures import (
    make_bop_models,
    make_dr_catalog,
    make_external_variants,
    make_texture_library,
)
from PIL import Image

from pipeline.bop.validate import validate_dataset
from pipeline.commands import render
from pipeline.geometry.spec_geometry import load_canonical_mesh, object_mesh
from pipeline.planning.physics import check_settled
from pipeline.scene.raw_frame import read_exr_channels
from pipeline.scene.scene_spec import SceneSpec


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("dr_fidelity")
    cat = make_dr_catalog(root / "catalog")
    make_external_variants(root / "variants", cat, rid="crate")
    bop = make_bop_models(root / "bop" / "models")
    tex = make_texture_library(root / "cc_textures")
    out = root / "ds"
    parser = argparse.ArgumentParser(prog="poseforge")
    render.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["render", "dr", "--catalog", str(cat.root), "--out", str(out), "--objects", "crate",
                              "--scenes", "1", "--views", "2", "--resolution", "96x72", "--samples", "2",
                              "--denoiser", "none", "--quiet", "--variants-from", str(root / "variants"),
                              "--distractors-from", str(bop), "--textures-from", str(tex)])
    assert args.func(args) == 0
    return cat, out, root


def _specs(out):
    return [SceneSpec.from_dict(json.loads(p.read_text()))
            for p in sorted((out / ".poseforge" / "raw" / "train_pbr" / "000001").glob("*/spec.json"))]


@pytest.mark.blender
def test_dataset_validates_and_records_the_variants(dataset):
    cat, out, root = dataset
    report = validate_dataset(out)
    assert report.ok, report.summary()
    assert report.stats["instances"] == 8
    variants = json.loads((out / "models" / "models_variants.json").read_text())
    assert sorted(variants, key=int) == ["3", "10003", "20003", "30003"]  # the wrong shape (variant 4) is not used
    ext = {k: v for k, v in variants.items() if v["kind"] == "external"}
    assert sorted(Path(v["params"]["source"]).name for v in ext.values()) == [
        "variant_00.glb", "variant_01.obj", "variant_02.glb"]
    meta = json.loads((out / "dataset.json").read_text())
    rej = meta["variant_rejections"]
    assert [Path(r["path"]).name for r in rej] == ["zz_wrong_shape.glb"] and "not the same shape" in rej[0]["reason"]
    assert "zz_wrong_shape.glb" in (out / "report.md").read_text()
    # each accepted variant lies on the catalog model's surface (canonical frame, metres)
    ref = load_canonical_mesh(str(cat.glb_path("crate")))
    for k, v in ext.items():
        m = load_canonical_mesh(str(out / v["glb"]))
        _, d, _ = trimesh.proximity.closest_point(ref, m.vertices)
        assert d.max() < 0.001, (k, d.max())
        ply = trimesh.load(str(out / "models" / f"obj_{int(k):06d}.ply"), process=False)
        np.testing.assert_allclose(ply.vertices / 1000.0, m.vertices, atol=1e-6)
    # scene_gt and the sidecar say which variant each target is
    scene = out / "train_pbr" / "000001"
    gt = json.loads((scene / "scene_gt.json").read_text())
    side = json.loads((scene / "scene_objaversepose.json").read_text())
    for im in ("0", "1"):
        assert [g["obj_id"] for g in gt[im]] == [3, 10003, 20003, 30003]
        assert [(e["variant"], e["variant_kind"], e["base_obj_id"]) for e in side[im]] == [
            (0, None, 3), (1, "external", 3), (2, "external", 3), (3, "external", 3)]
    vis = meta["target_visibility"]
    assert vis["visib_fract"]["n"] == 8 and 0.0 <= vis["visib_fract"]["min"] <= vis["visib_fract"]["max"] <= 1.0
    assert vis["per_image_mean_px_count_visib"]["n"] == 2


@pytest.mark.blender
def test_bop_distractors_at_their_own_size(dataset):
    _, out, root = dataset
    info = json.loads((root / "bop" / "models" / "models_info.json").read_text())
    specs = _specs(out)
    assert len(specs) == 2
    bop = [o for o in specs[0].objects if (o.catalog_id or "").startswith("bop:")]
    assert len(bop) == 10  # bop_share 1.0: every distractor a BOP model
    for o in bop:
        obj_id = o.catalog_id.split(":")[1]
        size = np.array([info[obj_id][k] for k in ("size_x", "size_y", "size_z")]) / 1000.0
        np.testing.assert_allclose(object_mesh(o).extents, size, atol=1e-6)
        assert "models_distractors" in o.mesh_path and o.material.kind == "asset"
    meta = json.loads((out / "dataset.json").read_text())
    assert meta["sources"]["n_bop_distractors"] == 2
    assert [Path(p["path"]).name for p in meta["sources"]["distractor_problems"]] == ["obj_000003.ply"]


@pytest.mark.blender
def test_floor_and_walls_wear_the_texture_sets(dataset):
    _, out, _ = dataset
    meta = json.loads((out / "dataset.json").read_text())
    assert [Path(p["path"]).name for p in meta["sources"]["texture_problems"]] == ["Broken003"]
    for spec in _specs(out):
        floor = spec.support.material
        assert floor.kind == "textured" and floor.preset in ("Bricks001", "Planks002")
        walls = [o for o in spec.objects if o.instance_id in spec.frame["tags"]["wall_instance_ids"]]
        assert walls and all(w.material.kind == "textured" for w in walls)
        # the floor's pixels (no instance: the support) have the set's colour: red bricks, blue planks
        frame = out / ".poseforge" / "raw" / "train_pbr" / "000001" / f"{spec.frame['im_id']:06d}"
        inst = read_exr_channels(frame / "gt.exr")["instance"]
        rgb = np.asarray(Image.open(frame / "rgb.png"), dtype=np.float64)
        floor_px = rgb[(inst == 0) & (read_exr_channels(frame / "gt.exr")["depth"] > 0)]
        assert len(floor_px) > 50
        r, g, b = floor_px.mean(axis=0)
        if floor.preset == "Bricks001":
            assert r > 1.3 * b and r > 1.3 * g, (r, g, b)
        else:
            assert b > 1.3 * r and b > 1.3 * g, (r, g, b)


@pytest.mark.blender
def test_rendered_layout_is_physically_settled(dataset):
    _, out, _ = dataset
    meta = json.loads((out / "dataset.json").read_text())
    assert meta["placement"]["mode"] == "physics" and meta["placement"]["scenes_ok"] == 1
    spec = _specs(out)[0]
    assert spec.frame["tags"]["placement"] == "physics"
    objs = [o for o in spec.objects if o.instance_id not in spec.frame["tags"]["wall_instance_ids"]]
    check = check_settled([object_mesh(o) for o in objs], [np.asarray(o.T_world_object) for o in objs])
    assert check.ok, check
    assert all(o.lowest_m >= -0.001 for o in check.objects) and check.max_penetration_m <= 0.001
