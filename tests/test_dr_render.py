"""`poseforge render dr` end to end (1 scene x 2 views, 96x72, 1 spp): the train_pbr
files re-read and checked against ray casts of the written model PLYs at the written
GT poses and of the re-planned scene; the variants look different in the render;
re-running resumes without rewriting anything."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from benchmark_fixtures import run_render_cli as run_cli
from dr_fixtures import make_dr_catalog
from PIL import Image

from pipeline.bop.validate import validate_dataset
from pipeline.commands import render
from pipeline.core.frames import pose_from_bop
from pipeline.geometry.raycast import render_model_depth
from pipeline.geometry.spec_geometry import raycast_scene_for_spec
from pipeline.planning.dr import TEXTURED_MODELS_DIR, plan_dr

ARGS = ["--objects", "crate", "--scenes", "1", "--views", "2", "--resolution", "96x72", "--samples", "1",
        "--denoiser", "none", "--pool", "3", "--quiet"]


def _png(p):
    return np.asarray(Image.open(p))


def _files(out: Path) -> dict:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*"))
            if p.is_file() and ".poseforge" not in p.parts and p.name not in ("report.json", "report.md",
                                                                             render.SUMMARY_FILE)}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("dr_render")
    cat = make_dr_catalog(root / "catalog")
    out = root / "ds"
    assert run_cli(["render", "dr", "--catalog", str(cat.root), "--out", str(out), *ARGS]) == 0
    return cat, out


@pytest.mark.blender
def test_train_pbr_matches_geometry(dataset):
    cat, out = dataset
    summary = json.loads((out / render.SUMMARY_FILE).read_text())
    assert summary["images_rendered"] == 2 and summary["images_written"] == 2
    scene = out / "train_pbr" / "000001"
    gt, info = json.loads((scene / "scene_gt.json").read_text()), json.loads((scene / "scene_gt_info.json").read_text())
    cams = json.loads((scene / "scene_camera.json").read_text())
    models_info = json.loads((out / "models" / "models_info.json").read_text())
    assert sorted(models_info) == ["10003", "20003", "3", "30003"]
    variants = json.loads((out / "models" / "models_variants.json").read_text())
    assert [variants[k]["kind"] for k in ("3", "10003", "20003", "30003")] == [None, "baked", "hsv", "baked"]
    assert all((out / v["glb"]).is_file() and v["glb"].startswith(TEXTURED_MODELS_DIR) for v in variants.values())
    meta = json.loads((out / "dataset.json").read_text())
    assert meta["variants"] == variants and meta["protocol"] == "onepose-dr" and meta["split"] == "train_pbr"
    assert meta["parameters"]["distractors"]["n"] == 10 and meta["depth"]["ground_truth_depth_dir"] == "depth_gt"
    assert (out / "report.md").read_text().startswith("# poseforge DR fine-tuning dataset report")
    assert json.loads((out / "camera.json").read_text())["width"] == 96
    # the dataset re-planned: the same specs the render used
    plan = plan_dr(cat, out / TEXTURED_MODELS_DIR, overrides={"scenes_per_object": 1, "views.n_views": 2,
                                                               "camera.resolution": [96, 72], "render.samples": 1,
                                                               "variants.pool": 3},
                   record_ids=["crate"])
    colours = {}
    for spec in plan.specs:
        im = spec.frame["im_id"]
        K = np.asarray(cams[str(im)]["cam_K"]).reshape(3, 3)
        depth_gt = _png(scene / "depth_gt" / f"{im:06d}.png").astype(np.float64) * cams[str(im)]["depth_scale"]
        rgb = _png(scene / "rgb" / f"{im:06d}.png").astype(np.float64) / 255
        assert [g["obj_id"] for g in gt[str(im)]] == [3, 10003, 20003, 30003]
        instance = raycast_scene_for_spec(spec).render(K, np.asarray(spec.camera.T_world_cam), 96, 72).instance
        for k, g in enumerate(gt[str(im)]):
            ply = trimesh.load(str(out / "models" / f"obj_{g['obj_id']:06d}.ply"), process=False)  # mm
            R, t = pose_from_bop(g["cam_R_m2c"], g["cam_t_m2c"])
            model_depth = render_model_depth(ply, K, R, t * 1000.0, 96, 72)  # mm
            mask = _png(scene / "mask" / f"{im:06d}_{k:06d}.png") > 0
            visib = _png(scene / "mask_visib" / f"{im:06d}_{k:06d}.png") > 0
            sil = model_depth > 0
            assert (mask & sil).sum() / max((mask | sil).sum(), 1) >= 0.97
            # visible = this target is first in the whole (re-planned) scene, distractors included
            want = instance == k + 1
            assert (visib ^ want).sum() <= max(2, 0.05 * want.sum()), (im, k)
            assert info[str(im)][k]["px_count_visib"] == int(visib.sum())
            if visib.sum() >= 5:
                assert np.median(np.abs(depth_gt[visib] - model_depth[visib])) < 1.0  # mm
                colours.setdefault(g["obj_id"], []).append(rgb[visib].mean(axis=0))
    report = validate_dataset(out)
    assert report.ok, report.summary()
    assert report.stats["instances"] == 8
    # the texture variants reach Blender: their rendered colours differ from each other
    means = {k: np.mean(v, axis=0) for k, v in colours.items()}
    assert len(means) >= 3
    keys = sorted(means)
    diffs = [np.abs(means[a] - means[b]).max() for i, a in enumerate(keys) for b in keys[i + 1:]]
    assert min(diffs) > 0.03, means


@pytest.mark.blender
def test_rerun_resumes_without_rewriting(dataset):
    cat, out = dataset
    before = _files(out)
    assert run_cli(["render", "dr", "--catalog", str(cat.root), "--out", str(out), *ARGS]) == 0
    summary = json.loads((out / render.SUMMARY_FILE).read_text())
    assert summary["images_rendered"] == 0 and summary["images_skipped"] == 2
    report = json.loads((out / "report.json").read_text())
    assert report["scenes_skipped"] == 1
    assert _files(out) == before
    # the report is built once with the DR extras: in report.json as in dataset.json, one section in report.md
    meta = json.loads((out / "dataset.json").read_text())
    assert report["placement"] == meta["placement"] and report["target_visibility"] == meta["target_visibility"]
    assert meta["target_visibility"]["visib_fract"]["n"] == 8
    md = (out / "report.md").read_text()
    assert md.count("## Targets' visibility") == 1 and md.count("## Placement") == 1
    assert md.index("## Targets' visibility") > md.index("Frames not rendered")
