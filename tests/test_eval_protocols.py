"""Evaluation end to end on a tiny BOP dataset built here (ray-cast depth, no Blender):
reader, targets, results CSV, BOP19 matching and AR, ObjaversePose and
relative-rotation protocols, and the ``poseforge eval`` command."""
import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh
from PIL import Image

from pipeline.bop.reader import BopDataset
from pipeline.bop.results import BopEstimate, read_results_csv, write_results_csv
from pipeline.bop.targets import make_targets, write_targets
from pipeline.cli import main
from pipeline.core.errors import InputError
from pipeline.core.io_utils import write_json
from pipeline.core.symmetry import axis_rotation, parse_symmetry
from pipeline.evaluation import (
    Prediction,
    RelativePair,
    evaluate_bop19,
    evaluate_objaversepose,
    evaluate_relative_rotation,
    write_pairs,
    write_predictions,
)
from pipeline.evaluation.matching import assign_nearest, match_bop19
from pipeline.geometry.raycast import RaycastScene
from pipeline.metrics import iou_3d

W, H = 160, 120
K = np.array([[300.0, 0, 80], [0, 300, 60], [0, 0, 1]])
DEPTH_SCALE = 0.1  # mm per PNG unit

# obj_id: (mesh in mm, symmetry label, category, extents m)
def _objects():
    box = trimesh.creation.box(extents=(100.0, 60.0, 40.0))
    can = trimesh.creation.cylinder(radius=30.0, height=120.0, sections=48)
    can.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))  # axis along +y
    return {1: (box, "none", "crate", np.array([0.10, 0.06, 0.04])), 2: (can, "y-cylinder", "can", np.array([0.06, 0.12, 0.06]))}


# Per image: list of (obj_id, R, t mm, occlusion level of the sidecar)
def _layout():
    Ry = lambda a: axis_rotation("y", np.radians(a))
    Rx = lambda a: axis_rotation("x", np.radians(a))
    return {
        0: [(1, Ry(20), [-60.0, 0.0, 600.0], 0.0), (2, Rx(15), [70.0, 0.0, 650.0], 0.25),
            (1, Ry(20), [-60.0, 0.0, 900.0], 0.75)],  # the third hides behind the first
        1: [(1, Rx(30) @ Ry(-40), [0.0, 20.0, 700.0], 0.5), (2, Ry(60) @ Rx(-20), [-50.0, -10.0, 600.0], 0.0)],
        2: [(2, Rx(90), [0.0, 0.0, 550.0], 0.0)],
    }


def build_dataset(root: Path) -> Path:
    objs = _objects()
    (root / "models" / "shape_points").mkdir(parents=True)
    info = {}
    for oid, (mesh, sym, cat, ext) in objs.items():
        mesh.export(root / "models" / f"obj_{oid:06d}.ply")
        lo, hi = mesh.bounds
        info[str(oid)] = {"diameter": float(np.linalg.norm(hi - lo)), "min_x": lo[0], "min_y": lo[1], "min_z": lo[2],
                          "size_x": hi[0] - lo[0], "size_y": hi[1] - lo[1], "size_z": hi[2] - lo[2], **parse_symmetry(sym).to_bop()}
        pts, _ = trimesh.sample.sample_surface_even(mesh, 2048, seed=oid)
        np.save(root / "models" / "shape_points" / f"obj_{oid:06d}.npy", (pts / 1000.0).astype(np.float32))
    write_json(root / "models" / "models_info.json", info)
    write_json(root / "camera.json", {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2], "width": W, "height": H,
                                      "depth_scale": DEPTH_SCALE})
    scene = root / "test" / "000001"
    (scene / "depth").mkdir(parents=True)
    gt, cam, ginfo, side = {}, {}, {}, {}
    for im_id, insts in _layout().items():
        meshes = [objs[o][0] for o, *_ in insts]
        Ts = []
        for o, R, t, _ in insts:
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, t
            Ts.append(T)
        full = RaycastScene(meshes, Ts).render(K, np.eye(4), W, H)
        depth_png = np.round(full.depth / DEPTH_SCALE).astype(np.uint16)
        cv2.imwrite(str(scene / "depth" / f"{im_id:06d}.png"), depth_png)
        gt[str(im_id)] = [{"obj_id": o, "cam_R_m2c": np.asarray(R).reshape(-1).tolist(), "cam_t_m2c": list(t)} for o, R, t, _ in insts]
        cam[str(im_id)] = {"cam_K": K.reshape(-1).tolist(), "depth_scale": DEPTH_SCALE}
        infos, extra = [], []
        for k, (o, R, t, occ) in enumerate(insts):
            alone = RaycastScene([meshes[k]], [Ts[k]]).render(K, np.eye(4), W, H).depth > 0
            visib = np.count_nonzero(alone & (full.instance == k + 1)) / max(np.count_nonzero(alone), 1)
            infos.append({"visib_fract": visib, "px_count_all": int(alone.sum())})
            extra.append({"obj_id": o, "catalog_id": f"cat{o}", "category": objs[o][2], "symmetry": objs[o][1],
                          "size": objs[o][3].tolist(), "occlusion_level": occ, "visib_fract_measured": visib,
                          "shape_points_file": f"models/shape_points/obj_{o:06d}.npy"})
        ginfo[str(im_id)] = infos
        side[str(im_id)] = extra
    write_json(scene / "scene_gt.json", gt)
    write_json(scene / "scene_camera.json", cam)
    write_json(scene / "scene_gt_info.json", ginfo)
    write_json(scene / "scene_objaversepose.json", side)
    write_targets(BopDataset(root))
    return root


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return build_dataset(tmp_path_factory.mktemp("ds"))


def _gt_predictions(ds, perturb=None, scale=1.0, drop=()):
    preds = []
    for im_id in ds.image_ids(1):
        for g in ds.gt(1, im_id):
            if (im_id, g.index) in drop:
                continue
            R = g.R if perturb is None else g.R @ perturb
            preds.append(Prediction(1, im_id, g.obj_id, R, g.t / 1000.0, np.asarray(g.extra["size"]) * scale, 1.0, 0.01,
                                    inst=g.index, shape_points=ds.shape_points(g.extra["shape_points_file"])[:256]))
    return preds


def test_reader_and_targets(dataset):
    ds = BopDataset(dataset)
    assert ds.split == "test" and ds.scene_ids() == [1] and ds.image_ids(1) == [0, 1, 2]
    g = ds.gt(1, 0)
    assert [x.obj_id for x in g] == [1, 2, 1]
    assert g[2].visib_fract < 0.1 < g[0].visib_fract  # the hidden instance
    np.testing.assert_allclose(ds.depth_mm(1, 2)[60, 80], 550.0 - 60.0, atol=0.1)  # the can faces us: its cap, 60 mm out
    assert ds.image_size(1, 0) == (W, H)
    assert make_targets(ds) == [
        {"scene_id": 1, "im_id": 0, "obj_id": 1, "inst_count": 1}, {"scene_id": 1, "im_id": 0, "obj_id": 2, "inst_count": 1},
        {"scene_id": 1, "im_id": 1, "obj_id": 1, "inst_count": 1}, {"scene_id": 1, "im_id": 1, "obj_id": 2, "inst_count": 1},
        {"scene_id": 1, "im_id": 2, "obj_id": 2, "inst_count": 1}]
    assert json.loads((dataset / "test_targets_bop19.json").read_text()) == make_targets(ds)


def test_reader_prefers_models_eval_and_names_bad_files(tmp_path, dataset):
    import shutil

    root = tmp_path / "copy"
    shutil.copytree(dataset, root)
    info = json.loads((root / "models" / "models_info.json").read_text())
    info["1"]["diameter"] = 123.0
    (root / "models_eval").mkdir()
    write_json(root / "models_eval" / "models_info.json", info)
    assert BopDataset(root).model_info(1)["diameter"] == 123.0
    (root / "test" / "000001" / "scene_gt.json").write_text("{not json")
    with pytest.raises(InputError, match="scene_gt.json.*invalid JSON"):
        BopDataset(root).gt(1, 0)


def test_results_csv_round_trip_and_line_numbers(tmp_path):
    ests = [BopEstimate(1, 0, 2, 0.5, axis_rotation("y", 0.3), np.array([1.5, -2.0, 600.0]), 0.25),
            BopEstimate(3, 7, 1, 1.0, np.eye(3), np.array([0.0, 0.0, 1e3]), -1.0)]
    p = tmp_path / "m.csv"
    write_results_csv(p, ests)
    back = read_results_csv(p)
    assert p.read_text().splitlines()[0] == "scene_id,im_id,obj_id,score,R,t,time"
    for a, b in zip(ests, back):
        assert (a.scene_id, a.im_id, a.obj_id, a.score, a.time) == (b.scene_id, b.im_id, b.obj_id, b.score, b.time)
        np.testing.assert_array_equal(a.R, b.R)
        np.testing.assert_array_equal(a.t, b.t)
    lines = p.read_text().splitlines()
    lines[2] = lines[2].replace(",1.0,", ",1.0 2.0,", 1)  # R gets 10 numbers? no: score field broken
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"m\.csv: line 3"):
        read_results_csv(p)
    p.write_text("scene_id,im_id,obj_id,score,R,t,time\n1,0,2,0.5,1 0 0 0 1 0 0 0,0 0 1,0.1\n")
    with pytest.raises(InputError, match="line 2: R needs 9 numbers, found 8"):
        read_results_csv(p)


def test_bop19_greedy_matching_rules():
    E = np.array([[0.1, 0.05], [0.02, 0.3]])
    assert match_bop19(E, [0.9, 0.8], 0.2).tolist() == [1, 0]
    assert match_bop19(E, [0.9, 0.8], 0.04).tolist() == [-1, 0]
    assert match_bop19(E, [0.9, 0.8], 0.05).tolist() == [-1, 0]  # strictly below the threshold
    # the higher score takes its best GT first, even if a later estimate fits it better
    assert match_bop19([[0.01, 0.5], [0.005, 0.5]], [0.9, 0.8], 0.1).tolist() == [0, -1]
    assert match_bop19([[np.nan, 0.01]], [1.0], 0.1).tolist() == [1]
    assert assign_nearest(np.array([[1.0, 2.0], [0.5, 3.0]]), [0.9, 0.8]).tolist() == [0, 1]
    assert assign_nearest(np.array([[1.0, 2.0], [0.5, 3.0]]), [0.9, 0.8], fixed=[1, None]).tolist() == [1, 0]


def _bop_estimates(ds, shift_mm=None):
    out = []
    for im_id in ds.image_ids(1):
        for g in ds.gt(1, im_id):
            t = g.t if shift_mm is None else g.t + shift_mm(g)
            out.append(BopEstimate(1, im_id, g.obj_id, 1.0 - 0.1 * g.index, g.R, t, 0.5))
    return out


def test_bop19_perfect_and_shifted(dataset):
    ds = BopDataset(dataset)
    res = evaluate_bop19(ds, _bop_estimates(ds))
    s = res.summary
    assert s.n_targets == 5
    assert s.ar_mssd == 1.0 and s.ar_mspd == 1.0 and s.ar_vsd == 1.0 and s.ar == 1.0
    assert s.adds_auc >= 0.995  # rounding-level errors (1e-13 m) miss only the x = 0 grid point
    assert s.mean_time_per_image_s == 0.5
    # a sideways shift of 0.12 diameters: normalized MSSD = 0.12 -> 8 of 10 thresholds pass
    diam = {o: ds.model_info(o)["diameter"] for o in (1, 2)}
    res = evaluate_bop19(ds, _bop_estimates(ds, lambda g: np.array([0.12 * diam[g.obj_id], 0, 0])), with_vsd=False)
    assert res.summary.ar_mssd == pytest.approx(0.8)
    assert 0.0 < res.summary.ar_mspd < 1.0
    assert res.per_category["obj_000002"].n_targets == 3
    # a missing estimate is a miss for every metric; extra estimates beyond inst_count are dropped
    ests = [e for e in _bop_estimates(ds) if not (e.im_id == 2)]
    res = evaluate_bop19(ds, ests, with_vsd=False)
    assert res.summary.ar_mssd == pytest.approx(4 / 5)


def test_bop19_vsd_detects_depth_error(dataset):
    ds = BopDataset(dataset)
    # 20 mm behind along the optical axis: MSSD 20 mm passes most thresholds, but VSD's
    # depth differences (>= 20 mm) fail its small taus
    res = evaluate_bop19(ds, _bop_estimates(ds, lambda g: g.t / np.linalg.norm(g.t) * 20.0))
    s = res.summary
    assert 0.0 < s.ar_vsd < 1.0
    rec = np.array(s.recall_vsd)  # (taus, thresholds)
    assert (rec[0] <= rec[-1] + 1e-12).all()  # looser tau, higher recall


def test_objaversepose_perfect_scaled_rotated_missing(dataset):
    ds = BopDataset(dataset)
    perfect = evaluate_objaversepose(ds, _gt_predictions(ds))
    s = perfect.summary
    assert perfect.n_targets == 6
    for lv in ("0%", "25%", "50%", "75%"):
        assert s.iou[lv].iou75 == 1.0
    assert s.rotation.mean_rot_err_deg == pytest.approx(0.0, abs=1e-6) and s.rotation.acc_15deg == 1.0
    assert s.adds_auc >= 0.995 and s.acc_5deg5cm == 1.0
    assert s.chamfer_l2_mean_m < 0.01  # 256 of the GT's own 2048 points
    # boxes 1.2x too large, same pose: IoU = 1 / 1.728 exactly
    scaled = evaluate_objaversepose(ds, _gt_predictions(ds, scale=1.2))
    ious = [r.iou for r in scaled.instances]
    np.testing.assert_allclose(ious, 1 / 1.728, atol=1e-9)
    assert scaled.summary.iou["all"].iou50 == 1.0 and scaled.summary.iou["all"].iou75 == 0.0
    # tilted 20° about x: 20° for the crate and for the can's axis
    rotated = evaluate_objaversepose(ds, _gt_predictions(ds, perturb=axis_rotation("x", np.radians(20))))
    rs = rotated.summary
    assert rs.rotation.mean_rot_err_deg == pytest.approx(20.0, abs=1e-6)
    assert rs.rotation.acc_15deg == 0.0 and rs.rotation.acc_30deg == 1.0
    r0 = rotated.instances[0]
    g0 = ds.gt(1, 0)[0]
    T_g = np.eye(4)
    T_g[:3, :3], T_g[:3, 3] = g0.R, g0.t / 1000
    T_e = T_g.copy()
    T_e[:3, :3] = g0.R @ axis_rotation("x", np.radians(20))
    assert r0.iou == pytest.approx(iou_3d([0.1, 0.06, 0.04], T_e, [0.1, 0.06, 0.04], T_g), abs=1e-12)
    # spinning the can about its axis is free
    spun = evaluate_objaversepose(ds, _gt_predictions(ds, perturb=axis_rotation("y", 1.0)))
    cans = [r for r in spun.instances if r.category == "can"]
    assert all(r.rot_err_deg < 1e-6 and r.iou > 0.999 for r in cans)
    # a missing prediction fails at every threshold and leaves the mean error alone
    missing = evaluate_objaversepose(ds, _gt_predictions(ds, drop={(1, 0)}))
    ms = missing.summary
    assert ms.iou["all"].iou25 == pytest.approx(5 / 6) and ms.coverage == pytest.approx(5 / 6)
    assert ms.rotation.mean_rot_err_deg == pytest.approx(0.0, abs=1e-6)
    assert ms.rotation.acc_15deg == pytest.approx(0.5 * (2 / 3 + 1.0))  # per category: crate 2/3, can 3/3


def test_relative_rotation_protocol(dataset):
    ds = BopDataset(dataset)
    g_r = [g for g in ds.gt(1, 1) if g.obj_id == 2][0]
    g_q = [g for g in ds.gt(1, 2) if g.obj_id == 2][0]
    R_true = g_q.R @ g_r.R.T
    pairs = [RelativePair(1, 2, 1, 2, R_true),
             RelativePair(1, 2, 1, 2, R_true @ g_r.R @ axis_rotation("y", 0.7) @ g_r.R.T),  # spin about the can axis
             RelativePair(1, 2, 1, 2, R_true @ g_r.R @ axis_rotation("x", np.radians(40)) @ g_r.R.T)]
    res = evaluate_relative_rotation(ds, pairs)
    errs = [r.rot_err_deg for r in res.instances]
    np.testing.assert_allclose(errs, [0.0, 0.0, 40.0], atol=1e-6)
    assert res.summary.rotation.acc_15deg == pytest.approx(2 / 3)
    with pytest.raises(InputError, match="2 instances"):
        evaluate_relative_rotation(ds, [RelativePair(1, 1, 0, 1, np.eye(3))])


def test_poseforge_eval_cli(dataset, tmp_path, capsys):
    ds = BopDataset(dataset)
    write_predictions(tmp_path / "perfect.json", _gt_predictions(ds))
    write_predictions(tmp_path / "scaled.json", _gt_predictions(ds, scale=1.2))
    out = tmp_path / "out"
    rc = main(["eval", "--dataset", str(dataset), "--results", str(tmp_path / "perfect.json"), str(tmp_path / "scaled.json"),
               "--out", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    rows = {}
    for line in text.splitlines():  # the first table is the IoU success table
        if line.startswith(("perfect ", "scaled ")):
            rows.setdefault(line.split()[0], line.split())
    assert rows["perfect"][1:9] == ["100.0"] * 8
    assert rows["scaled"][5:9] == ["100.0"] * 4  # IoU >= .50 at every occlusion level
    res = json.loads((out / "results.json").read_text())
    assert list(res) == ["perfect", "scaled"]
    assert res["scaled"]["summary"]["iou"]["all"]["iou75"] == 0.0
    with open(out / "iou_success.csv") as f:
        table = list(csv.reader(f))
    assert table[0][0] == "Method" and [r[0] for r in table[1:]] == ["perfect", "scaled"]
    assert float(table[2][table[0].index("all@.75")]) == 0.0
    for png in ("iou_success.png", "rotation_cdf.png"):
        with Image.open(out / png) as im:
            assert im.format == "PNG" and im.size[0] > 300
    inst = json.loads((out / "instances_scaled.json").read_text())
    assert len(inst) == 6

    # BOP19 on a CSV next to a broken one: the good file is scored, the bad one named
    write_results_csv(tmp_path / "gt_poses.csv", _bop_estimates(ds))
    (tmp_path / "broken.csv").write_text("scene_id,im_id,obj_id,score,R,t,time\n1,0,1,x,1 0 0 0 1 0 0 0 1,0 0 1,0\n")
    rc = main(["eval", "--dataset", str(dataset), "--results", str(tmp_path / "gt_poses.csv"), str(tmp_path / "broken.csv"),
               "--protocol", "bop19", "--out", str(tmp_path / "out2"), "--no-plots"])
    cap = capsys.readouterr()
    assert rc == 1
    assert "broken.csv: line 2" in cap.err
    bop_row = [l for l in cap.out.splitlines() if l.startswith("gt_poses ")][0].split()
    assert bop_row[1:5] == ["1.000"] * 4
    res2 = json.loads((tmp_path / "out2" / "results.json").read_text())
    assert res2["gt_poses"]["summary"]["AR"] == 1.0

    # relative rotation from a pairs file
    g_r = [g for g in ds.gt(1, 1) if g.obj_id == 2][0]
    g_q = [g for g in ds.gt(1, 2) if g.obj_id == 2][0]
    write_pairs(tmp_path / "rel.json", [RelativePair(1, 2, 1, 2, g_q.R @ g_r.R.T)])
    rc = main(["eval", "--dataset", str(dataset), "--results", str(tmp_path / "rel.json"), "--out", str(tmp_path / "out3")])
    assert rc == 0
    assert json.loads((tmp_path / "out3" / "results.json").read_text())["rel"]["summary"]["acc_15deg"] == 1.0


def test_bop19_top_n_and_invisible_gt(dataset):
    ds = BopDataset(dataset)
    base = [e for e in _bop_estimates(ds) if not (e.im_id == 0 and e.obj_id == 1)]
    g = ds.gt(1, 0)
    visible, hidden = g[0], g[2]
    # the image has one target of obj 1 (inst_count 1): only the best-scored estimate is kept
    wrong_first = base + [BopEstimate(1, 0, 1, 0.9, visible.R, visible.t + [300.0, 0, 0]),
                          BopEstimate(1, 0, 1, 0.5, visible.R, visible.t)]
    assert evaluate_bop19(ds, wrong_first, with_vsd=False).summary.ar_mssd == pytest.approx(4 / 5)
    right_first = base + [BopEstimate(1, 0, 1, 0.9, visible.R, visible.t), BopEstimate(1, 0, 1, 0.5, visible.R, visible.t + [300.0, 0, 0])]
    assert evaluate_bop19(ds, right_first, with_vsd=False).summary.ar_mssd == pytest.approx(1.0)
    # an estimate on the hidden instance matches it, and that is no true positive
    on_hidden = base + [BopEstimate(1, 0, 1, 0.9, hidden.R, hidden.t)]
    assert evaluate_bop19(ds, on_hidden, with_vsd=False).summary.ar_mssd == pytest.approx(4 / 5)


def test_objaversepose_assignment_without_inst_and_csv_input(dataset, tmp_path):
    ds = BopDataset(dataset)
    preds = _gt_predictions(ds)
    for p in preds:
        p.inst = None
    preds.reverse()  # file order must not matter: nearest instance wins
    res = evaluate_objaversepose(ds, preds)
    assert res.summary.iou["all"].iou75 == 1.0 and res.n_unassigned_predictions == 0
    # a BOP CSV scored on the ObjaversePose protocol: no size, so every IoU threshold fails
    # (issue 9: the GT size used to be filled in silently) ...
    write_results_csv(tmp_path / "six_d.csv", _bop_estimates(ds))
    from pipeline.evaluation import evaluate_file

    name, res = evaluate_file(ds, tmp_path / "six_d.csv", "objaversepose")
    assert name == "six_d" and res.n_without_size == 6 and res.n_sizes_from_gt == 0
    assert res.summary.iou["all"].iou25 == 0.0 and res.summary.rotation.acc_15deg == 1.0  # the pose still counts
    # ... unless the GT size is asked for explicitly
    name, res = evaluate_file(ds, tmp_path / "six_d.csv", "objaversepose", oracle_size=True)
    assert name == "six_d" and res.n_sizes_from_gt == 6 and res.summary.iou["all"].iou75 == 1.0


def test_predictions_json_errors_name_file_and_item(tmp_path):
    from pipeline.evaluation import read_predictions

    p = tmp_path / "bad.json"
    p.write_text(json.dumps({"predictions": [{"scene_id": 1, "im_id": 0, "obj_id": 1, "R": np.eye(3).tolist(), "t": [0, 0, 1]},
                                             {"scene_id": 1, "im_id": 0, "obj_id": 1, "R": [1, 2], "t": [0, 0, 1]}]}))
    with pytest.raises(InputError, match=r"bad\.json: prediction 1: R must be 3x3"):
        read_predictions(p)
    p.write_text(json.dumps([{"scene_id": 1, "im_id": 0, "R": np.eye(3).tolist(), "t": [0, 0, 1]}]))
    with pytest.raises(InputError, match="prediction 0: missing 'obj_id'"):
        read_predictions(p)
    good = tmp_path / "good.json"
    write_predictions(good, [Prediction(1, 2, 3, np.eye(3), np.array([0.1, 0, 1]), np.array([0.1, 0.2, 0.3]), 0.7, 0.1, inst=1)], "M")
    back, method = read_predictions(good)
    assert method == "M" and back[0].inst == 1 and back[0].score == 0.7
    np.testing.assert_array_equal(back[0].size, [0.1, 0.2, 0.3])


def test_results_csv_with_a_byte_order_mark_reads(tmp_path):
    p = tmp_path / "excel.csv"
    write_results_csv(p, [BopEstimate(1, 0, 2, 0.5, np.eye(3), np.array([0.0, 0.0, 600.0]), 0.1)])
    p.write_bytes(b"\xef\xbb\xbf" + p.read_bytes())
    back = read_results_csv(p)
    assert len(back) == 1 and back[0].obj_id == 2 and back[0].t[2] == 600.0


def test_vsd_delta_is_configurable(dataset):
    """δ decides which estimated pixels count as visible behind the test surface; a large
    δ makes the pixels of an estimate pushed behind the scene visible and costlier."""
    ds = BopDataset(dataset)
    ests = _bop_estimates(ds, lambda g: g.t / np.linalg.norm(g.t) * 40.0 + np.array([15.0, 0.0, 0.0]))
    default = evaluate_bop19(ds, ests).summary.ar_vsd
    assert evaluate_bop19(ds, ests, vsd_delta_mm=15.0).summary.ar_vsd == default
    assert evaluate_bop19(ds, ests, vsd_delta_mm=100.0).summary.ar_vsd < default
