"""Each bridge's export re-read the way that method's own loader reads it, at the
upstream commit its module names: file names, keys, dtypes, units and the loader's
filters (SAM-6D's 8-pixel and centroid drops, GigaPose's target/detection look-ups,
MegaPose's ``keep_bop19`` assertion, FoundationPose's depth cut, GenPose2's validity
checks, NOCS ``detect_eval.py`` result files).

The readers below are written here from the facts recorded in the bridge docstrings
(no upstream code): they open the exported files by the paths the method builds and
fail where the method would fail (``KeyError``, ``IndexError`` or ``AssertionError`` in
the method become assertion failures here). Fault-injected copies of the ray-cast
benchmark (depth holes, an emptied mask, a target list without an image) show that the
readers do fail on what the loaders reject, and that the exports leave such items out
and name them.
"""
from __future__ import annotations

import glob
import json
import os
import pickle
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh
from benchmark_fixtures import make_dataset
from PIL import Image

from pipeline.bop.reader import BopDataset
from pipeline.bridges import gigapose, megapose, sam6d
from pipeline.bridges.bop_method import export_bop_method, gt_detections
from pipeline.bridges.foundationpose import POSES_SUBDIR, export_foundationpose
from pipeline.bridges.nocs import import_nocs
from pipeline.bridges.omni6dpose import export_omni6dpose
from pipeline.cli import main

UPSTREAM = {sam6d: "JiehongLin/SAM-6D@1c2543b3", gigapose: "nv-nguyen/gigapose@17fcf97f",
            megapose: "megapose6d/megapose6d@f3b8e124"}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("upstream")
    _, _, _, out, _ = make_dataset(root, names=("lpart", "mug"), n_views=2)
    return out


@pytest.fixture(scope="module")
def sensor_dataset(tmp_path_factory) -> Path:
    """The same benchmark with the parametric stereo sensor (real holes in the depth)."""
    root = tmp_path_factory.mktemp("upstream_sensor")
    _, _, _, out, _ = make_dataset(root, names=("lpart", "mug"), n_views=2, depth_model="parametric")
    return out


def test_every_bridge_names_the_commit_it_was_checked_against():
    from pipeline.bridges import foundationpose, genpose, nocs, omni6dpose

    for mod, sha in UPSTREAM.items():
        assert mod.LAYOUT.checked_against == sha and sha.split("@")[1] in mod.__doc__
    for mod, sha in ((foundationpose, "bf251834"), (genpose, "1a1a907f"), (omni6dpose, "1a1a907f"),
                     (nocs, "dd58dbf6")):
        assert f"commit {sha}" in " ".join(mod.__doc__.split()), mod.__name__
    assert "detect_eval.py" in nocs.__doc__ and "demo.py" not in nocs.__doc__
    assert "models/models_eval" not in sam6d.__doc__


# ---------------------------------------------------------------- shared: RLE as the loaders decode it
def _rle_decode(rle: dict) -> np.ndarray:
    """COCO uncompressed RLE → (h, w) bool: runs alternate 0/1 starting with 0, over the
    column-major (Fortran) flattening (pycocotools / bop_toolkit's rle_to_binary_mask)."""
    h, w = rle["size"]
    flat = np.repeat(np.arange(len(rle["counts"])) % 2 == 1, rle["counts"])
    assert flat.size == h * w
    return flat.reshape((w, h)).T


def _depth_png(path: Path) -> np.ndarray:
    return np.array(Image.open(path), dtype=np.float64)


def _write_depth_png(path: Path, depth_png: np.ndarray) -> None:
    path.unlink()  # replace the file, never write through a link
    assert cv2.imwrite(str(path), depth_png.astype(np.uint16))


# ---------------------------------------------------------------- SAM-6D (1c2543b3)
def _sam6d_square(mask: np.ndarray) -> tuple[int, int, int, int]:
    """get_bbox's crop, step by step: box (end-exclusive), side = longer side capped by
    the shorter image side, centred (integer halves), shifted back into the image."""
    H, W = mask.shape
    ys, xs = np.where(mask)
    y1, y2, x1, x2 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    b = min(max(y2 - y1, x2 - x1), min(H, W))
    cy, cx = int((y1 + y2) / 2), int((x1 + x2) / 2)
    y1, y2, x1, x2 = cy - int(b / 2), cy + int(b / 2), cx - int(b / 2), cx + int(b / 2)
    if y1 < 0:
        y2, y1 = y2 - y1, 0
    if x1 < 0:
        x2, x1 = x2 - x1, 0
    if y2 > H:
        y1, y2 = y1 - (y2 - H), H
    if x2 > W:
        x1, x2 = x1 - (x2 - W), W
    return y1, y2, x1, x2


def _sam6d_instance(data_root: Path, name: str, det: dict, diameters: dict) -> bool:
    """Does BOPTestset.get_instance keep this detection? (paths, units and filters of
    the module docstring; depth through PIL, / 1000 × depth_scale → m)."""
    scene = data_root / name / "test" / f"{det['scene_id']:06d}"
    cam = json.loads((scene / "scene_camera.json").read_text())[str(det["image_id"])]
    K = np.array(cam["cam_K"]).reshape(3, 3)
    depth = _depth_png(scene / "depth" / f"{det['image_id']:06d}.png") / 1000.0 * cam["depth_scale"]
    assert any((scene / "rgb" / f"{det['image_id']:06d}{ext}").is_file() for ext in (".jpg", ".png"))
    h, w = det["segmentation"]["size"]
    assert (h, w) == depth.shape
    mask = _rle_decode(det["segmentation"]) & (depth > 0)
    if mask.sum() <= 8:  # minimum_n_point
        return False
    y1, y2, x1, x2 = _sam6d_square(mask)
    choose = mask[y1:y2, x1:x2].astype(np.float32).flatten().nonzero()[0]
    # the crop's point image (float32), flattened, at the chosen pixels
    vv, uu = np.mgrid[y1:y2, x1:x2].astype(np.float32)
    z = depth[y1:y2, x1:x2].astype(np.float32)
    cloud = np.stack([(uu - K[0, 2]) * z / K[0, 0], (vv - K[1, 2]) * z / K[1, 1], z], axis=-1).reshape(-1, 3)[choose]
    near = np.linalg.norm(cloud - cloud.mean(axis=0), axis=1) < diameters[det["category_id"]] * 0.6
    return int(near.sum()) >= 8


def _sam6d_pem_read(data_root: Path, name: str, detections_path: Path) -> dict[str, int]:
    """test_bop.py's pass over the detections file: ``{scene_image key: instances kept}``;
    an image with none is where ``instances[0]`` raises."""
    models = data_root / name / "models"
    obj_ids = sorted(int(Path(p).name[4:10]) for p in glob.glob(str(models / "*.ply")))
    info = json.loads((models / "models_info.json").read_text())
    assert sorted(int(k) for k in info) == obj_ids  # render_bop_templates: one template folder per key
    diameters = {int(k): v["diameter"] / 1000.0 for k, v in info.items()}
    per_image: dict[str, list] = {}
    for det in json.loads(detections_path.read_text()):
        assert isinstance(det["scene_id"], int) and isinstance(det["image_id"], int)
        per_image.setdefault(f"{det['scene_id']:06d}_{det['image_id']:06d}", []).append(det)
    kept = {}
    for key, dets in per_image.items():
        assert "time" in dets[0]
        kept[key] = sum(det["category_id"] in obj_ids and _sam6d_instance(data_root, name, det, diameters)
                        for det in dets if det["score"] > 0.25)
    return kept


def _sam6d_unfiltered(ds: BopDataset, tmp: Path) -> Path:
    path = tmp / "unfiltered.json"
    path.write_text(json.dumps(gt_detections(ds).detections))
    return path


def _hole_depth(copy: Path) -> dict:
    """Doctor the sensor depth of a copy: scene 1 image 0 loses all depth on its object,
    image 1 keeps 5 pixels, image 2 keeps 12 pixels, half at the surface and half 6 m
    behind (their centroid is far from both: the centroid filter). Returns the images."""
    scene = copy / "test" / "000001"
    for im_id, keep in ((0, 0), (1, 5), (2, 12)):
        mask = cv2.imread(str(scene / "mask_visib" / f"{im_id:06d}_000000.png"), -1) > 0
        path = scene / "depth" / f"{im_id:06d}.png"
        d = _depth_png(path)
        ys, xs = np.nonzero(mask & (d > 0))
        d[mask] = 0
        d[ys[:keep], xs[:keep]] = _depth_png(path)[ys[:keep], xs[:keep]]
        if im_id == 2:
            d[ys[:keep:2], xs[:keep:2]] += 60000  # + 6 m in 0.1 mm units
        _write_depth_png(path, d)
    return {(1, 0): "0 visible pixels", (1, 1): "5 visible pixels", (1, 2): "depth points within"}


def test_sam6d_pem_finds_no_empty_image_and_the_drops_are_listed(dataset, tmp_path):
    copy = tmp_path / "ds"
    shutil.copytree(dataset, copy)
    expected = _hole_depth(copy)
    ds = BopDataset(copy)
    out = tmp_path / "sam6d"
    assert main(["export", "bop-method", "--method", "sam6d", str(copy), str(out)]) == 0
    root = out / "tudl"
    m = json.loads((root / "poseforge_export.json").read_text())
    assert m["checked_against"] == "JiehongLin/SAM-6D@1c2543b3" and m["detections"] == ["detections/result_tudl.json"]
    # the loader, unchanged, on the raw GT detections: these images would stop test_bop.py
    raw = _sam6d_pem_read(out, "tudl", _sam6d_unfiltered(ds, tmp_path))
    assert {k for k, n in raw.items() if n == 0} == {f"{s:06d}_{i:06d}" for s, i in expected}
    # on the export: every image it lists has an instance, and only those three were dropped
    kept = _sam6d_pem_read(out, "tudl", out / m["detections"][0])
    assert kept and min(kept.values()) >= 1
    assert len(kept) == len(raw) - len(expected)
    assert {(s["scene_id"], s["im_id"]): s["reason"] for s in m["skipped"]}.keys() == expected.keys()
    for s in m["skipped"]:
        assert expected[(s["scene_id"], s["im_id"])] in s["reason"] and s["obj_id"] == 1 and s["inst"] == 0
    assert "SAM-6D's own segmentation" in (out / "HOWTO_sam6d.txt").read_text()
    assert "NOT" in (out / "HOWTO_sam6d.txt").read_text()


def test_sam6d_pem_reads_a_sensor_depth_export(sensor_dataset, tmp_path):
    ds = BopDataset(sensor_dataset)
    out = tmp_path / "sam6d"
    m = export_bop_method(ds, out, "sam6d")
    kept = _sam6d_pem_read(out, "tudl", out / m["detections"][0])
    assert kept and min(kept.values()) >= 1
    raw = _sam6d_pem_read(out, "tudl", _sam6d_unfiltered(ds, tmp_path))
    # exactly the detections SAM-6D drops are skipped, the others exported
    assert sum(kept.values()) == sum(raw.values())
    n_gt = sum(len(ds.gt(s, i)) for s in ds.scene_ids() for i in ds.image_ids(s))
    assert sum(kept.values()) + len(m["skipped"]) == n_gt


def test_sam6d_crop_window_is_get_bbox_s_crop():
    rng = np.random.default_rng(17)
    for _ in range(300):
        H, W = rng.integers(8, 60, size=2)
        mask = np.zeros((H, W), bool)
        y0, x0 = rng.integers(0, H), rng.integers(0, W)
        mask[y0:y0 + rng.integers(1, H + 1), x0:x0 + rng.integers(1, W + 1)] = True  # boxes at edges, wider than H
        mask &= rng.random((H, W)) < 0.7
        if mask.any():
            assert sam6d.crop_window(mask) == _sam6d_square(mask)


@pytest.mark.parametrize("case", ["no pixels", "few pixels", "spread", "kept"])
def test_sam6d_drop_reason_matches_the_loader_reading(case, tmp_path):
    """The export's filter (pipeline) against the reader here, on one synthetic image
    where the mask is wider than the image's shorter side (the crop cuts it)."""
    H, W = 40, 90
    K = np.array([[60.0, 0, 44.5], [0, 60.0, 19.5], [0, 0, 1]])
    mask = np.zeros((H, W), bool)
    mask[10:30, 2:88] = True
    depth = np.where(mask, 0.5, 0.0)
    if case == "no pixels":
        depth[:] = 0
    elif case == "few pixels":
        depth[mask] = 0
        depth[20, 40:48] = 0.5
    elif case == "spread":
        depth[mask] = 0
        depth[20, 10:80:7] = 0.5
        depth[20, 13:80:7] = 5.0
    scene = tmp_path / "tudl" / "test" / "000001"
    (scene / "depth").mkdir(parents=True)
    (scene / "rgb").mkdir()
    cv2.imwrite(str(scene / "rgb" / "000000.png"), np.zeros((H, W, 3), np.uint8))
    cv2.imwrite(str(scene / "depth" / "000000.png"), np.rint(depth * 10000).astype(np.uint16))
    (scene / "scene_camera.json").write_text(json.dumps({"0": {"cam_K": K.ravel().tolist(), "depth_scale": 0.1}}))
    from pipeline.bridges.common import mask_to_rle

    det = {"scene_id": 1, "image_id": 0, "category_id": 1, "score": 1.0, "segmentation": mask_to_rle(mask)}
    loader_keeps = _sam6d_instance(tmp_path, "tudl", det, {1: 0.1})
    assert (sam6d.drop_reason(mask, depth, K, 0.1) is None) == loader_keeps
    assert loader_keeps == (case == "kept")


# ---------------------------------------------------------------- GigaPose (17fcf97f)
def _gigapose_read(root_dir: Path, name: str) -> dict[str, list]:
    """GigaPoseTestSet at HEAD, localization setting: the detections file found by name,
    targets grouped per image, then every image of the converted split (scene_camera.json
    keys) looked up in both. Returns the detections each image's targets select."""
    det_dir = root_dir / "default_detections" / "core19_model_based_unseen" / "cnos-fastsam"
    files = [f for f in os.listdir(det_dir) if name in f]
    assert len(files) == 1  # HEAD takes the first listdir entry: more would be ambiguous
    dets = json.loads((det_dir / files[0]).read_text())
    assert json.loads((root_dir / "cnos-fastsam" / gigapose.CNOS_FILES[name]).read_text()) == dets  # before 66b58a6
    by_image: dict[str, list] = {}
    for d in dets:
        by_image.setdefault(f"{int(d['scene_id']):06d}_{int(d['image_id']):06d}", []).append(d)
    targets = json.loads((root_dir / name / "test_targets_bop19.json").read_text())
    selected: dict[str, list] = {}
    for t in targets:
        key = f"{t['scene_id']:06d}_{t['im_id']:06d}"
        assert key in by_image, f"target image {key} has no detection"  # len(selected) == len(test_list)
        own = [d for d in by_image[key] if d["category_id"] == t["obj_id"]] or by_image[key]
        selected.setdefault(key, []).extend(sorted(own, key=lambda d: d["score"], reverse=True)[:16])
    info = json.loads((root_dir / name / "models" / "models_info.json").read_text())
    for scene in sorted((root_dir / name / "test").iterdir()):
        cams = json.loads((scene / "scene_camera.json").read_text())
        gts = json.loads((scene / "scene_gt.json").read_text())
        gt_infos = json.loads((scene / "scene_gt_info.json").read_text())
        assert set(gts) == set(cams) == set(gt_infos)  # the imagewise keys must all have camera.json
        for im in cams:
            key = f"{int(scene.name):06d}_{int(im):06d}"
            assert key in selected  # test_list[image_key] and cnos_dets[image_key]
            assert list((scene / "rgb").glob(f"{int(im):06d}.*")) and (scene / "depth" / f"{int(im):06d}.png").is_file()
            for k in range(len(gts[im])):
                assert (scene / "mask_visib" / f"{int(im):06d}_{k:06d}.png").is_file()
                assert str(gts[im][k]["obj_id"]) in info
            for d in selected[key]:
                assert _rle_decode(d["segmentation"]).shape == np.array(Image.open(scene / "rgb" / f"{int(im):06d}.png")).shape[:2]
    return selected


def test_gigapose_loads_every_exported_image_at_head(dataset, tmp_path):
    copy = tmp_path / "ds"
    shutil.copytree(dataset, copy)
    # scene 1 image 3 leaves the target list; scene 2 image 5's target loses its visible mask
    targets = json.loads((copy / "test_targets_bop19.json").read_text())
    (copy / "test_targets_bop19.json").write_text(json.dumps(
        [t for t in targets if (t["scene_id"], t["im_id"]) != (1, 3)]))
    emptied = copy / "test" / "000002" / "mask_visib" / "000005_000000.png"
    emptied.unlink()
    cv2.imwrite(str(emptied), np.zeros((96, 128), np.uint8))
    out = tmp_path / "giga"
    assert main(["export", "bop-method", "--method", "gigapose", str(copy), str(out)]) == 0
    m = json.loads((out / "tudl" / "poseforge_export.json").read_text())
    assert m["checked_against"] == "nv-nguyen/gigapose@17fcf97f"
    selected = _gigapose_read(out, "tudl")
    ds = BopDataset(copy)
    all_images = {(s, i) for s in ds.scene_ids() for i in ds.image_ids(s)}
    assert {(int(k[:6]), int(k[7:])) for k in selected} == all_images - {(1, 3), (2, 5)}
    skipped_images = {(s["scene_id"], s["im_id"]) for s in m["skipped"] if "inst" not in s}
    assert skipped_images == {(1, 3), (2, 5)}
    assert any(s.get("inst") == 0 and (s["scene_id"], s["im_id"]) == (2, 5) and "empty" in s["reason"]
               for s in m["skipped"])
    # the scene files are filtered copies, the source dataset untouched, also over an export that linked them
    assert not (out / "tudl" / "test" / "000001" / "scene_gt.json").is_symlink()
    export_bop_method(ds, tmp_path / "again", "megapose")
    assert (tmp_path / "again" / "tudl" / "test" / "000001" / "scene_gt.json").is_symlink()
    export_bop_method(ds, tmp_path / "again", "gigapose")
    assert not (tmp_path / "again" / "tudl" / "test" / "000001" / "scene_gt.json").is_symlink()
    for f in ("scene_gt.json", "scene_camera.json", "scene_gt_info.json"):
        assert "3" in json.loads((copy / "test" / "000001" / f).read_text())
    # depth: GigaPose divides the PNG by its fixed depth_scale 10.0 → mm
    d = _depth_png(out / "tudl" / "test" / "000001" / "depth" / "000000.png") / 10.0
    assert np.allclose(d, ds.depth_mm(1, 0)) and ds.camera["depth_scale"] == 0.1 and m["notes"] == []
    # the un-filtered dataset would stop the loader: a target image without detections
    out2 = tmp_path / "giga_raw"
    export_bop_method(BopDataset(dataset), out2, "gigapose")
    (out2 / "tudl" / "test_targets_bop19.json").write_text(json.dumps(targets))
    det = next(out2.glob("default_detections/*/*/*.json"))
    det.write_text(json.dumps([d for d in json.loads(det.read_text()) if (d["scene_id"], d["image_id"]) != (2, 5)]))
    (out2 / "cnos-fastsam" / det.name).write_text(det.read_text())
    with pytest.raises(AssertionError, match="000002_000005"):
        _gigapose_read(out2, "tudl")


def test_gigapose_refuses_an_ambiguous_detections_folder(dataset, tmp_path):
    out = tmp_path / "giga"
    stale = out / gigapose.DEFAULT_DETECTIONS_DIR / "cnos-fastsam_tudl-test_other.json"
    stale.parent.mkdir(parents=True)
    stale.write_text("[]")
    assert main(["export", "bop-method", "--method", "gigapose", str(dataset), str(out)]) == 1
    m = json.loads((out / "tudl" / "poseforge_export.json").read_text())
    assert any(stale.name in p for p in m["problems"])


# ---------------------------------------------------------------- MegaPose (f3b8e124)
def test_megapose_bop_dataset_reads_the_export(dataset, tmp_path):
    ds = BopDataset(dataset)
    out = tmp_path / "mp"
    assert main(["export", "bop-method", "--method", "megapose", str(dataset), str(out)]) == 0
    ds_dir = out / "tudl"
    m = json.loads((ds_dir / "poseforge_export.json").read_text())
    assert m["detections"] == [] and not list(out.glob("**/*detections*.json"))
    assert "no input for external detections" in (out / "HOWTO_megapose.txt").read_text()
    frame_index = []
    for scene_dir in (ds_dir / "test").iterdir():  # every entry is a scene: int(name) and its files
        scene_id = int(scene_dir.name)
        cams = json.loads((scene_dir / "scene_camera.json").read_text())
        gts = json.loads((scene_dir / "scene_gt.json").read_text())
        infos = json.loads((scene_dir / "scene_gt_info.json").read_text())
        for view_id, cam in cams.items():
            frame_index.append((scene_id, int(view_id)))
            K = np.array(cam["cam_K"]).reshape(3, 3)
            assert np.allclose(K, ds.camera_K(scene_id, int(view_id)))
            rgb = np.array(Image.open(scene_dir / "rgb" / f"{int(view_id):06d}.png"))[..., :3]
            depth = _depth_png(scene_dir / "depth" / f"{int(view_id):06d}.png") * cam["depth_scale"] / 1000
            assert depth.shape == rgb.shape[:2]
            assert np.allclose(depth, ds.depth_mm(scene_id, int(view_id)) / 1000.0)
            if "cam_R_w2c" in cam:
                T_cw = np.eye(4)
                T_cw[:3, :3], T_cw[:3, 3] = np.reshape(cam["cam_R_w2c"], (3, 3)), np.array(cam["cam_t_w2c"]) * 0.001
                assert np.allclose(T_cw[:3, :3] @ T_cw[:3, :3].T, np.eye(3), atol=1e-6)
            for n, (gt, info) in enumerate(zip(gts[view_id], infos[view_id])):
                g = ds.gt(scene_id, int(view_id))[n]
                assert np.allclose(np.reshape(gt["cam_R_m2c"], (3, 3)), g.R, atol=1e-6)
                assert np.allclose(np.array(gt["cam_t_m2c"]) * 0.001, g.t / 1000.0)
                x, y, w, h = info["bbox_visib"]
                segm = np.array(Image.open(scene_dir / "mask_visib" / f"{int(view_id):06d}_{n:06d}.png")) == 255
                ys, xs = np.nonzero(segm)
                assert [x, y, x + w, y + h] == [xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]
                assert 0 <= info["visib_fract"] <= 1
                assert f"obj_{int(gt['obj_id']):06d}" in {f"obj_{k:06d}" for k in ds.models_info}
    # keep_bop19: merge with the targets, asserting every target image is there
    targets = {(t["scene_id"], t["im_id"]) for t in json.loads((ds_dir / "test_targets_bop19.json").read_text())}
    assert len(set(frame_index) & targets) == len(targets)
    # BOPObjectDataset: models_info keys → obj_XXXXXX.ply in mm with a diameter
    info = json.loads((ds_dir / "models" / "models_info.json").read_text())
    for k, v in info.items():
        mesh = trimesh.load_mesh(ds_dir / "models" / f"obj_{int(k):06d}.ply")
        assert np.allclose(mesh.extents, [v["size_x"], v["size_y"], v["size_z"]], rtol=1e-3)  # mm
        assert v["diameter"] > 10


# ---------------------------------------------------------------- FoundationPose (bf251834)
def test_foundationpose_reader_and_run_demo_names(dataset, tmp_path):
    ds = BopDataset(dataset)
    out = tmp_path / "fp"
    m = export_foundationpose(ds, out)
    script = (out / "run_foundationpose.sh").read_text()
    for f in m["folders"]:
        video_dir = str(out / f["folder"])
        color_files = sorted(glob.glob(f"{video_dir}/rgb/*.png"))
        id_strs = [os.path.basename(c).replace(".png", "") for c in color_files]
        K = np.loadtxt(f"{video_dir}/cam_K.txt").reshape(3, 3)
        assert np.allclose(K, ds.camera_K(f["scene_id"], f["frames"][0]["im_id"]))
        for c, fr in zip(color_files, f["frames"]):
            raw_depth = cv2.imread(c.replace("rgb", "depth"), -1)
            assert raw_depth.dtype == np.uint16 and raw_depth.ndim == 2
            depth = raw_depth / 1e3
            depth[(depth < 0.001) | (depth >= np.inf)] = 0
            assert np.abs(depth - ds.depth_mm(f["scene_id"], fr["im_id"]) / 1000.0).max() <= 0.5e-3 + 1e-12
            mask = cv2.imread(c.replace("rgb", "masks"), -1)
            assert mask.ndim == 2 and set(np.unique(mask)) <= {0, 255}
            assert (mask.astype(bool) & (depth >= 0.001)).sum() >= 4  # register() refines (else it guesses)
        # run_demo.py writes <debug_dir>/ob_in_cam/<id_str>.txt; the importer reads the same names
        assert '--debug_dir "$HERE/$1/fp_out"' in script and POSES_SUBDIR == "fp_out/ob_in_cam"
        assert id_strs == [f"{fr['im_id']:06d}" for fr in f["frames"]]
        mesh = trimesh.load(out / f["mesh"])  # as run_demo.py loads --mesh_file
        assert isinstance(mesh, trimesh.Trimesh) and mesh.extents.max() < 1.0  # metres


# ---------------------------------------------------------------- GenPose2 (1a1a907f) / Omni6DPoseAPI
def test_genpose2_real_mode_dataset_reads_every_valid_object(dataset, tmp_path):
    os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")
    ds = BopDataset(dataset)
    out = tmp_path / "omni"
    m = export_omni6dpose(ds, out)
    obj_meta = json.loads((out / "obj_meta.json").read_text())
    labels = {c["label"] for c in obj_meta["class_list"]}
    # mode 'real': <data_path>/*/ then **/*_color.png per folder, sorted, every real_drop-th (1)
    prefixes = [p[: -len("color.png")] for p in glob.glob(str(out / "*" / "**" / "*_color.png"), recursive=True)]
    folders = sorted({os.path.dirname(p) for p in prefixes})
    img_list = [p for folder in folders for p in sorted(q for q in prefixes if os.path.dirname(q) == folder)[::1]]
    rows = 0
    for prefix in img_list:
        meta = json.loads(Path(prefix + "meta.json").read_text())
        rgb = cv2.imread(prefix + "color.png")[:, :, ::-1]
        depth = cv2.imread(prefix + "depth.exr", cv2.IMREAD_ANYCOLOR | cv2.IMREAD_ANYDEPTH)
        depth = depth[:, :, 0] if depth.ndim == 3 else depth
        depth[depth > 1e3] = 0
        mask = cv2.imread(prefix + "mask.exr", cv2.IMREAD_ANYCOLOR | cv2.IMREAD_ANYDEPTH)
        mask = np.array((mask[:, :, 2] if mask.ndim == 3 else mask) * 255, dtype=np.uint8)
        assert mask.shape == depth.shape == rgb.shape[:2]
        intr = meta["camera"]["intrinsics"]
        assert rgb.shape[0] / intr["height"] == rgb.shape[1] / intr["width"] == 1.0
        for key, obj in meta["objects"].items():
            if not obj["is_valid"]:
                continue
            assert obj["meta"]["oid"] in obj_meta["instance_dict"]  # else GenPose2 moves to the next item
            object_mask = mask == int(key.split("_")[0])  # ImageMetaData: mask_id from the key
            assert object_mask.any() and (object_mask & (depth > 0)).sum() > 1
            assert obj["meta"]["class_label"] in labels and len(obj["meta"]["bbox_side_len"]) == 3
            assert np.isclose(np.linalg.norm(obj["quaternion_wxyz"]), 1.0)
            rows += 1
    n_visible = sum(1 for s in ds.scene_ids() for i in ds.image_ids(s) for g in ds.gt(s, i)
                    if (cv2.imread(str(ds.scene_dir(s) / "mask_visib" / f"{i:06d}_{g.index:06d}.png"), -1) > 0).any())
    assert rows == n_visible and len(img_list) == m["n_frames"] and m["problems"] == []


# ---------------------------------------------------------------- NOCS (dd58dbf6) detect_eval.py results
def test_nocs_detect_eval_result_files_import(dataset, tmp_path):
    ds = BopDataset(dataset)
    log_dir = tmp_path / "log"
    log_dir.mkdir()
    n = 0
    for scene_id in ds.scene_ids():
        for im_id in ds.image_ids(scene_id):
            (g,) = ds.gt(scene_id, im_id)
            size = np.asarray(g.extra["size"])
            s = float(np.linalg.norm(size))
            RT = np.eye(4)
            RT[:3, :3], RT[:3, 3] = s * g.R, g.t / 1000.0
            image_path = f"data/real_test/scene_{scene_id}/{im_id:04d}"  # dataset.image_info[id]["path"]
            result = {"image_id": n, "image_path": image_path, "gt_class_ids": np.array([1], np.int32),
                      "gt_bboxes": np.zeros((1, 4), np.int32), "gt_RTs": None, "gt_scales": np.array([size / s]),
                      "gt_handle_visibility": np.ones(1, np.int32), "pred_class_ids": np.array([1], np.int32),
                      "pred_bboxes": np.zeros((1, 4), np.int32), "pred_scores": np.array([0.9], np.float32),
                      "pred_RTs": np.array([RT]), "pred_scales": np.array([size / s])}
            # detect_eval.py: results_<last three path parts joined by '_'>.pkl, pickled dict
            with open(log_dir / f"results_{'_'.join(image_path.split('/')[-3:])}.pkl", "wb") as f:
                pickle.dump(result, f)
            n += 1
    preds, report = import_nocs([log_dir], ds)
    assert report.problems == [] and len(preds) == n
    for p in preds:
        (g,) = ds.gt(p.scene_id, p.im_id)
        assert np.allclose(p.R, g.R, atol=1e-9) and np.allclose(p.size, g.extra["size"])
