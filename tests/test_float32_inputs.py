"""float32 method outputs score exactly (issue 17 §2).

Torch methods write float32 poses, orthonormal only to ~5e-8, and BOP text files round
``cam_R_m2c``. Every rotation read is snapped to the nearest rotation; box IoU, the
symmetric IoU paths and the rotation angle are checked on float32-rounded GT boxes
against independent references: scipy's halfspace intersection (qhull) of the boxes as
given (parallelepipeds when not orthonormal), scipy's polar decomposition and its
rotation magnitude; end to end through ``poseforge eval`` on a dataset built here.
"""
import json
import shutil

import numpy as np
import pytest
from scipy.linalg import polar
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection
from scipy.spatial.transform import Rotation
from test_eval_protocols import build_dataset

from pipeline.bop.reader import BopDataset
from pipeline.bop.results import BopEstimate, read_results_csv, write_results_csv
from pipeline.bridges.bop_method import import_bop_csv
from pipeline.cli import main
from pipeline.core.errors import InputError
from pipeline.core.frames import nearest_rotation, snap_rotation
from pipeline.core.symmetry import axis_rotation, parse_symmetry
from pipeline.evaluation import evaluate_file
from pipeline.metrics import iou_3d_batch, iou_3d_symmetric_batch, rotation_error_batch
from pipeline.metrics.pose import angle_between_rotations


def f32(a):
    return np.asarray(a, np.float64).astype(np.float32).astype(np.float64)


def random_boxes(n, seed, t_spread=1.0, lo=0.02, hi=0.5):
    """GT boxes as in a camera frame: sizes ``(n, 3)`` m, poses ``(n, 4, 4)``."""
    rng = np.random.default_rng(seed)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=rng).as_matrix()
    T[:, :3, 3] = rng.uniform(-t_spread, t_spread, (n, 3)) + [0.0, 0.0, 1.5]
    return rng.uniform(lo, hi, (n, 3)), T


def _halfspaces(size, T):
    """The 6 half-spaces ``[n | -d]`` of the solid ``T[:3, 3] + T[:3, :3] diag(size / 2) [-1, 1]^3``
    (a parallelepiped when ``T`` is not orthonormal: face normals are cross products)."""
    A, t, h = T[:3, :3], T[:3, 3], 0.5 * np.asarray(size)
    out = []
    for i in range(3):
        n = np.cross(A[:, (i + 1) % 3], A[:, (i + 2) % 3])
        n *= np.sign(n @ A[:, i])
        for s in (1.0, -1.0):
            out.append(np.r_[s * n, -(s * n @ t + h[i] * (n @ A[:, i]))])
    return np.array(out)


def reference_iou(sa, Ta, sb, Tb):
    """IoU by qhull: the intersection polytope of the 12 half-spaces, its hull volume."""
    H = np.vstack([_halfspaces(sa, Ta), _halfspaces(sb, Tb)])
    A, b = H[:, :3], -H[:, 3]
    inner = Ta[:3, 3]
    if not np.all(A @ inner < b - 1e-9 * np.linalg.norm(A, axis=1)):  # centre of A not inside B: a Chebyshev centre
        res = linprog(np.r_[0, 0, 0, -1], A_ub=np.c_[A, np.linalg.norm(A, axis=1)], b_ub=b,
                      bounds=[(None, None)] * 3 + [(0, None)])
        if not res.success or res.x[3] < 1e-9:
            return 0.0
        inner = res.x[:3]
    inter = ConvexHull(HalfspaceIntersection(H, inner).intersections).volume
    va = abs(np.linalg.det(Ta[:3, :3])) * np.prod(sa)
    vb = abs(np.linalg.det(Tb[:3, :3])) * np.prod(sb)
    return inter / (va + vb - inter)


def _ref_batch(sa, Ta, sb, Tb):
    return np.array([reference_iou(sa[i], Ta[i], sb[i], Tb[i]) for i in range(len(sa))])


# --------------------------------------------------------------------------- snapping
def test_nearest_rotation_is_the_polar_factor_and_keeps_float64_rotations():
    R64 = Rotation.random(1000, random_state=1).as_matrix()
    R32 = f32(R64)
    dev32 = np.abs(np.swapaxes(R32, 1, 2) @ R32 - np.eye(3)).max()
    assert 1e-8 < dev32 < 1e-6  # what a float32 method writes
    snapped = nearest_rotation(R32)
    polar_factor = np.array([polar(M)[0] for M in R32])
    np.testing.assert_allclose(snapped, polar_factor, atol=1e-15)
    assert np.abs(np.swapaxes(snapped, 1, 2) @ snapped - np.eye(3)).max() < 1e-14  # float64 rounding
    assert np.allclose(np.linalg.det(snapped), 1.0, atol=1e-14)
    assert np.array_equal(nearest_rotation(snapped), snapped)  # idempotent
    assert np.abs(snapped - R32).max() < 1e-7
    # a float64 rotation comes back bit for bit (poseforge's own files round-trip exactly)
    assert np.array_equal(nearest_rotation(R64), R64)
    # a reflection never comes back: the nearest *rotation* (det +1)
    M = R64[:5] @ np.diag([1.0, 1.0, -1.0])
    assert np.allclose(np.linalg.det(nearest_rotation(M)), 1.0)


@pytest.mark.parametrize("bad, message", [
    (1.1 * np.eye(3), r"not orthonormal"),
    (np.array([[1.0, 0.05, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), r"not orthonormal"),  # a shear
    (np.diag([1.0, 1.0, -1.0]), r"reflection \(det = -1\)"),
    (np.full((3, 3), np.nan), r"non-finite"),
])
def test_snap_rotation_rejects_what_is_not_a_rotation(bad, message, tmp_path):
    path = tmp_path / "poses.json"
    with pytest.raises(InputError, match=message) as err:
        snap_rotation(bad, "prediction 7", path)
    text = str(err.value)
    assert text.startswith(f"{path}: prediction 7: ") and "\n" not in text
    R = f32(Rotation.random(random_state=4).as_matrix())
    out = snap_rotation(R, "prediction 0", path)
    assert np.abs(out.T @ out - np.eye(3)).max() < 1e-14 and np.abs(out - R).max() < 1e-7


# --------------------------------------------------------------------------- box IoU
def test_float32_gt_boxes_score_iou_one_against_the_halfspace_reference():
    size, T = random_boxes(1200, 17)
    s32, T32 = f32(size), f32(T)
    # the GT read as float32 and a prediction equal to it: the same box, IoU 1
    same = iou_3d_batch(s32, T32, s32, T32)
    assert np.abs(same - 1.0).max() < 1e-12
    # the float32 prediction of a float64 GT: within 1e-6 of qhull (itself within ~1e-6 of 1)
    got = iou_3d_batch(s32, T32, size, T)
    ref = _ref_batch(s32, T32, size, T)
    assert ref.min() > 1 - 1e-4  # float32 rounds a 2 m translation by ~1e-7 m: tiny boxes move
    assert np.abs(got - ref).max() < 1e-6


def test_float32_random_pairs_match_the_halfspace_reference():
    sa, Ta = random_boxes(300, 5, t_spread=0.05, lo=0.05, hi=0.3)
    sb, Tb = random_boxes(300, 6, t_spread=0.05, lo=0.05, hi=0.3)
    sa, Ta, sb, Tb = f32(sa), f32(Ta), f32(sb), f32(Tb)
    got = iou_3d_batch(sa, Ta, sb, Tb)
    ref = _ref_batch(sa, Ta, sb, Tb)
    assert (ref > 0.05).mean() > 0.5  # mostly overlapping pairs
    assert np.abs(got - ref).max() < 1e-6


BOP_QUARTER = {"diameter": 1.0, **parse_symmetry("y-quarter").to_bop()}


@pytest.mark.parametrize("label", ["y-quarter", "cube", "y-cone", "y-cylinder", "z-cylinder", "sphere", "bop"])
def test_symmetric_iou_of_float32_estimates_matches_the_reference(label):
    """The estimate is the GT re-posed by one of its symmetries and written in float32:
    the symmetry-aware IoU is the IoU of that re-posed GT (qhull), within 1e-6."""
    n = 150
    rng = np.random.default_rng(sum(map(ord, label)))
    size, T_g = random_boxes(n, 40 + len(label))
    sym = parse_symmetry("y-quarter" if label == "bop" else label)
    cont = sym.continuous_axes
    if len(cont) >= 2:
        size = np.repeat(size[:, :1], 3, axis=1)  # a ball's box is a cube
        S = Rotation.random(n, random_state=rng).as_matrix()
    else:
        disc = sym.discrete_group()
        S = disc[rng.integers(len(disc), size=n)]
        if cont:
            S = np.array([axis_rotation(cont[0], a) for a in rng.uniform(0, 2 * np.pi, n)]) @ S
    T_sym = T_g.copy()
    T_sym[:, :3, :3] = T_g[:, :3, :3] @ S
    s_e, T_e = f32(size), f32(T_sym)
    got = iou_3d_symmetric_batch(s_e, T_e, size, T_g, BOP_QUARTER if label == "bop" else label)
    ref = _ref_batch(s_e, T_e, size, T_sym)
    assert ref.min() > 1 - 1e-4
    assert np.abs(got - ref).max() < 1e-6


# --------------------------------------------------------------------------- rotation error
def test_rotation_angle_is_accurate_at_0_and_180_degrees():
    R = Rotation.random(400, random_state=8).as_matrix()
    Q = Rotation.random(400, random_state=9).as_matrix()
    ref = np.degrees((Rotation.from_matrix(R).inv() * Rotation.from_matrix(Q)).magnitude())
    np.testing.assert_allclose(angle_between_rotations(R, Q), ref, atol=1e-10)
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    for theta in (1e-9, 1e-6, 0.3, np.pi - 1e-6, np.pi):
        D = Rotation.from_rotvec(axis * theta).as_matrix()
        got = angle_between_rotations(R[0], R[0] @ D)
        assert got == pytest.approx(np.degrees(theta), abs=1e-12 * 180 + 1e-13)


@pytest.mark.parametrize("symmetry", [None, "y-quarter", "y-cylinder", "sphere"])
def test_rotation_error_of_float32_gt_poses(symmetry):
    R64 = Rotation.random(1000, random_state=12).as_matrix()
    R32 = f32(R64)
    assert rotation_error_batch(R32, R32, symmetry).max() == 0.0
    assert rotation_error_batch(R32, R64, symmetry).max() <= 1e-4
    assert rotation_error_batch(nearest_rotation(R32), R64, symmetry).max() <= 1e-4


# --------------------------------------------------------------------------- end to end
@pytest.fixture(scope="module")
def rounded_dataset(tmp_path_factory):
    """The evaluation test dataset with ``cam_R_m2c`` / ``cam_t_m2c`` rounded as BOP
    files are (8 and 6 decimals): orthonormal only to ~1e-8."""
    root = build_dataset(tmp_path_factory.mktemp("f32"))
    path = root / "test" / "000001" / "scene_gt.json"
    gt = json.loads(path.read_text())
    for entries in gt.values():
        for e in entries:
            e["cam_R_m2c"] = [round(v, 8) for v in e["cam_R_m2c"]]
            e["cam_t_m2c"] = [round(v, 6) for v in e["cam_t_m2c"]]
    path.write_text(json.dumps(gt))
    return root


def _raw_gt(root):
    gt = json.loads((root / "test" / "000001" / "scene_gt.json").read_text())
    side = json.loads((root / "test" / "000001" / "scene_objaversepose.json").read_text())
    for im_id, entries in gt.items():
        for k, e in enumerate(entries):
            yield int(im_id), k, e, side[im_id][k]


def _write_raw_predictions(root, path, cast):
    """Predictions equal to the GT numbers of the files, each passed through ``cast``."""
    preds = [{"scene_id": 1, "im_id": im_id, "obj_id": e["obj_id"], "inst": k,
              "R": [cast(v) for v in e["cam_R_m2c"]], "t": [cast(v / 1000.0) for v in e["cam_t_m2c"]],
              "size": [cast(v) for v in x["size"]]} for im_id, k, e, x in _raw_gt(root)]
    path.write_text(json.dumps({"predictions": preds, "method": path.stem}))
    return preds


def _eval_instances(root, preds_path, out):
    assert main(["eval", "--dataset", str(root), "--results", str(preds_path), "--out", str(out), "--no-vsd",
                 "--no-plots"]) == 0
    (res,) = json.loads((out / "results.json").read_text()).values()
    (inst_file,) = out.glob("instances_*.json")
    return res["summary"], json.loads(inst_file.read_text())


def test_reader_snaps_rounded_bop_gt(rounded_dataset):
    ds = BopDataset(rounded_dataset)
    for im_id in ds.image_ids(1):
        for g in ds.gt(1, im_id):
            assert np.abs(g.R.T @ g.R - np.eye(3)).max() < 1e-14 and np.linalg.det(g.R) > 0


def test_float32_predictions_through_poseforge_eval_score_exactly(rounded_dataset, tmp_path):
    ds = BopDataset(rounded_dataset)
    # the GT numbers themselves: rotation error 0, IoU 1
    _write_raw_predictions(rounded_dataset, tmp_path / "same.json", float)
    summary, inst = _eval_instances(rounded_dataset, tmp_path / "same.json", tmp_path / "out_same")
    assert len(inst) == 6 and all(r["has_prediction"] for r in inst)
    assert all(r["rot_err_deg"] == 0.0 and abs(r["iou"] - 1.0) < 1e-12 for r in inst)
    # the same written by a float32 method
    preds = _write_raw_predictions(rounded_dataset, tmp_path / "f32.json", lambda v: float(np.float32(v)))
    summary, inst = _eval_instances(rounded_dataset, tmp_path / "f32.json", tmp_path / "out_f32")
    assert summary["iou"]["all"]["iou75"] == 1.0 and summary["acc_15deg"] == 1.0
    assert max(r["rot_err_deg"] for r in inst) <= 1e-4
    by_key = {(r["im_id"], r["inst"]): r for r in inst}
    for p in preds:
        g = ds.gt(1, p["im_id"])[p["inst"]]
        T_e, T_g = np.eye(4), np.eye(4)
        T_e[:3, :3], T_e[:3, 3] = np.reshape(p["R"], (3, 3)), p["t"]
        T_g[:3, :3], T_g[:3, 3] = g.R, g.t / 1000.0
        ref = reference_iou(np.array(p["size"]), T_e, np.asarray(g.extra["size"]), T_g)
        # the can's symmetry can only raise its IoU; the crate's is the plain one
        got = by_key[(p["im_id"], p["inst"])]["iou"]
        assert got >= ref - 1e-6 and (g.extra["symmetry"] != "none" or abs(got - ref) < 1e-6)
        assert ref > 1 - 1e-5
    # BOP19 on a float32 results CSV: every estimate is correct
    ests = [BopEstimate(1, im_id, e["obj_id"], 1.0, f32(e["cam_R_m2c"]).reshape(3, 3), f32(e["cam_t_m2c"]))
            for im_id, _k, e, _x in _raw_gt(rounded_dataset)]
    write_results_csv(tmp_path / "f32.csv", ests)
    _name, res = evaluate_file(ds, tmp_path / "f32.csv", "bop19", with_vsd=False)
    assert res.summary.to_dict()["AR_MSSD"] == 1.0 and res.summary.to_dict()["AR_MSPD"] == 1.0


def test_non_rotations_stay_errors_naming_the_file(rounded_dataset, tmp_path):
    ds = BopDataset(rounded_dataset)
    g = ds.gt(1, 0)[0]
    # predictions JSON: a matrix scaled by 1.1
    preds = _write_raw_predictions(rounded_dataset, tmp_path / "scaled.json", float)
    preds[2]["R"] = (1.1 * np.reshape(preds[2]["R"], (3, 3))).tolist()
    (tmp_path / "scaled.json").write_text(json.dumps({"predictions": preds}))
    with pytest.raises(InputError, match=r"prediction 2 .*R is not orthonormal") as err:
        evaluate_file(ds, tmp_path / "scaled.json")
    assert str(err.value).startswith(str(tmp_path / "scaled.json")) and "\n" not in str(err.value)
    # results CSV: a shear, named by line; an importer reports the row and keeps the rest
    shear = g.R @ np.array([[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    write_results_csv(tmp_path / "shear.csv", [BopEstimate(1, 0, 1, 1.0, g.R, g.t), BopEstimate(1, 0, 1, 0.5, shear, g.t)])
    with pytest.raises(InputError, match=r"line 3 \(scene 1 image 0 obj_id 1\): R is not orthonormal") as err:
        read_results_csv(tmp_path / "shear.csv")
    assert str(err.value).startswith(str(tmp_path / "shear.csv")) and "\n" not in str(err.value)
    imported, report = import_bop_csv(tmp_path / "shear.csv", ds)
    assert len(imported) == 1 and report.n_expected == 2 and len(report.problems) == 1
    assert "shear.csv: line 3" in report.problems[0] and "orthonormal" in report.problems[0]
    # GT: a scaled cam_R_m2c in scene_gt.json
    bad_root = tmp_path / "bad_gt"
    shutil.copytree(rounded_dataset, bad_root)
    path = bad_root / "test" / "000001" / "scene_gt.json"
    gt = json.loads(path.read_text())
    gt["1"][1]["cam_R_m2c"] = [1.1 * v for v in gt["1"][1]["cam_R_m2c"]]
    path.write_text(json.dumps(gt))
    with pytest.raises(InputError, match=r"image 1 instance 1 cam_R_m2c: R is not orthonormal") as err:
        BopDataset(bad_root).gt(1, 1)
    assert str(err.value).startswith(str(path)) and "\n" not in str(err.value)
