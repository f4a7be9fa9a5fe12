"""Bridges to published methods (pipeline.bridges): each one round-trips on a fixture
written in the method's own layout, and ``poseforge eval`` scores the import.

The dataset is the ray-cast benchmark of ``benchmark_fixtures.make_dataset`` (no Blender).
Method outputs are written here the way each method writes them (``np.savetxt`` of a
4x4 for FoundationPose, NOCS result dicts pickled, a GenPose++ ``DetectMatch`` pickled,
BOP19 CSV lines), from the GT poses, then imported and scored.
"""
from __future__ import annotations

import dataclasses
import glob
import json
import pickle
import shutil
import sys
import types
from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh
from benchmark_fixtures import make_dataset
from scipy.spatial.transform import Rotation

from pipeline.bop.reader import BopDataset
from pipeline.bridges.bop_method import LAYOUTS, export_bop_method, gt_detections, import_bop_csv
from pipeline.bridges.common import mask_to_rle, rle_to_mask
from pipeline.bridges.foundationpose import MANIFEST, export_foundationpose, import_foundationpose
from pipeline.bridges.genpose import import_genpose
from pipeline.bridges.gigapose import CNOS_FILES
from pipeline.bridges.nocs import image_ids_from_path, import_nocs
from pipeline.bridges.omni6dpose import export_omni6dpose, mask_value
from pipeline.bridges.safe_pickle import load_restricted
from pipeline.cli import main
from pipeline.core.errors import InputError, PoseforgeError
from pipeline.core.symmetry import axis_rotation
from pipeline.geometry.raycast import render_model_depth


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("bridges")
    _, _, _, out, _ = make_dataset(root, names=("lpart", "mug"), n_views=2)
    return out


def _gt_T(g) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = g.R, g.t / 1000.0
    return T


def _eval(dataset: Path, preds: Path, out: Path) -> dict:
    """``poseforge eval`` of one predictions file: its results.json entry, with the
    per-instance records (instances_<method>.json) under ``"instances"``."""
    rc = main(["eval", "--dataset", str(dataset), "--results", str(preds), "--out", str(out), "--no-vsd", "--no-plots"])
    assert rc == 0
    results = json.loads((out / "results.json").read_text())
    assert len(results) == 1
    (res,) = results.values()
    (inst_file,) = out.glob("instances_*.json")  # the method name, made file-safe
    res["instances"] = json.loads(inst_file.read_text())
    return res


def _run_eval_json(dataset: Path, results: Path, out: Path) -> str:
    assert main(["eval", "--dataset", str(dataset), "--results", str(results), "--out", str(out), "--no-vsd",
                 "--no-plots"]) == 0
    return (out / "results.json").read_text()


def _instances(res: dict) -> dict:
    return {(r["scene_id"], r["im_id"], r["inst"]): r for r in res["instances"]}


# ---------------------------------------------------------------- FoundationPose
def _reader_paths(folder: Path):
    """What FoundationPose's YcbineoatReader opens: rgb/*.png sorted, masks and depth by
    replacing 'rgb' in the image path, cam_K.txt by np.loadtxt."""
    color_files = sorted(glob.glob(f"{folder}/rgb/*.png"))
    K = np.loadtxt(f"{folder}/cam_K.txt").reshape(3, 3)
    return color_files, K


def test_foundationpose_export_is_what_its_reader_reads(dataset, tmp_path):
    ds = BopDataset(dataset)
    out = tmp_path / "fp"
    m = export_foundationpose(ds, out)
    n_inst = sum(len(ds.gt(s, i)) for s in ds.scene_ids() for i in ds.image_ids(s))
    assert len(m["folders"]) == n_inst and m["skipped"] == []
    for f in m["folders"]:
        folder = out / f["folder"]
        (fr,) = f["frames"]
        scene_id, im_id, inst = f["scene_id"], fr["im_id"], fr["inst"]
        color_files, K = _reader_paths(folder)
        assert [Path(c).stem for c in color_files] == [f"{im_id:06d}"]
        assert np.allclose(K, ds.camera_K(scene_id, im_id))
        rgb = cv2.imread(color_files[0], cv2.IMREAD_COLOR)
        src = cv2.imread(str(ds.scene_dir(scene_id) / "rgb" / f"{im_id:06d}.png"), cv2.IMREAD_COLOR)
        assert np.array_equal(rgb, src)
        # depth: uint16 millimetres, the reader divides by 1e3 → metres
        depth_m = cv2.imread(color_files[0].replace("rgb", "depth"), -1) / 1e3
        ref_m = ds.depth_mm(scene_id, im_id) / 1000.0
        assert np.array_equal(depth_m > 0, ref_m > 0)
        assert np.abs(depth_m - ref_m).max() <= 0.5e-3 + 1e-9
        mask = cv2.imread(color_files[0].replace("rgb", "masks"), -1).astype(bool)
        src_mask = cv2.imread(str(ds.scene_dir(scene_id) / "mask_visib" / f"{im_id:06d}_{inst:06d}.png"), -1) > 0
        assert np.array_equal(mask, src_mask) and mask.any()
        # the mesh is in metres, canonical frame: posed with GT and K it covers the visible mask
        mesh = trimesh.load(folder / "mesh" / f"obj_{f['obj_id']:06d}.ply", force="mesh", process=False)
        assert np.allclose(np.asarray(mesh.vertices) * 1000.0, ds.model_points(f["obj_id"]), atol=1e-4)
        g = ds.gt(scene_id, im_id)[inst]
        h, w = mask.shape
        sil = render_model_depth(mesh, K, g.R, g.t / 1000.0, w, h) > 0
        assert (mask & ~sil).sum() <= 0.02 * mask.sum()
    script = (out / "run_foundationpose.sh").read_text()
    assert script.count("\nrun ") == len(m["folders"]) and "--debug_dir" in script


def test_foundationpose_prefers_a_matching_textured_model(dataset, tmp_path):
    from PIL import Image

    copy = tmp_path / "ds"
    shutil.copytree(dataset, copy)
    ds = BopDataset(copy)
    for obj_id, scale in ((1, 1.0), (2, 1000.0)):  # obj 2's GLB is in mm: must not be used
        mesh = ds.model(obj_id).copy()
        mesh.apply_scale(scale / 1000.0)
        rng = np.random.default_rng(obj_id)
        mesh.visual = trimesh.visual.TextureVisuals(uv=rng.random((len(mesh.vertices), 2)),
                                                    image=Image.fromarray(rng.integers(0, 255, (8, 8, 3), np.uint8)))
        (copy / "models" / f"obj_{obj_id:06d}.glb").write_bytes(trimesh.Scene(mesh).export(file_type="glb"))
    out = tmp_path / "fp"
    m = export_foundationpose(ds, out)
    by_obj = {f["obj_id"]: f for f in m["folders"]}
    assert by_obj[1]["mesh"].endswith("obj_000001.obj") and by_obj[2]["mesh"].endswith("obj_000002.ply")
    assert len(m["notes"]) == 1 and "obj_id 2" in m["notes"][0] and "differs" in m["notes"][0]
    textured = trimesh.load(out / by_obj[1]["mesh"])  # as run_demo.py loads --mesh_file
    assert isinstance(textured, trimesh.Trimesh) and textured.visual.kind == "texture"
    assert np.allclose(textured.bounds, np.asarray(ds.model(1).bounds) / 1000.0, atol=1e-6)


def _write_ob_in_cam(ds, out: Path, manifest: dict, pose_of) -> None:
    for f in manifest["folders"]:
        d = out / f["folder"] / "fp_out" / "ob_in_cam"
        d.mkdir(parents=True, exist_ok=True)
        for fr in f["frames"]:
            g = ds.gt(f["scene_id"], fr["im_id"])[fr["inst"]]
            np.savetxt(d / f"{fr['im_id']:06d}.txt", pose_of(f, fr, g))


def test_foundationpose_round_trip_scores_perfect_and_perturbation_moves_error(dataset, tmp_path):
    ds = BopDataset(dataset)
    out = tmp_path / "fp"
    assert main(["export", "foundationpose", str(dataset), str(out)]) == 0
    manifest = json.loads((out / MANIFEST).read_text())
    _write_ob_in_cam(ds, out, manifest, lambda f, fr, g: _gt_T(g))
    preds = tmp_path / "fp.json"
    assert main(["import", "foundationpose", str(out), "--dataset", str(dataset), "--out", str(preds)]) == 0
    res = _eval(dataset, preds, tmp_path / "eval0")
    s = res["summary"]
    assert s["iou"]["all"]["iou75"] == 1.0 and s["coverage"] == 1.0
    assert s["mean_rot_err_deg"] < 1e-3 and s["mean_trans_err_cm"] < 1e-6

    # rotate the first L-part 10° about its own y axis, shift the first mug 2 cm along camera x
    lpart = next(f for f in manifest["folders"] if f["obj_id"] == 1)
    mug = next(f for f in manifest["folders"] if f["obj_id"] == 2)

    def perturbed(f, fr, g):
        T = _gt_T(g)
        if f is lpart:
            R_y = np.eye(4)
            R_y[:3, :3] = axis_rotation(np.array([0.0, 1.0, 0.0]), np.deg2rad(10.0))
            T = T @ R_y
        if f is mug:
            T[0, 3] += 0.02
        return T

    _write_ob_in_cam(ds, out, manifest, perturbed)
    assert main(["import", "foundationpose", str(out), "--dataset", str(dataset), "--out", str(preds)]) == 0
    inst = _instances(_eval(dataset, preds, tmp_path / "eval1"))
    key_l = (lpart["scene_id"], lpart["frames"][0]["im_id"], lpart["frames"][0]["inst"])
    key_m = (mug["scene_id"], mug["frames"][0]["im_id"], mug["frames"][0]["inst"])
    assert inst[key_l]["rot_err_deg"] == pytest.approx(10.0, abs=1e-6)
    assert inst[key_l]["trans_err_m"] == pytest.approx(0.0, abs=1e-9)
    assert inst[key_m]["trans_err_m"] == pytest.approx(0.02, abs=1e-9)
    assert inst[key_m]["rot_err_deg"] == pytest.approx(0.0, abs=1e-3)
    others = [r for k, r in inst.items() if k not in (key_l, key_m)]
    assert others and all(r["rot_err_deg"] < 1e-3 and r["trans_err_m"] < 1e-9 for r in others)


def test_foundationpose_mesh_frame_is_accounted_for_and_bad_files_reported(dataset, tmp_path):
    ds = BopDataset(dataset)
    out = tmp_path / "fp"
    manifest = export_foundationpose(ds, out)
    # a user-supplied mesh in another frame: x_mesh = M x_canonical (90° about z, 1 cm offset)
    M = np.eye(4)
    M[:3, :3] = axis_rotation(np.array([0.0, 0.0, 1.0]), np.pi / 2)
    M[:3, 3] = [0.01, 0.0, -0.005]
    data = json.loads((out / MANIFEST).read_text())
    data["T_canonical_to_mesh"] = M.tolist()
    (out / MANIFEST).write_text(json.dumps(data))
    # FoundationPose reports the pose of the mesh as given: x_cam = T_gt x_c = (T_gt M^-1) x_mesh
    _write_ob_in_cam(ds, out, manifest, lambda f, fr, g: _gt_T(g) @ np.linalg.inv(M))
    folders = manifest["folders"]
    bad_shape = out / folders[0]["folder"] / "fp_out" / "ob_in_cam" / f"{folders[0]['frames'][0]['im_id']:06d}.txt"
    np.savetxt(bad_shape, np.eye(3))
    bad_rot = out / folders[1]["folder"] / "fp_out" / "ob_in_cam" / f"{folders[1]['frames'][0]['im_id']:06d}.txt"
    np.savetxt(bad_rot, np.diag([2.0, 2.0, 2.0, 1.0]))
    missing = out / folders[2]["folder"] / "fp_out" / "ob_in_cam" / f"{folders[2]['frames'][0]['im_id']:06d}.txt"
    missing.unlink()
    preds, report = import_foundationpose(out, ds)
    assert report.n_expected == len(folders) and len(preds) == len(folders) - 3
    assert report.missing == [str(missing)]
    assert len(report.problems) == 2
    assert str(bad_shape) in report.problems[0] and "16 numbers" in report.problems[0]
    assert str(bad_rot) in report.problems[1] and "orthonormal" in report.problems[1]
    for p in preds:
        g = ds.gt(p.scene_id, p.im_id)[p.inst]
        assert np.allclose(p.R, g.R, atol=1e-9) and np.allclose(p.t, g.t / 1000.0, atol=1e-9)
        assert np.allclose(p.size, np.array([ds.model_info(p.obj_id)[k] for k in ("size_x", "size_y", "size_z")]) / 1000)
    # the same poses against a dataset whose scene 1 holds another object: every such frame is reported
    other = tmp_path / "other"
    shutil.copytree(dataset, other)
    gt_path = other / "test" / "000001" / "scene_gt.json"
    gt_path.write_text(gt_path.read_text().replace('"obj_id": 1', '"obj_id": 2'))
    preds2, report2 = import_foundationpose(out, BopDataset(other))
    n_scene1 = sum(len(f["frames"]) for f in folders if f["scene_id"] == 1)
    assert sum("another dataset" in p for p in report2.problems) == n_scene1 - 1  # one of them is the missing file


def test_foundationpose_per_scene_groups_frames_and_rgb_paths_are_refused(dataset, tmp_path):
    ds = BopDataset(dataset)
    m = export_foundationpose(ds, tmp_path / "fp_scene", per="scene")
    assert len(m["folders"]) == len(ds.scene_ids())
    for f in m["folders"]:
        assert [fr["im_id"] for fr in f["frames"]] == ds.image_ids(f["scene_id"])
        color_files, _ = _reader_paths(tmp_path / "fp_scene" / f["folder"])
        assert len(color_files) == len(f["frames"])
    with pytest.raises(InputError, match="rgb"):
        export_foundationpose(ds, tmp_path / "rgbd_exports" / "fp")


def test_foundationpose_bop_runner_yaml(dataset, tmp_path):
    import yaml

    ds = BopDataset(dataset)
    res = {}
    for s in ds.scene_ids():
        for i in ds.image_ids(s):
            for g in ds.gt(s, i):
                res.setdefault(s, {}).setdefault(f"{i:06d}", {})[g.obj_id] = _gt_T(g).tolist()
    res[1]["000000"][1] = (2 * np.eye(4)).tolist()  # not a rotation: reported
    path = tmp_path / "linemod_res.yml"
    path.write_text(yaml.safe_dump(res))
    out = tmp_path / "fp.json"
    assert main(["import", "foundationpose-yml", str(path), "--dataset", str(dataset), "--out", str(out)]) == 1
    res_eval = _eval(dataset, out, tmp_path / "eval")
    inst = _instances(res_eval)
    assert not inst[(1, 0, 0)]["has_prediction"]
    assert all(r["rot_err_deg"] < 1e-3 and r["trans_err_m"] < 1e-9 for k, r in inst.items() if k != (1, 0, 0))


# ---------------------------------------------------------------- NOCS-style pickles
NOCS_CLASSES = ("BG", "bracket", "mug")  # class id = index, as NOCS's synset_names


def _nocs_record(ds, scene_id, im_id, perturb=None) -> dict:
    """A NOCS demo.py result dict for one image: sRT with s = the box diagonal (NOCS
    normalizes each object into a unit-diagonal box), scales = extents / s."""
    RTs, scales, ids = [], [], []
    for g in ds.gt(scene_id, im_id):
        size = np.asarray(g.extra["size"])
        s = float(np.linalg.norm(size))
        RT = np.eye(4)
        RT[:3, :3] = s * g.R
        RT[:3, 3] = g.t / 1000.0
        RTs.append(RT)
        scales.append(size / s)
        ids.append(NOCS_CLASSES.index(g.extra["category"]))
    rec = {"image_path": f"data/poseforge_test/scene_{scene_id}/{im_id:04d}",
           "gt_class_ids": np.array(ids), "gt_RTs": np.array(RTs), "gt_scales": np.array(scales),
           "pred_class_ids": np.array(ids, dtype=np.int32), "pred_scores": np.full(len(ids), 0.9, dtype=np.float32),
           "pred_RTs": np.array(RTs, dtype=np.float32 if perturb == "float32" else np.float64),
           "pred_scales": np.array(scales)}
    return rec


def test_nocs_srt_is_split_into_rotation_translation_and_metric_size(dataset, tmp_path):
    ds = BopDataset(dataset)
    folder = tmp_path / "nocs_results"
    folder.mkdir()
    for k, (scene_id, im_id) in enumerate((s, i) for s in ds.scene_ids() for i in ds.image_ids(s)):
        with open(folder / f"results_{k:04d}.pkl", "wb") as f:
            pickle.dump(_nocs_record(ds, scene_id, im_id), f, protocol=2 if k % 2 else 4)  # py2-era and current
    preds, report = import_nocs([folder], ds)
    assert report.problems == [] and len(preds) == report.n_expected > 0
    for p in preds:
        (g,) = ds.gt(p.scene_id, p.im_id)
        assert p.obj_id == g.obj_id and p.score == pytest.approx(0.9)
        assert np.allclose(p.R, g.R, atol=1e-9) and np.allclose(p.t, g.t / 1000.0, atol=1e-12)
        assert np.allclose(p.size, g.extra["size"], atol=1e-12)
    out = tmp_path / "nocs.json"
    assert main(["import", "nocs", str(folder), "--dataset", str(dataset), "--out", str(out),
                 "--class-names", ",".join(NOCS_CLASSES)]) == 0
    s = _eval(dataset, out, tmp_path / "eval")["summary"]
    assert s["iou"]["all"]["iou75"] == 1.0 and s["mean_rot_err_deg"] < 1e-3
    # the scale folded into sRT is the size: 10 % more scale, same scales → a box 1.1x larger, IoU 1/1.1^3
    rec = _nocs_record(ds, 1, 0)
    rec["pred_RTs"][0, :3, :3] *= 1.1
    (folder / "results_0000.pkl").write_bytes(pickle.dumps(rec))
    assert main(["import", "nocs", str(folder), "--dataset", str(dataset), "--out", str(out)]) == 0
    inst = _instances(_eval(dataset, out, tmp_path / "eval2"))
    assert inst[(1, 0, 0)]["iou"] == pytest.approx(1 / 1.1 ** 3, abs=1e-6)
    assert inst[(1, 0, 0)]["rot_err_deg"] < 1e-3 and inst[(1, 0, 0)]["trans_err_m"] < 1e-12


def test_nocs_frame_fix_maps_other_object_axes(dataset, tmp_path):
    ds = BopDataset(dataset)
    F = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])  # x_method = F x_canonical (90° about y)
    rec = _nocs_record(ds, 1, 0)
    (g,) = ds.gt(1, 0)
    s_ = np.cbrt(np.linalg.det(rec["pred_RTs"][0, :3, :3]))
    rec["pred_RTs"][0, :3, :3] = s_ * g.R @ F.T  # the method's rotation of its own axes
    rec["pred_scales"][0] = np.abs(F) @ rec["pred_scales"][0]  # its extents along its axes
    path = tmp_path / "r.pkl"
    path.write_bytes(pickle.dumps(rec))
    (p,), report = import_nocs([path], ds, frame_fix=F)
    assert report.problems == [] and np.allclose(p.R, g.R) and np.allclose(p.size, g.extra["size"])
    (p_raw,), _ = import_nocs([path], ds)
    assert not np.allclose(p_raw.R, g.R)
    with pytest.raises(InputError, match="signed axis permutation"):
        import_nocs([path], ds, frame_fix=np.diag([1.0, 1.0, -1.0]))


def test_nocs_image_path_and_invalid_predictions(dataset, tmp_path):
    assert image_ids_from_path("data/real_test/scene_1/0005") == (1, 5)
    assert image_ids_from_path("/x/000002/000007_color.png") == (2, 7)
    assert image_ids_from_path("no_ids_here") is None
    ds = BopDataset(dataset)
    rec = _nocs_record(ds, 1, 0)
    rec["pred_RTs"] = np.concatenate([rec["pred_RTs"], np.zeros((1, 4, 4))])  # scale 0: no rotation
    rec["pred_scales"] = np.concatenate([rec["pred_scales"], np.ones((1, 3))])
    rec["pred_class_ids"] = np.array([1, 1])
    rec["pred_scores"] = np.array([0.9, 0.5])
    path = tmp_path / "r.pkl"
    path.write_bytes(pickle.dumps([rec]))
    preds, report = import_nocs([path], ds)
    assert len(preds) == 1 and len(report.problems) == 1
    assert str(path) in report.problems[0] and "prediction 1" in report.problems[0]


class _RunsShell:
    def __init__(self, command):
        self.command = command

    def __reduce__(self):
        import os

        return (os.system, (self.command,))


class _CallsEval:
    def __reduce__(self):
        return (eval, ("1 + 1",))


def test_restricted_unpickler_refuses_code_and_never_runs_it(dataset, tmp_path):
    marker = tmp_path / "pwned"
    evil = tmp_path / "results_evil.pkl"
    for protocol in (0, 2, pickle.HIGHEST_PROTOCOL):
        evil.write_bytes(pickle.dumps({"pred_RTs": _RunsShell(f"touch {marker}")}, protocol=protocol))
        with pytest.raises(InputError) as err:
            load_restricted(evil)
        assert str(evil) in str(err.value) and "system" in str(err.value) and "refused" in str(err.value)
        assert not marker.exists()
    sneaky = tmp_path / "sneaky.pkl"
    sneaky.write_bytes(pickle.dumps([_CallsEval()]))
    with pytest.raises(InputError, match="builtins.eval"):
        load_restricted(sneaky)
    # through the importer: the bad file is reported, a good one beside it still imported
    ds = BopDataset(dataset)
    good = tmp_path / "results_good.pkl"
    good.write_bytes(pickle.dumps(_nocs_record(ds, 1, 0)))
    preds, report = import_nocs([evil, good], ds)
    assert len(preds) == 1 and len(report.problems) == 1 and str(evil) in report.problems[0]
    assert not marker.exists()
    # numpy arrays, including 0-d scalars and object arrays of builtins, are data
    ok = tmp_path / "ok.pkl"
    data = {"a": np.arange(6.0).reshape(2, 3), "s": np.float32(2.5), "o": np.array([{"k": 1}], dtype=object),
            "set": {1, 2}, "b": b"\xff\x00", "c": 1 + 2j}
    for protocol in range(pickle.HIGHEST_PROTOCOL + 1):  # Python 2-era protocols name __builtin__, _codecs
        ok.write_bytes(pickle.dumps(data, protocol=protocol))
        back = load_restricted(ok)
        assert np.array_equal(back["a"], data["a"]) and back["s"] == 2.5 and back["o"][0] == {"k": 1}
        assert back["set"] == {1, 2} and back["b"] == b"\xff\x00" and back["c"] == 1 + 2j


# ---------------------------------------------------------------- GenPose++ / Omni6DPose
@pytest.fixture
def fake_cutoop(monkeypatch):
    """Minimal stand-ins for the Omni6DPose toolkit's dataclasses, importable under their
    real module paths only while the pickle is written."""
    mods = {}
    for name in ("cutoop", "cutoop.eval_utils", "cutoop.rotation", "cutoop.data_types"):
        mods[name] = types.ModuleType(name)
        monkeypatch.setitem(sys.modules, name, mods[name])

    @dataclasses.dataclass
    class SymLabel:
        any: bool
        x: str
        y: str
        z: str

    @dataclasses.dataclass
    class CameraIntrinsicsBase:
        fx: float
        fy: float
        cx: float
        cy: float
        width: float
        height: float

    @dataclasses.dataclass
    class DetectMatch:
        gt_affine: np.ndarray
        gt_size: np.ndarray
        gt_sym_labels: np.ndarray
        gt_class_labels: np.ndarray
        pred_affine: np.ndarray
        pred_size: np.ndarray
        image_path: list | None = None
        camera_intrinsics: list | None = None
        detect_scores: np.ndarray | None = None
        gt_n_objects: object = None

        def __setstate__(self, state):  # would run on a plain pickle.load: the stand-in must not
            raise RuntimeError("cutoop code ran")

    for cls, mod in ((SymLabel, "cutoop.rotation"), (CameraIntrinsicsBase, "cutoop.data_types"),
                     (DetectMatch, "cutoop.eval_utils")):
        cls.__module__, cls.__qualname__ = mod, cls.__name__
        setattr(mods[mod], cls.__name__, cls)
    return DetectMatch, SymLabel, CameraIntrinsicsBase


def _load_exr_like_cutoop(path: str, channel: int | None = None) -> np.ndarray:
    """The toolkit's Dataset.load_depth / load_mask reads (cv2, ANYCOLOR | ANYDEPTH)."""
    img = cv2.imread(path, cv2.IMREAD_ANYCOLOR | cv2.IMREAD_ANYDEPTH)
    if img.ndim == 3:
        img = img[:, :, 0 if channel is None else channel]
    return img


def test_omni6dpose_export_is_what_the_toolkit_reads(dataset, tmp_path):
    assert all(int(np.array(mask_value(k) * np.float32(255), dtype=np.uint8)) == k for k in range(1, 256))
    ds = BopDataset(dataset)
    out = tmp_path / "omni"
    assert main(["export", "omni6dpose", str(dataset), str(out)]) == 0
    prefixes = sorted(p[:-9] for p in glob.glob(str(out / "**/*_color.png"), recursive=True))  # Dataset.glob_prefix
    assert len(prefixes) == sum(len(ds.image_ids(s)) for s in ds.scene_ids())
    obj_meta = json.loads((out / "obj_meta.json").read_text())
    assert "--real_drop 1" in (out / "HOWTO_genpose.txt").read_text()
    for prefix in prefixes:
        scene_id, im_id = int(Path(prefix).parent.name), int(Path(prefix).name.rstrip("_"))
        meta = json.loads(Path(prefix + "meta.json").read_text())
        intr = meta["camera"]["intrinsics"]
        K = ds.camera_K(scene_id, im_id)
        assert [intr["fx"], intr["fy"], intr["cx"], intr["cy"]] == [K[0, 0], K[1, 1], K[0, 2], K[1, 2]]
        depth = _load_exr_like_cutoop(prefix + "depth.exr")
        assert np.allclose(depth, ds.depth_mm(scene_id, im_id) / 1000.0, atol=1e-6)
        mask = np.array(_load_exr_like_cutoop(prefix + "mask.exr", channel=2) * 255, dtype=np.uint8)
        for key, obj in meta["objects"].items():
            mask_id = int(key.split("_")[0])
            g = ds.gt(scene_id, im_id)[mask_id - 1]
            src = cv2.imread(str(ds.scene_dir(scene_id) / "mask_visib" / f"{im_id:06d}_{g.index:06d}.png"), -1) > 0
            assert np.array_equal(mask == mask_id, src) and obj["is_valid"] == bool(src.any())
            w, x, y, z = obj["quaternion_wxyz"]
            assert np.allclose(Rotation.from_quat([x, y, z, w]).as_matrix(), g.R, atol=1e-9)
            assert np.allclose(obj["translation"], g.t / 1000.0)
            assert obj["meta"]["bbox_side_len"] == g.extra["size"]
            info = obj_meta["instance_dict"][obj["meta"]["oid"]]
            assert info["class_name"] == g.extra["category"] and info["dimensions"] == g.extra["size"]
            assert info["tag"]["symmetry"] == {"any": False, "x": "none", "y": "none", "z": "none"}
            labels = {c["name"]: c["label"] for c in obj_meta["class_list"]}
            assert obj["meta"]["class_label"] == labels[g.extra["category"]] >= 1


def test_genpose_detect_match_round_trip(dataset, tmp_path, fake_cutoop):
    DetectMatch, SymLabel, Intr = fake_cutoop
    ds = BopDataset(dataset)
    omni = tmp_path / "omni"
    export_omni6dpose(ds, omni)
    # GenPose2's evaluation: one row per valid object of each frame, image_path = prefix + 'color.png'
    rows, image_paths = [], []
    for prefix in sorted(p[:-9] for p in glob.glob(str(omni / "**/*_color.png"), recursive=True)):
        meta = json.loads(Path(prefix + "meta.json").read_text())
        scene_id, im_id = int(Path(prefix).parent.name), int(Path(prefix).name.rstrip("_"))
        for key, obj in meta["objects"].items():
            if obj["is_valid"]:
                rows.append((scene_id, im_id, ds.gt(scene_id, im_id)[int(key.split("_")[0]) - 1]))
                image_paths.append(prefix + "color.png")
    gt_affine = np.array([_gt_T(g) for _, _, g in rows])
    pred_affine = gt_affine.copy()
    pred_affine[0, 0, 3] += 0.03  # one estimate 3 cm off
    pred_size = np.array([g.extra["size"] for _, _, g in rows])
    gt_affine[1, 2, 3] += 0.05  # a row whose GT is not this dataset's: reported, not guessed
    dm = DetectMatch(
        gt_affine=gt_affine, gt_size=pred_size.copy(),
        gt_sym_labels=np.array([SymLabel(False, "none", "none", "none")] * len(rows), dtype=object),
        gt_class_labels=np.zeros(len(rows), dtype=int), pred_affine=pred_affine, pred_size=pred_size,
        image_path=image_paths,
        camera_intrinsics=[Intr(1.0, 1.0, 0.0, 0.0, 128, 96)] * len(rows),
        detect_scores=np.linspace(1.0, 0.5, len(rows)))
    path = tmp_path / "detect_match.pkl"
    path.write_bytes(pickle.dumps(dm))
    preds, report = import_genpose(path, ds)
    assert len(preds) == len(rows) - 1 and len(report.problems) == 1
    assert "row 1" in report.problems[0] and "was this file made on this dataset" in report.problems[0]
    by_key = {(p.scene_id, p.im_id, p.inst): p for p in preds}
    for k, (s, i, g) in enumerate(rows):
        if k == 1:
            continue
        p = by_key[(s, i, g.index)]
        assert p.obj_id == g.obj_id and np.allclose(p.R, g.R) and np.allclose(p.size, g.extra["size"])
        assert np.linalg.norm(p.t - g.t / 1000.0) == pytest.approx(0.03 if k == 0 else 0.0, abs=1e-9)
    out = tmp_path / "genpose.json"
    assert main(["import", "genpose", str(path), "--dataset", str(dataset), "--out", str(out)]) == 1  # one reported row
    inst = _instances(_eval(dataset, out, tmp_path / "eval"))
    s0, i0, g0 = rows[0]
    assert inst[(s0, i0, g0.index)]["trans_err_m"] == pytest.approx(0.03, abs=1e-9)
    s1, i1, g1 = rows[1]
    assert not inst[(s1, i1, g1.index)]["has_prediction"]


def test_genpose_refuses_other_pickled_classes(tmp_path, monkeypatch):
    mod = types.ModuleType("cutoop.evil")
    monkeypatch.setitem(sys.modules, "cutoop", types.ModuleType("cutoop"))
    monkeypatch.setitem(sys.modules, "cutoop.evil", mod)

    @dataclasses.dataclass
    class DetectMatch:
        x: int

    DetectMatch.__module__, DetectMatch.__qualname__ = "cutoop.evil", "DetectMatch"
    mod.DetectMatch = DetectMatch
    path = tmp_path / "dm.pkl"
    path.write_bytes(pickle.dumps(DetectMatch(1)))
    with pytest.raises(InputError, match="cutoop.evil.DetectMatch"):
        import_genpose(path, None)


# ---------------------------------------------------------------- BOP methods (SAM-6D, GigaPose, MegaPose)
def _decode_rle_like_sam6d(rle: dict) -> np.ndarray:
    """Independent decoder, the loop SAM-6D's data_utils.rle_to_binary_mask runs."""
    h, w = rle["size"]
    flat = np.zeros(h * w, dtype=bool)
    start = 0
    counts = rle["counts"]
    for i in range(len(counts) - 1):
        start += counts[i]
        flat[start:start + counts[i + 1]] = (i + 1) % 2
    return flat.reshape((h, w), order="F")


def test_rle_round_trip_and_malformed():
    rng = np.random.default_rng(3)
    for mask in (np.zeros((4, 5), bool), np.ones((4, 5), bool), rng.random((9, 7)) > 0.6):
        rle = mask_to_rle(mask)
        assert np.array_equal(rle_to_mask(rle), mask) and np.array_equal(_decode_rle_like_sam6d(rle), mask)
        flat = mask.ravel(order="F")
        first_run = int(np.argmax(flat != flat[0])) if (flat != flat[0]).any() else flat.size
        assert rle["counts"][0] == (0 if flat[0] else first_run) and sum(rle["counts"]) == mask.size
    with pytest.raises(InputError, match="add up"):
        rle_to_mask({"counts": [3, 4], "size": [2, 2]})


@pytest.mark.parametrize("method", sorted(LAYOUTS))
def test_bop_method_export_is_a_bop_dataset_the_method_reads(dataset, tmp_path, method):
    ds = BopDataset(dataset)
    out = tmp_path / f"{method}_root"
    assert main(["export", "bop-method", "--method", method, str(dataset), str(out)]) == 0
    lay = LAYOUTS[method]
    root = out / "tudl"
    split = root / lay.split
    assert sorted(p.name for p in split.iterdir()) == [f"{s:06d}" for s in ds.scene_ids()]  # scenes only
    back = BopDataset(root, split=lay.split)
    for s in ds.scene_ids():
        assert back.image_ids(s) == ds.image_ids(s)
        for i in ds.image_ids(s):
            assert np.allclose(back.camera_K(s, i), ds.camera_K(s, i))
            assert np.array_equal(back.depth_mm(s, i), ds.depth_mm(s, i))
            assert [(g.obj_id, g.R.tolist(), g.t.tolist()) for g in back.gt(s, i)] == \
                   [(g.obj_id, g.R.tolist(), g.t.tolist()) for g in ds.gt(s, i)]
        assert (split / f"{s:06d}" / "rgb" / "000000.png").is_file()
        assert (split / f"{s:06d}" / "mask_visib" / "000000_000000.png").is_file()
    for d in lay.model_dirs:
        info = json.loads((root / d / "models_info.json").read_text())
        assert sorted(info) == [str(k) for k in sorted(ds.models_info)]
        for k in info:
            assert (root / d / f"obj_{int(k):06d}.ply").read_bytes() == ds.model_path(int(k)).read_bytes()
    assert json.loads((root / "test_targets_bop19.json").read_text()) == ds.targets()
    assert json.loads((root / "camera.json").read_text())["depth_scale"] == ds.camera["depth_scale"]
    assert (out / f"HOWTO_{method}.txt").read_text().count("tudl") > 2
    manifest = json.loads((root / "poseforge_export.json").read_text())
    assert manifest["checked_against"] == lay.checked_against and manifest["skipped"] == []
    if method == "megapose":  # it has no input for external detections: none are written
        assert manifest["detections"] == [] and not (out / "detections").exists()
        return
    dets = json.loads((out / manifest["detections"][0]).read_text())
    if method == "gigapose":  # the layout before and after GigaPose's 66b58a6
        assert manifest["detections"] == [f"default_detections/core19_model_based_unseen/cnos-fastsam/{CNOS_FILES['tudl']}",
                                          f"cnos-fastsam/{CNOS_FILES['tudl']}"]
        assert json.loads((out / manifest["detections"][1]).read_text()) == dets
    info = {int(k): v for k, v in json.loads((ds.scene_dir(1) / "scene_gt_info.json").read_text()).items()}
    assert dets and {"scene_id", "image_id", "category_id", "bbox", "score", "time", "segmentation"} <= set(dets[0])
    for d in dets:
        g = ds.gt(d["scene_id"], d["image_id"])
        src = cv2.imread(str(ds.scene_dir(d["scene_id"]) / "mask_visib" / f"{d['image_id']:06d}_000000.png"), -1) > 0
        assert d["category_id"] == g[0].obj_id
        assert np.array_equal(_decode_rle_like_sam6d(d["segmentation"]), src)
        if d["scene_id"] == 1:
            assert d["bbox"] == info[d["image_id"]][0]["bbox_visib"]


def test_bop_method_names_and_depth_choice(dataset, tmp_path):
    with pytest.raises(PoseforgeError, match="models_cad"):
        export_bop_method(BopDataset(dataset), tmp_path / "a", "sam6d", name="tless")
    with pytest.raises(PoseforgeError, match="without special cases"):
        export_bop_method(BopDataset(dataset), tmp_path / "a", "gigapose", name="mydata")
    ds_gt = BopDataset(dataset, depth_dir="depth_gt")
    export_bop_method(ds_gt, tmp_path / "b", "megapose", name="ycbv", copy=True)
    back = BopDataset(tmp_path / "b" / "ycbv")
    assert not (tmp_path / "b" / "ycbv" / "test" / "000001" / "depth").is_symlink()
    assert np.array_equal(back.depth_mm(1, 0), ds_gt.depth_mm(1, 0))
    found = gt_detections(ds_gt)
    assert found.problems == [] and found.skipped == []
    assert len(found.detections) == sum(len(ds_gt.gt(s, i)) for s in ds_gt.scene_ids() for i in ds_gt.image_ids(s))


def test_bop_csv_import_adds_model_size_and_scores_perfect(dataset, tmp_path):
    ds = BopDataset(dataset)
    lines = []  # SAM-6D writes no header line
    for s in ds.scene_ids():
        for i in ds.image_ids(s):
            for g in ds.gt(s, i):
                lines.append(f"{s},{i},{g.obj_id},0.8,{' '.join(map(str, g.R.ravel()))},{' '.join(map(str, g.t))},0.25")
    lines.append(f"1,0,99,0.1,{' '.join(map(str, np.eye(3).ravel()))},0 0 500,0.25")  # unknown object
    csv = tmp_path / "result_tudl.csv"
    csv.write_text("\n".join(lines) + "\n")
    preds, report = import_bop_csv(csv, ds)
    assert len(preds) == len(lines) - 1 and len(report.problems) == 1 and "99" in report.problems[0]
    for p in preds:
        (g,) = ds.gt(p.scene_id, p.im_id)
        assert np.allclose(p.size, g.extra["size"]) and p.time == 0.25
    out = tmp_path / "sam6d.json"
    assert main(["import", "bop-csv", str(csv), "--dataset", str(dataset), "--out", str(out), "--method", "SAM-6D"]) == 1
    s = _eval(dataset, out, tmp_path / "eval")["summary"]
    assert s["iou"]["all"]["iou75"] == 1.0 and s["mean_rot_err_deg"] < 1e-3
    # the CSV scored as BOP19 on the exported SAM-6D layout itself (a BOP dataset without the sidecar)
    export_bop_method(ds, tmp_path / "sam6d_root", "sam6d")
    csv.write_text("\n".join(lines[:-1]) + "\n")
    res = json.loads(_run_eval_json(tmp_path / "sam6d_root" / "tudl", csv, tmp_path / "eval_bop"))
    (bop,) = res.values()
    assert bop["protocol"] == "bop19" and bop["summary"]["AR_MSSD"] == 1.0 and bop["summary"]["AR_MSPD"] == 1.0


def test_exports_leave_out_broken_items_and_name_them(dataset, tmp_path):
    broken = tmp_path / "ds"
    shutil.copytree(dataset, broken)
    lost_mask = broken / "test" / "000001" / "mask_visib" / "000001_000000.png"
    lost_mask.unlink()
    n_images = sum(len(BopDataset(broken).image_ids(s)) for s in BopDataset(broken).scene_ids())

    assert main(["export", "foundationpose", str(broken), str(tmp_path / "fp")]) == 1
    m = json.loads((tmp_path / "fp" / MANIFEST).read_text())
    assert len(m["folders"]) == n_images - 1 and len(m["problems"]) == 1 and str(lost_mask) in m["problems"][0]

    assert main(["export", "omni6dpose", str(broken), str(tmp_path / "omni")]) == 1
    om = json.loads((tmp_path / "omni" / "poseforge_omni6dpose.json").read_text())
    assert om["n_frames"] == n_images - 1 and str(lost_mask) in om["problems"][0]
    assert not list((tmp_path / "omni" / "000001").glob("000001_*"))

    (broken / "test" / "000002" / "scene_camera.json").unlink()
    assert main(["export", "bop-method", "--method", "sam6d", str(broken), str(tmp_path / "sam6d")]) == 1
    bm = json.loads((tmp_path / "sam6d" / "tudl" / "poseforge_export.json").read_text())
    assert bm["scenes"] == [1] and not (tmp_path / "sam6d" / "tudl" / "test" / "000002").exists()
    assert any("scene 2" in p and "scene_camera.json" in p for p in bm["problems"])
    assert any(str(lost_mask) in p for p in bm["problems"])
    targets = json.loads((tmp_path / "sam6d" / "tudl" / "test_targets_bop19.json").read_text())
    assert targets and {t["scene_id"] for t in targets} == {1}
