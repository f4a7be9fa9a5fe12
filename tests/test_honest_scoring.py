"""Honest scoring: no size is an IoU failure unless --oracle-size (and then the row says
so), impossible rotations and sizes are errors naming the file and the prediction,
unmatched predictions are counted and reported, ADD beside ADD-S, and relative
rotations are scored on the canonical pair list."""
import csv
import json
import sys
import textwrap

import numpy as np
import pytest
from baseline_fixtures import small_benchmark
from test_eval_protocols import build_dataset

from pipeline.adapters import make_method, run_method
from pipeline.bop.reader import BopDataset
from pipeline.bop.results import BopEstimate, write_results_csv
from pipeline.cli import main
from pipeline.core.errors import InputError
from pipeline.core.symmetry import axis_rotation
from pipeline.evaluation import (
    Prediction,
    RelativePair,
    evaluate_file,
    write_pairs,
    write_predictions,
)
from pipeline.evaluation.references import canonical_pairs


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return build_dataset(tmp_path_factory.mktemp("honest"))


def _gt(ds, with_size=True, perturb=None):
    out = []
    for im_id in ds.image_ids(1):
        for g in ds.gt(1, im_id):
            R = g.R if perturb is None else g.R @ perturb(g)
            out.append(Prediction(1, im_id, g.obj_id, R, g.t / 1000.0,
                                  np.asarray(g.extra["size"]) if with_size else None, 1.0, 0.02, inst=g.index))
    return out


def _write_raw(path, preds):
    path.write_text(json.dumps({"predictions": preds}))


@pytest.mark.parametrize("bad, message", [
    ({"R": (2 * np.eye(3)).tolist()}, r"not orthonormal"),
    ({"R": np.diag([1.0, 1.0, -1.0]).tolist()}, r"reflection \(det = -1\)"),
    ({"size": [-1.0, 0.0, 0.1]}, r"size must be 3 finite extents > 0"),
    ({"size": [0.1, float("nan"), 0.1]}, r"size has non-finite values"),
])
def test_impossible_predictions_are_errors_naming_file_and_prediction(dataset, tmp_path, capsys, bad, message):
    good = {"scene_id": 1, "im_id": 0, "obj_id": 1, "R": np.eye(3).tolist(), "t": [0, 0, 0.6], "size": [0.1, 0.06, 0.04]}
    path = tmp_path / "bad.json"
    _write_raw(path, [good, {**good, "im_id": 1, **bad}])
    with pytest.raises(InputError, match=message) as err:
        evaluate_file(BopDataset(dataset), path)
    assert str(path) in str(err.value) and "prediction 1" in str(err.value) and "image 1" in str(err.value)
    # through the CLI, next to a good file: the good one is scored, the bad one named, exit 1
    write_predictions(tmp_path / "fine.json", _gt(BopDataset(dataset)))
    rc = main(["eval", "--dataset", str(dataset), "--results", str(tmp_path / "fine.json"), str(path),
               "--out", str(tmp_path / "out"), "--no-plots"])
    cap = capsys.readouterr()
    assert rc == 1 and f"{path}: prediction 1" in cap.err and "fine " in cap.out


def test_csv_and_pairs_rotations_are_checked(dataset, tmp_path):
    ds = BopDataset(dataset)
    g = ds.gt(1, 0)[0]
    write_results_csv(tmp_path / "skew.csv", [BopEstimate(1, 0, 1, 1.0, g.R @ np.diag([1.0, 1.0, 1.1]), g.t)])
    with pytest.raises(InputError, match=r"skew\.csv: line 2 \(scene 1 image 0 obj_id 1\): R is not orthonormal"):
        evaluate_file(ds, tmp_path / "skew.csv", "bop19", with_vsd=False)
    write_pairs(tmp_path / "pairs.json", [RelativePair(1, 2, 1, 2, 2 * np.eye(3))])
    with pytest.raises(InputError, match=r"pairs\.json: pair 0: R is not orthonormal"):
        evaluate_file(ds, tmp_path / "pairs.json")


def test_no_size_fails_iou_and_oracle_size_marks_every_table(dataset, tmp_path, capsys):
    ds = BopDataset(dataset)
    write_predictions(tmp_path / "sixd.json", _gt(ds, with_size=False), method="sixd")
    write_predictions(tmp_path / "full.json", _gt(ds), method="full")
    name, res = evaluate_file(ds, tmp_path / "sixd.json")
    s = res.summary
    assert name == "sixd" and res.n_without_size == 6 and res.n_sizes_from_gt == 0
    assert all(s.iou[lv].iou25 == 0.0 for lv in ("all", "0%", "25%", "50%", "75%"))
    assert s.rotation.acc_15deg == 1.0 and s.adds_auc > 0.99  # the pose itself is still scored
    out = tmp_path / "out"
    rc = main(["eval", "--dataset", str(dataset), "--results", str(tmp_path / "sixd.json"), str(tmp_path / "full.json"),
               "--oracle-size", "--out", str(out), "--no-plots"])
    assert rc == 0
    text = capsys.readouterr().out
    results = json.loads((out / "results.json").read_text())
    assert list(results) == ["sixd [GT size]", "full"]  # only the method that got sizes is marked
    assert results["sixd [GT size]"]["summary"]["iou"]["all"]["iou75"] == 1.0
    for table in ("iou_success", "rotation", "adds_shape", "predictions", "iou_success_per_category", "rotation_per_category"):
        with open(out / f"{table}.csv") as f:
            names = {row[0] for row in list(csv.reader(f))[1:]}
        assert names == {"sixd [GT size]", "full"}, table
    assert text.count("sixd [GT size]") >= 6


def test_unmatched_predictions_are_counted_and_reported(dataset, tmp_path, capsys):
    ds = BopDataset(dataset)
    preds = _gt(ds)
    extra = [Prediction(1, 0, 1, np.eye(3), np.array([0.0, 0.0, 0.6]), np.full(3, 0.05), 0.1),  # 3rd crate in image 0
             Prediction(1, 99, 1, np.eye(3), np.array([0.0, 0.0, 0.6]), np.full(3, 0.05), 0.1),  # no image 99
             Prediction(1, 2, 1, np.eye(3), np.array([0.0, 0.0, 0.6]), np.full(3, 0.05), 0.1)]  # no crate in image 2
    # image 0 has two crates, both already predicted exactly: the extra one has nothing left
    write_predictions(tmp_path / "extra.json", preds + extra, method="extra")
    out = tmp_path / "out"
    assert main(["eval", "--dataset", str(dataset), "--results", str(tmp_path / "extra.json"), "--out", str(out),
                 "--no-plots"]) == 0
    cap = capsys.readouterr()
    assert "extra: 3 predictions matched no GT instance" in cap.err
    res = json.loads((out / "results.json").read_text())["extra"]
    assert res["n_unassigned_predictions"] == 3 and res["n_predictions"] == 9 and res["n_targets"] == 6
    assert res["summary"]["iou"]["all"]["iou75"] == 1.0  # the extras stole nothing
    with open(out / "predictions.csv") as f:
        rows = list(csv.DictReader(f))
    assert rows[0]["Unmatched"] == "3" and rows[0]["Targets"] == "6"


def test_add_beside_adds_against_brute_force(dataset, tmp_path):
    """Spinning the can about its axis is free for ADD-S but not for ADD; the per-instance
    ADD equals the brute-force mean point distance on the GT's shape points."""
    ds = BopDataset(dataset)
    spin = axis_rotation("y", 0.8)
    write_predictions(tmp_path / "spun.json", _gt(ds, perturb=lambda g: spin if g.obj_id == 2 else np.eye(3)))
    _, res = evaluate_file(ds, tmp_path / "spun.json")
    for rec in res.instances:
        g = ds.gt(1, rec.im_id)[rec.inst]
        pts = ds.shape_points(g.extra["shape_points_file"])
        if rec.obj_id == 2:
            expected = np.mean(np.linalg.norm(pts @ (g.R @ spin).T - pts @ g.R.T, axis=1))
            assert rec.add_m == pytest.approx(expected, rel=1e-9) and rec.add_m > 0.01
            assert rec.adds_m < 0.003  # the spun can still covers itself (2048 samples)
        else:
            assert rec.add_m == pytest.approx(0.0, abs=1e-9)
    s = res.summary
    assert s.adds_auc > 0.95 and s.add_auc < s.adds_auc - 0.05


def test_relative_rotation_on_the_canonical_pair_list(tmp_path_factory, tmp_path):
    """Two of three listed pairs answered exactly, one pair not in the list: the missing
    pair fails every Acc threshold, the outsider is counted, not scored."""
    root = small_benchmark(tmp_path_factory)
    ds = BopDataset(root)
    listed = canonical_pairs(ds)
    assert len(listed) == 3
    pairs = []
    for scene_id, obj_id, ref, query in listed[:2]:
        g_r, g_q = ds.gt(scene_id, ref)[0], ds.gt(scene_id, query)[0]
        pairs.append(RelativePair(scene_id, obj_id, ref, query, g_q.R @ g_r.R.T))
    g_a, g_b = ds.gt(1, 1)[0], ds.gt(1, 5)[0]
    pairs.append(RelativePair(1, 1, 1, 5, g_b.R @ g_a.R.T))  # a valid pair, but not a listed one
    write_pairs(tmp_path / "two.json", pairs, method="two", pair_list="canonical")
    _, res = evaluate_file(ds, tmp_path / "two.json")
    s = res.summary
    assert s.n_pairs == 3 and res.n_pairs_not_in_list == 1 and s.coverage == pytest.approx(2 / 3)
    assert s.rotation.acc_15deg == pytest.approx(2 / 3) and s.rotation.acc_30deg == pytest.approx(2 / 3)  # per category: 1, 1, 0
    assert s.rotation.mean_rot_err_deg == pytest.approx(0.0, abs=1e-4)  # arccos near 1: ~1e-6 deg float noise
    write_pairs(tmp_path / "given.json", pairs, method="given")  # no pair_list: the pairs given are scored
    _, res = evaluate_file(ds, tmp_path / "given.json")
    assert res.pair_list == "file" and res.summary.n_pairs == 3 and res.summary.rotation.acc_15deg == 1.0


def test_command_adapter_drops_impossible_rotations(dataset, tmp_path):
    script = tmp_path / "skewed.py"
    script.write_text(textwrap.dedent("""
        import json, sys
        for line in sys.stdin:
            req = json.loads(line)
            if req["type"] == "end":
                break
            preds = [{"obj_id": i["obj_id"], "inst": i["inst"], "t": [0.0, 0.0, 0.6],
                      "R": [[2, 0, 0], [0, 2, 0], [0, 0, 2]] if i["inst"] == 0 else [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
                      "size": [0.1, -0.1, 0.1] if i["inst"] == 1 else [0.1, 0.1, 0.1]}
                     for i in req["instances"]]
            print(json.dumps({"predictions": preds}), flush=True)
    """))
    method = make_method("command", cmd=f"{sys.executable} {script}", timeout_s=30)
    preds = run_method(BopDataset(dataset), method, tmp_path / "skewed.json")
    assert len(preds) == 1  # image 0 has insts 0, 1, 2 (only 2 is sane); images 1 and 2: inst 0 / 1 dropped
    reasons = [f["reason"] for f in method.failures]
    assert sum("not orthonormal" in r for r in reasons) == 3 and sum("size must be" in r for r in reasons) == 2
