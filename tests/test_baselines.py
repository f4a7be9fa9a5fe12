"""CPU baselines against independent references: synthetic ray-cast views whose answer
is known by construction (box size, pose, scale, relative rotation), then every
baseline through ``poseforge predict`` and ``poseforge eval`` on the shared benchmark."""
import json
import sys

import cv2
import numpy as np
import pytest
import trimesh
from baseline_fixtures import small_benchmark

from pipeline.adapters import make_method
from pipeline.adapters.geometry import backproject, icp_point_to_plane, read_depth_m
from pipeline.adapters.model_icp import align_model, load_model, observed_points
from pipeline.adapters.queries import ImageQuery, PairQuery, View
from pipeline.cli import main
from pipeline.core.frames import invert_transform, look_at_opencv
from pipeline.core.symmetry import axis_rotation
from pipeline.geometry.raycast import RaycastScene
from pipeline.metrics import iou_3d, rotation_error

W, H = 160, 120
K = np.array([[150.0, 0, 79.5], [0, 150.0, 59.5], [0, 0, 1]])
DEPTH_SCALE = 0.1  # mm per PNG unit


def _asymmetric_mesh() -> trimesh.Trimesh:
    """An L bracket with unequal arms and a stub (no rotational symmetry), centred on its box."""
    a = trimesh.creation.box(extents=(0.12, 0.04, 0.06))
    a.apply_translation((0.0, -0.02, 0.0))
    b = trimesh.creation.box(extents=(0.04, 0.07, 0.06))
    b.apply_translation((0.04, 0.035, 0.0))
    c = trimesh.creation.box(extents=(0.03, 0.02, 0.03))
    c.apply_translation((-0.045, 0.01, 0.015))
    m = trimesh.util.concatenate([a, b, c])
    m.apply_translation(-(m.bounds[0] + m.bounds[1]) / 2)
    return m


def _render_view(tmp_path, name, mesh, T_world_obj, eye, with_plane=True):
    """Depth PNG + mask PNG of ``mesh`` placed at ``T_world_obj`` (world y up, support at
    y = 0) seen from ``eye``; returns the view dict of a request and the GT (R, t) m."""
    T_world_cam = look_at_opencv(np.asarray(eye, float), T_world_obj[:3, 3])
    meshes, Ts, ids = [mesh], [T_world_obj], [1]
    if with_plane:
        plane = trimesh.creation.box(extents=(1.5, 0.01, 1.5))
        plane.apply_translation((0.0, -0.005, 0.0))
        meshes.append(plane)
        Ts.append(np.eye(4))
        ids.append(2)
    res = RaycastScene(meshes, Ts, ids).render(K, T_world_cam, W, H)
    depth_path, mask_path = tmp_path / f"{name}_depth.png", tmp_path / f"{name}_mask.png"
    cv2.imwrite(str(depth_path), np.round(res.depth * 1000.0 / DEPTH_SCALE).astype(np.uint16))
    cv2.imwrite(str(mask_path), (res.instance == 1).astype(np.uint8) * 255)
    T_cam_obj = invert_transform(T_world_cam) @ T_world_obj
    view = {"scene_id": 1, "im_id": name, "inst": 0, "obj_id": 1, "K": K.tolist(), "width": W, "height": H,
            "rgb_path": None, "depth_path": str(depth_path), "depth_scale": DEPTH_SCALE, "mask_visib_path": str(mask_path)}
    return view, T_cam_obj[:3, :3], T_cam_obj[:3, 3]


def _query(view, mode="category-level", **extra):
    inst = {"obj_id": 1, "inst": 0, "mask_visib_path": view["mask_visib_path"], **extra}
    return ImageQuery(1, 0, K, W, H, None, view["depth_path"], DEPTH_SCALE, [inst], mode=mode)


def _placed(R, size_y, x=0.0, z=0.0):
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = (x, size_y / 2.0, z)  # standing on the support
    return T


def test_depth_box_recovers_an_upright_box(tmp_path):
    """A 9 x 6 x 5 cm box turned 30° about up, seen from 35° elevation at ~0.4 m: at
    150 px focal length a pixel is ~2.7 mm there, so the footprint's minimum-area
    rectangle is good to about two pixels (6 mm) and the height (top face points, exact
    depth) to 3 mm."""
    ext = np.array([0.09, 0.06, 0.05])
    T = _placed(axis_rotation("y", np.radians(30)), ext[1])
    view, R_g, t_g = _render_view(tmp_path, 0, trimesh.creation.box(extents=ext), T, eye=[0.25, 0.25, 0.25])
    (pred,) = make_method("depth-box").predict(_query(view))
    assert pred.score == 1.0  # the support plane was found
    np.testing.assert_allclose(pred.size[[0, 2]], ext[[0, 2]], atol=0.006)
    assert pred.size[1] == pytest.approx(ext[1], abs=0.003)
    assert rotation_error(pred.R, R_g, "box") < 3.0  # up exact, yaw from the rectangle
    T_e, T_gt = np.eye(4), np.eye(4)
    T_e[:3, :3], T_e[:3, 3] = pred.R, pred.t
    T_gt[:3, :3], T_gt[:3, 3] = R_g, t_g
    assert iou_3d(pred.size, T_e, ext, T_gt) > 0.75


def test_depth_box_without_a_support_plane_falls_back_to_an_oriented_box(tmp_path):
    ext = np.array([0.10, 0.04, 0.06])
    T = _placed(axis_rotation("y", np.radians(10)), ext[1])
    view, R_g, t_g = _render_view(tmp_path, 0, trimesh.creation.box(extents=ext), T, eye=[0.2, 0.3, 0.25],
                                  with_plane=False)
    (pred,) = make_method("depth-box").predict(_query(view))
    assert pred.score == 0.5 and np.all(pred.size > 0) and np.linalg.norm(pred.t - t_g) < 0.03


def test_model_icp_recovers_the_pose_of_an_asymmetric_model(tmp_path):
    mesh = _asymmetric_mesh()
    ply = tmp_path / "model.ply"
    mm = mesh.copy()
    mm.apply_scale(1000.0)
    mm.export(ply)
    R_obj = axis_rotation("y", np.radians(125.0))
    T = _placed(R_obj, mesh.extents[1], x=0.02)
    view, R_g, t_g = _render_view(tmp_path, 0, mesh, T, eye=[0.15, 0.3, 0.3])
    (pred,) = make_method("model-icp").predict(_query(view, "model-based", model_path=str(ply)))
    assert rotation_error(pred.R, R_g) < 3.0
    assert np.linalg.norm(pred.t - t_g) < 0.004
    np.testing.assert_allclose(pred.size, mesh.extents, atol=1e-6)  # the model's own box


def test_closed_form_scale_is_recovered_during_icp(tmp_path):
    """Generated-model case: a unit-sphere model of unknown metric scale. From the right
    pose but a 25 % wrong scale, ICP with the closed-form s* converges to the true scale;
    the full coarse-to-fine alignment finds it from scratch."""
    mesh = _asymmetric_mesh()
    radius = np.linalg.norm(mesh.vertices, axis=1).max()
    unit = mesh.copy()
    unit.apply_scale(1.0 / radius)
    unit_ply = tmp_path / "unit.ply"
    unit.export(unit_ply)
    T = _placed(axis_rotation("y", np.radians(-40.0)), mesh.extents[1])
    view, R_g, t_g = _render_view(tmp_path, 0, mesh, T, eye=[-0.1, 0.3, 0.3])
    depth = read_depth_m(view["depth_path"], DEPTH_SCALE)
    mask = cv2.imread(view["mask_visib_path"], cv2.IMREAD_GRAYSCALE) > 0
    model = load_model(str(unit_ply), 1.0, n_views=60)
    obs = backproject(depth, K, mask)
    al = icp_point_to_plane(obs, model.points, model.normals, R_g, t_g, scale=0.75 * radius, iterations=40,
                            estimate_scale=True, tree=model.tree)
    assert al.scale == pytest.approx(radius, rel=0.02)
    full = align_model(model, observed_points(depth, K, mask), depth, mask, K, estimate_scale=True)
    assert full.scale == pytest.approx(radius, rel=0.05) and rotation_error(full.R, R_g) < 5.0


def test_depth_icp_relative_registers_two_views(tmp_path):
    """Two views 35° apart in azimuth of an asymmetric object on its support: the relative
    rotation is the camera motion; gravity from both support planes leaves the yaw."""
    mesh = _asymmetric_mesh()
    T = _placed(axis_rotation("y", np.radians(20.0)), mesh.extents[1])
    eyes = [0.35 * np.array([np.cos(a), 0.8, np.sin(a)]) for a in np.radians([10.0, 45.0])]
    (ref, R_r, _), (qry, R_q, _) = (_render_view(tmp_path, i, mesh, T, eye=e) for i, e in enumerate(eyes))

    def view(d):
        return View(1, d["im_id"], 0, 1, K, W, H, None, d["depth_path"], DEPTH_SCALE, d["mask_visib_path"])

    R_rel = make_method("depth-icp-relative").predict_pair(PairQuery(1, 1, view(ref), view(qry)))
    assert rotation_error(R_rel @ R_r, R_q) < 5.0


@pytest.fixture(scope="module")
def predicted(tmp_path_factory):
    """Every baseline and mode through the CLI on the shared benchmark."""
    dataset = small_benchmark(tmp_path_factory)
    out = tmp_path_factory.mktemp("baseline_runs")
    runs = {"depth-box": ["--method", "depth-box"],
            "model-icp": ["--method", "model-icp", "--templates", "24", "--verify", "12"],
            "model-icp-gen": ["--method", "model-icp", "--templates", "24", "--verify", "12", "--generator-cmd",
                              f"{sys.executable} tests/fake_generator.py"],
            "depth-icp-ref": ["--method", "depth-icp-relative", "--mode", "reference-based", "--templates", "24"],
            "depth-icp-relative": ["--method", "depth-icp-relative"]}
    for name, argv in runs.items():
        assert main(["predict", "--dataset", str(dataset), "--out", str(out / f"{name}.json"), "--name", name, *argv]) == 0
    return dataset, out


def test_baselines_through_predict_and_eval(predicted, capsys):
    dataset, out = predicted
    capsys.readouterr()
    files = [str(out / f"{n}.json") for n in ("depth-box", "model-icp", "model-icp-gen", "depth-icp-ref")]
    assert main(["eval", "--dataset", str(dataset), "--results", *files, "--out", str(out / "eval"), "--no-plots"]) == 0
    text = capsys.readouterr().out
    iou_table = text.split("\n\n")[0].splitlines()
    assert iou_table[0].startswith("3D IoU success rate") and "0%@.25" in iou_table[1]
    rows = {line.split()[0]: line.split() for line in iou_table[3:]}
    assert list(rows) == ["depth-box", "model-icp", "model-icp-gen", "depth-icp-ref"]
    res = json.loads((out / "eval" / "results.json").read_text())
    # unoccluded IoU floors (ray-cast depth; see the report for the measured figures)
    assert res["depth-box"]["summary"]["iou"]["0%"]["iou25"] >= 0.8
    assert res["model-icp"]["summary"]["iou"]["0%"]["iou50"] >= 0.8
    assert res["model-icp"]["summary"]["adds_auc"] >= 0.8
    assert res["model-icp-gen"]["summary"]["adds_auc"] >= 0.7
    assert res["model-icp-gen"]["n_targets"] == 21 and res["depth-icp-ref"]["n_targets"] == 21  # anchors left out
    for name in rows:
        assert res[name]["n_unassigned_predictions"] == 0 and res[name]["summary"]["mean_time_per_image_s"] > 0
    capsys.readouterr()
    assert main(["eval", "--dataset", str(dataset), "--results", str(out / "depth-icp-relative.json"),
                 "--out", str(out / "eval_rel"), "--no-plots"]) == 0
    rel = capsys.readouterr().out.splitlines()
    assert rel[0].startswith("Relative rotation error")
    assert rel[1].split("  ")[0:1] == ["Method"] and "Mean Error (deg)  Acc@30 (%)  Acc@15 (%)" in rel[1]
    assert rel[3].split()[0] == "depth-icp-relative"
    r = json.loads((out / "eval_rel" / "results.json").read_text())["depth-icp-relative"]
    assert r["pair_list"] == "canonical" and r["summary"]["n_pairs"] == 3


@pytest.mark.blender
def test_baselines_on_a_blender_rendered_benchmark(tmp_path, capsys):
    """The same commands on a Cycles render (mug and crate, 2 views × 2 levels, 128 × 96,
    2 spp, the default sensor depth): baselines must hold up on rendered, not ray-cast,
    images. Measured when written: depth-box 100 % IoU@.25 unoccluded, model-icp ADD-S
    AUC 97 %; the bounds leave room for sensor noise."""
    from benchmark_fixtures import make_catalog

    catalog = make_catalog(tmp_path / "catalog", names=("mug", "crate")).root
    ds = tmp_path / "ds"
    assert main(["render", "benchmark", "--catalog", str(catalog), "--out", str(ds), "--views", "2", "--candidates", "40",
                 "--visibility", "1,0.5", "--resolution", "128x96", "--samples", "2", "--denoiser", "none", "--quiet"]) == 0
    for method in ("depth-box", "model-icp"):
        assert main(["predict", "--dataset", str(ds), "--method", method, "--out", str(tmp_path / f"{method}.json")]) == 0
    assert main(["eval", "--dataset", str(ds), "--results", str(tmp_path / "depth-box.json"),
                 str(tmp_path / "model-icp.json"), "--out", str(tmp_path / "eval"), "--no-plots"]) == 0
    res = json.loads((tmp_path / "eval" / "results.json").read_text())
    assert res["depth-box"]["summary"]["iou"]["0%"]["iou25"] >= 0.5
    assert res["model-icp"]["summary"]["adds_auc"] >= 0.8 and res["model-icp"]["n_unassigned_predictions"] == 0
