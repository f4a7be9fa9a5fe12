"""The BOP writer: files re-read and checked against the plan and the raw frames;
resume equals an uninterrupted run; missing frames reported; sensor vs GT depth."""
import hashlib
import json
import platform
import shutil

import cv2
import numpy as np
import pytest
from benchmark_fixtures import make_dataset, raycast_raw_frame

from pipeline.bop import schema
from pipeline.bop.writer import SIDECAR_FILE, depth_to_png_units, write_benchmark_dataset
from pipeline.core.frames import invert_transform, object_pose_in_camera, pose_from_bop
from pipeline.review.contact_sheet import make_contact_sheet
from pipeline.scene.frame_key import raw_frame_dir
from pipeline.scene.raw_frame import read_raw_frame


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("bop"))


def _files(root):
    """sha256 of every file except the run-dependent report."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and p.name not in ("report.json", "report.md")}


def test_layout_and_root_files(ds):
    cat, plan, raw, out, report = ds
    assert report["images_written"] == report["images_planned"] == len(plan.specs) == 16
    assert report["missing_frames"] == [] and report["failed_frames"] == [] and report["missed_visibility"] == []
    cam = json.loads((out / "camera.json").read_text())
    K = np.asarray(plan.specs[0].camera.K)
    assert (cam["fx"], cam["cy"], cam["width"], cam["height"], cam["depth_scale"]) == (K[0, 0], K[1, 2], 128, 96, 0.1)
    info = json.loads((out / "models" / "models_info.json").read_text())
    assert set(info) == {"1", "2"}
    assert info["1"]["size_x"] == pytest.approx(cat.records["lpart"].size[0] * 1000)
    for obj_id, rid in ((1, "lpart"), (2, "mug")):
        assert (out / "models" / f"obj_{obj_id:06d}.ply").read_bytes() == cat.ply_path(rid).read_bytes()
        pts = np.load(out / "models" / "shape_points" / f"obj_{obj_id:06d}.npy")
        assert pts.shape == (2048, 3) and pts.dtype == np.float32
        np.testing.assert_allclose(np.ptp(pts, axis=0), cat.records[rid].size, atol=5e-3)  # metres, canonical
        ring = json.loads((out / "camera_plans" / f"obj_{obj_id:06d}.json").read_text())
        assert len(ring["directions"]) == 500 and ring["kept_indices"] == plan.camera_plans[rid]["kept_indices"].tolist()
    targets = json.loads((out / "test_targets_bop19.json").read_text())
    assert len(targets) == 16 and targets[0] == {"im_id": 0, "inst_count": 1, "obj_id": 1, "scene_id": 1}
    meta = json.loads((out / "dataset.json").read_text())
    assert meta["protocol"] == "objaversepose-benchmark" and meta["seed"] == 0
    assert meta["parameters"]["views"]["n_views"] == 2 and "poseforge" in meta["versions"]
    assert meta["software"]["renderers"] == ["raycast-test"] and meta["depth"]["ground_truth_depth_dir"] == "depth_gt"
    # the machine is recorded under exactly the keys golden comparisons leave out
    data = schema.dataset_data_fields(meta)
    assert set(meta) - set(data) == set(schema.DATASET_ENVIRONMENT_KEYS)
    assert "trimesh" not in json.dumps(data) and platform.platform() not in json.dumps(data)
    assert "Unreachable visibility targets (planning): 0" in (out / "report.md").read_text()
    levels = report["visibility_by_level"]
    assert list(levels) == ["1", "0.75", "0.5", "0.25"]
    for level, v in levels.items():
        assert v["images"] == 4 and v["within_tolerance"] == 4 and abs(v["mean"] - float(level)) <= 0.05
    assert "| 0.25 | 4 |" in (out / "report.md").read_text()


def test_scene_files_match_the_plan_and_the_raw_frames(ds):
    cat, plan, raw, out, _ = ds
    for sid, specs in plan.scenes().items():
        sdir = out / "test" / f"{sid:06d}"
        gt = json.loads((sdir / "scene_gt.json").read_text())
        camj = json.loads((sdir / "scene_camera.json").read_text())
        info = json.loads((sdir / "scene_gt_info.json").read_text())
        side = json.loads((sdir / SIDECAR_FILE).read_text())
        assert list(gt) == list(camj) == list(info) == list(side) == [str(s.frame["im_id"]) for s in specs]
        for s in specs:
            im = str(s.frame["im_id"])
            T_wc = np.asarray(s.camera.T_world_cam)
            R, t = pose_from_bop(gt[im][0]["cam_R_m2c"], gt[im][0]["cam_t_m2c"])
            R0, t0 = object_pose_in_camera(T_wc, np.asarray(s.targets[0].T_world_object))
            np.testing.assert_allclose(R, R0, atol=1e-12)
            np.testing.assert_allclose(t, t0, atol=1e-9)
            T_cw = invert_transform(T_wc)
            np.testing.assert_allclose(np.reshape(camj[im]["cam_R_w2c"], (3, 3)), T_cw[:3, :3], atol=1e-12)
            np.testing.assert_allclose(camj[im]["cam_t_w2c"], T_cw[:3, 3] * 1000, atol=1e-9)
            np.testing.assert_allclose(np.reshape(camj[im]["cam_K"], (3, 3)), s.camera.K)
            frame = read_raw_frame(raw_frame_dir(raw, s))
            name = f"{int(im):06d}"
            depth = cv2.imread(str(sdir / "depth" / f"{name}.png"), cv2.IMREAD_UNCHANGED)
            depth_gt = cv2.imread(str(sdir / "depth_gt" / f"{name}.png"), cv2.IMREAD_UNCHANGED)
            assert depth.dtype == np.uint16 and depth.shape == (96, 128)
            # Ideal sensor: 1 mm quantized; GT: 0.1 mm units.
            np.testing.assert_allclose(depth_gt * 0.1, frame.depth * 1000, atol=0.051)
            np.testing.assert_allclose(depth * 0.1, frame.depth * 1000, atol=0.51)
            mask = cv2.imread(str(sdir / "mask" / f"{name}_000000.png"), cv2.IMREAD_UNCHANGED) > 0
            visib = cv2.imread(str(sdir / "mask_visib" / f"{name}_000000.png"), cv2.IMREAD_UNCHANGED) > 0
            np.testing.assert_array_equal(mask, frame.amodal[1])
            np.testing.assert_array_equal(visib, frame.instance == 1)
            rgb = cv2.imread(str(sdir / "rgb" / f"{name}.png"))[..., ::-1]
            np.testing.assert_array_equal(rgb, frame.rgb)
            e = info[im][0]
            assert e["px_count_visib"] == visib.sum() and e["visib_fract"] == pytest.approx(visib.sum() / e["px_count_all"])
            tags = s.frame["tags"]
            assert abs(e["visib_fract"] - tags["visibility_target"]) <= 0.05  # the level is hit in the "render"
            rec = cat.records[tags["catalog_id"]]
            assert side[im] == [{"obj_id": rec.obj_id, "catalog_id": rec.id, "category": rec.category,
                                 "symmetry": rec.symmetry, "size": rec.size,
                                 "occlusion_level": tags["occlusion_level"], "visib_fract_measured": e["visib_fract"],
                                 "shape_points_file": f"models/shape_points/obj_{rec.obj_id:06d}.npy"}]


def test_resume_equals_an_uninterrupted_run(ds, tmp_path):
    cat, plan, raw, out, _ = ds
    ref = _files(out)
    # A run killed inside scene 2: its marker never written, one mask half-done.
    part = tmp_path / "resumed"
    shutil.copytree(out, part)
    (part / "test" / "000002" / ".poseforge_scene.json").unlink()
    (part / "test" / "000002" / "scene_gt.json").unlink()
    (part / "test" / "000002" / "mask" / "000003_000000.png").write_bytes(b"garbage")
    scene1 = (part / "test" / "000001" / "scene_gt.json").stat().st_mtime_ns
    rep = write_benchmark_dataset(plan, raw, part)
    assert rep["scenes_skipped"] == 1 and rep["images_written"] == 16
    assert (part / "test" / "000001" / "scene_gt.json").stat().st_mtime_ns == scene1  # not redone
    assert _files(part) == ref


def test_missing_raw_frames_are_reported_and_completed_later(ds, tmp_path):
    cat, plan, raw, out, _ = ds
    raw2 = tmp_path / "raw"
    shutil.copytree(raw, raw2)
    victim = plan.specs[5]
    shutil.rmtree(raw_frame_dir(raw2, victim))
    out2 = tmp_path / "out"
    rep = write_benchmark_dataset(plan, raw2, out2, render_failures=[{"key": victim.key, "reason": "Cycles crashed"}])
    assert rep["missing_frames"] == [victim.key] and rep["images_written"] == 15
    assert rep["render_failures"][0]["reason"] == "Cycles crashed"
    assert victim.key in (out2 / "report.md").read_text()
    sdir = out2 / "test" / f"{victim.frame['scene_id']:06d}"
    assert str(victim.frame["im_id"]) not in json.loads((sdir / "scene_gt.json").read_text())
    assert not (sdir / ".poseforge_scene.json").exists()
    raycast_raw_frame(victim, raw_frame_dir(raw2, victim))  # re-rendered
    rep = write_benchmark_dataset(plan, raw2, out2)
    assert rep["missing_frames"] == [] and rep["images_written"] == 16 and rep["scenes_skipped"] == 1
    assert _files(out2) == _files(out)


class _HalfBlind:
    """A depth model that loses the left half of the image."""
    name = "half-blind"

    def simulate(self, frame, spec, rng):
        d = frame.depth.copy()
        d[:, : d.shape[1] // 2] = 0
        return d


def test_sensor_depth_is_separate_from_ground_truth(ds, tmp_path):
    cat, plan, raw, out, _ = ds
    out2 = tmp_path / "out"
    rep = write_benchmark_dataset(plan, raw, out2, depth_model=_HalfBlind(), depth_scale_mm=1.0)
    assert rep["depth_model"] == "half-blind"
    sdir = out2 / "test" / "000001"
    depth = cv2.imread(str(sdir / "depth" / "000000.png"), cv2.IMREAD_UNCHANGED)
    depth_gt = cv2.imread(str(sdir / "depth_gt" / "000000.png"), cv2.IMREAD_UNCHANGED)
    assert (depth[:, :64] == 0).all() and (depth_gt[:, :64] > 0).any()
    info = json.loads((sdir / "scene_gt_info.json").read_text())["0"][0]
    ref = json.loads((out / "test" / "000001" / "scene_gt_info.json").read_text())["0"][0]
    mask = cv2.imread(str(sdir / "mask" / "000000_000000.png"), cv2.IMREAD_UNCHANGED) > 0
    assert info["px_count_valid"] == (mask[:, 64:]).sum() < ref["px_count_valid"]
    assert {k: v for k, v in info.items() if k != "px_count_valid"} == {k: v for k, v in ref.items() if k != "px_count_valid"}
    assert json.loads((sdir / "scene_camera.json").read_text())["0"]["depth_scale"] == 1.0


def test_depth_encoding_overflow_becomes_invalid():
    units, over = depth_to_png_units(np.array([[0.0, 1.23456, 7.0]]), 0.1)
    assert units.tolist() == [[0, 12346, 0]] and over == 1


def test_contact_sheet_draws_the_gt(ds, tmp_path):
    out = ds[3]
    png = make_contact_sheet(out, tmp_path / "sheet.png", max_images=4, tile_width=128)
    img = cv2.imread(str(png))[..., ::-1]
    assert img.shape == (2 * 96, 2 * 2 * 128, 3)
    # The green y axis and the yellow visible-mask outline are drawn on the RGB tiles.
    green = (img[..., 1] > 200) & (img[..., 0] < 60) & (img[..., 2] < 60)
    yellow = (img[..., 0] > 200) & (img[..., 1] > 180) & (img[..., 2] < 60)
    assert green.sum() > 10 and yellow.sum() > 10


def test_a_changed_plan_rewrites_its_scenes(ds, tmp_path):
    cat, plan, raw, out, _ = ds
    out2 = tmp_path / "out"
    shutil.copytree(out, out2)
    stale = out2 / "test" / "000001" / "rgb" / "000099.png"
    stale.write_bytes(b"old")
    rep = write_benchmark_dataset(plan, raw, out2, depth_scale_mm=0.2)  # other settings: nothing is reused
    assert rep["scenes_skipped"] == 0 and not stale.exists()
    assert json.loads((out2 / "test" / "000001" / "scene_camera.json").read_text())["0"]["depth_scale"] == 0.2


def test_an_edited_model_replaces_its_ply_and_shape_points(tmp_path):
    """`poseforge annotate` rotates a model in place (same vertex count, same PLY size):
    a later write must copy the new PLY and resample the shape points."""
    import trimesh

    from pipeline.bop.writer import write_models

    catalog, plan, raw_root, out, _ = make_dataset(tmp_path, names=("lpart",), n_views=1)
    ply = out / "models" / "obj_000001.ply"
    pts_path = out / "models" / "shape_points" / "obj_000001.npy"
    before_ply, before_pts = ply.read_bytes(), np.load(pts_path)
    Ry = trimesh.transformations.rotation_matrix(np.pi, [0, 1, 0])
    for path, scale in ((catalog.glb_path("lpart"), 1.0), (catalog.ply_path("lpart"), 1000.0)):
        mesh = trimesh.load(path, force="mesh", process=False)
        mesh.apply_transform(Ry)
        data = mesh.export(file_type=path.suffix[1:])
        tmp = path.with_suffix(".new" + path.suffix)
        tmp.write_bytes(data)
        tmp.replace(path)  # atomic, as annotate writes
    assert write_models(plan, out) == {}
    assert ply.read_bytes() == catalog.ply_path("lpart").read_bytes() != before_ply
    after_pts = np.load(pts_path)
    # The L-part is not symmetric about y: a half turn moves its shape, and the new points
    # lie on the rotated model.
    np.testing.assert_allclose(after_pts.mean(axis=0)[[0, 2]], -before_pts.mean(axis=0)[[0, 2]], atol=2e-3)
