"""``poseforge validate``: a correct dataset passes; each kind of corruption is caught
with a message naming the file; the command's exit code follows."""
import argparse
import json
import shutil

import cv2
import numpy as np
import pytest
from benchmark_fixtures import make_dataset

from pipeline.bop.validate import validate_dataset
from pipeline.commands import validate as validate_cmd
from pipeline.core.errors import InputError


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("val"), names=("lpart", "crate"), n_views=1, resolution=(112, 84))[3]


@pytest.fixture
def copy(ds, tmp_path):
    dst = tmp_path / "ds"
    shutil.copytree(ds, dst)
    return dst


def _run(path, capsys, *extra):
    args = argparse.Namespace(dataset=str(path), split=None, max_images=None, iou_min=0.98, depth_tol_mm=1.0, json=None)
    for k, v in extra:
        setattr(args, k, v)
    rc = validate_cmd.run(args)
    return rc, capsys.readouterr().out


def _edit_json(path, fn):
    data = json.loads(path.read_text())
    fn(data)
    path.write_text(json.dumps(data))


def test_a_correct_dataset_passes(ds, capsys, tmp_path):
    rc, out = _run(ds, capsys, ("json", str(tmp_path / "v.json")))
    assert rc == 0, out
    assert "OK" in out and "8 images, 8 instances" in out
    rep = json.loads((tmp_path / "v.json").read_text())
    assert rep["ok"] and min(rep["stats"]["iou"]) >= 0.98 and max(rep["stats"]["depth_median_mm"]) < 1.0


def test_shifted_mask_fails_the_iou_check(copy, capsys):
    p = copy / "test" / "000001" / "mask" / "000000_000000.png"
    m = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(p), np.roll(m, 4, axis=1))
    rc, out = _run(copy, capsys)
    assert rc == 1 and "IoU" in out and "000000_000000.png" in out


def test_wrong_pose_fails_the_geometric_checks(copy):
    _edit_json(copy / "test" / "000002" / "scene_gt.json",
               lambda d: d["2"][0].__setitem__("cam_t_m2c", [v + (8.0 if i == 0 else 0.0) for i, v in enumerate(d["2"][0]["cam_t_m2c"])]))
    rep = validate_dataset(copy)
    assert not rep.ok and any("IoU" in e and "000002_000000" in e for e in rep.errors)


def test_depth_offset_fails_the_depth_check(copy):
    p = copy / "test" / "000001" / "depth_gt" / "000001.png"
    d = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(p), np.where(d > 0, d + 30, 0).astype(np.uint16))  # +3 mm at 0.1 mm per unit
    rep = validate_dataset(copy)
    assert not rep.ok and any("median |GT depth - model depth|" in e and "000001.png" in e for e in rep.errors)


def test_inconsistent_gt_info_and_sidecar_are_caught(copy):
    scene = copy / "test" / "000001"
    _edit_json(scene / "scene_gt_info.json", lambda d: d["2"][0].__setitem__("visib_fract", 0.9))
    _edit_json(scene / "scene_gt_info.json", lambda d: d["3"][0].__setitem__("px_count_visib", 3))
    _edit_json(scene / "scene_objaversepose.json", lambda d: d["1"][0].__setitem__("obj_id", "1"))
    rep = validate_dataset(copy)
    text = "\n".join(rep.errors)
    assert "visib_fract 0.9000" in text
    assert "px_count_visib 3 but mask_visib has" in text
    assert "scene_objaversepose.json [1] instance 0: obj_id must be int" in text


def test_missing_files_and_fields_are_named(copy):
    (copy / "test" / "000002" / "mask_visib" / "000001_000000.png").unlink()
    (copy / "models" / "shape_points" / "obj_000002.npy").write_bytes(b"junk")
    _edit_json(copy / "test" / "000002" / "scene_camera.json", lambda d: d["0"].pop("depth_scale"))
    _edit_json(copy / "camera.json", lambda d: d.__setitem__("fx", "600"))
    rep = validate_dataset(copy)
    text = "\n".join(rep.errors)
    assert "mask_visib/000001_000000.png: file missing" in text
    assert "obj_000002.npy: shape points must be" in text
    assert "missing field 'depth_scale'" in text
    assert "camera.json: fx must be num" in text


def test_broken_model_and_targets_mismatch(copy):
    (copy / "models" / "obj_000001.ply").write_bytes(b"ply\nbroken")
    _edit_json(copy / "test_targets_bop19.json", lambda d: d.pop())
    rep = validate_dataset(copy)
    text = "\n".join(rep.errors)
    assert "obj_000001.ply" in text and "test_targets_bop19.json" in text


def test_not_a_dataset(tmp_path):
    with pytest.raises(InputError, match="dataset folder not found"):
        validate_dataset(tmp_path / "nope")
    rep = validate_dataset(tmp_path)
    assert not rep.ok and any("camera.json" in e for e in rep.errors)


_RENDER = """
import sys
from pipeline.scene.frame_key import raw_frame_dir
from pipeline.planning.plan import RecipePlan
from blender_addon.executor import Executor
plan = RecipePlan.load(sys.argv[1])
ex = Executor(ground_truth="cycles")
for s in plan.specs:
    ex.execute(s.to_dict(), raw_frame_dir(sys.argv[2], s))
print("RENDERED", len(plan.specs))
"""


@pytest.mark.blender
def test_blender_renders_of_a_plan_validate_and_hit_the_levels(tmp_path):
    """The whole chain on real Cycles renders: plan → executor → writer → validate."""
    import os
    import subprocess
    import sys

    pytest.importorskip("bpy")
    from benchmark_fixtures import make_catalog, small_overrides

    from pipeline.bop.writer import write_benchmark_dataset
    from pipeline.planning.benchmark import plan_benchmark

    cat = make_catalog(tmp_path / "cat", ("lpart", "crate"))
    plan = plan_benchmark(cat, overrides={**small_overrides(1, (96, 72)), "render.denoiser": None},
                          record_ids=["lpart"])
    plan.save(tmp_path / "plan.json")
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    proc = subprocess.run([sys.executable, "-c", _RENDER, str(tmp_path / "plan.json"), str(tmp_path / "raw")],
                          capture_output=True, text=True, timeout=300, cwd=repo, env={**os.environ, "PYTHONPATH": repo})
    assert "RENDERED 4" in proc.stdout, proc.stderr[-3000:]
    report = write_benchmark_dataset(plan, tmp_path / "raw", tmp_path / "ds")
    assert report["images_written"] == 4
    assert report["missed_visibility"] == []  # every level within ±5 % in the Blender masks
    rep = validate_dataset(tmp_path / "ds")
    assert rep.ok, rep.summary()
    assert min(rep.stats["iou"]) >= 0.98 and max(rep.stats["depth_median_mm"]) < 1.0
