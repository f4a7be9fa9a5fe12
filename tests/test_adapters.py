"""Method adapters: the noisy oracle's errors are what it injected; external commands
are driven over the JSON-lines protocol and their failures are recorded, not fatal."""
import json
import sys
import textwrap

import numpy as np
import pytest
from test_eval_protocols import build_dataset

from pipeline.adapters import iter_queries, make_method, run_method
from pipeline.bop.reader import BopDataset
from pipeline.core.errors import PoseforgeError
from pipeline.evaluation.predictions import read_predictions
from pipeline.evaluation.run import evaluate_file
from pipeline.metrics import rotation_error


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return BopDataset(build_dataset(tmp_path_factory.mktemp("bop_adapters")))


def test_queries_carry_detections_but_no_pose(dataset):
    queries = list(iter_queries(dataset))
    assert [(q.scene_id, q.im_id) for q in queries] == [(1, 0), (1, 1), (1, 2)]
    req = queries[0].to_request()
    assert len(req["instances"]) == 3 and req["instances"][1]["category"] == "can"
    assert "cam_R_m2c" not in json.dumps(req) and "gt" not in req
    np.testing.assert_allclose(req["K"], dataset.camera_K(1, 0))


def test_exact_oracle_scores_perfectly(dataset, tmp_path):
    out = tmp_path / "oracle.json"
    run_method(dataset, make_method("noisy-oracle", rotation_deg=0, translation_m=0, size_rel=0), out)
    name, res = evaluate_file(dataset, out, protocol="objaversepose")
    assert name == "noisy-oracle"
    summary = res.summary
    assert summary.rotation.mean_rot_err_deg == pytest.approx(0.0, abs=1e-6)
    assert summary.rotation.acc_15deg == pytest.approx(1.0)
    assert summary.iou["all"].iou75 == pytest.approx(1.0)
    assert summary.adds_auc == pytest.approx(1.0, abs=0.005)  # float noise ~1e-19 m misses the 0 grid point


def test_oracle_rotation_noise_is_the_injected_angle(dataset, tmp_path):
    out = tmp_path / "noisy.json"
    preds = run_method(dataset, make_method("noisy-oracle", rotation_deg=10.0, translation_m=0.0, size_rel=0.0, seed=3), out)
    back, _ = read_predictions(out)
    assert len(back) == len(preds) == 6
    box = [p for p in back if p.obj_id == 1]  # no symmetry: the error is the drawn angle itself
    for p in box:
        gt = dataset.gt(p.scene_id, p.im_id)[p.inst]
        drawn = np.degrees(np.pi * (1.0 - p.score))  # the oracle encodes its angle in the score
        assert rotation_error(p.R, gt.R) == pytest.approx(drawn, abs=1e-6)
        np.testing.assert_allclose(p.t, gt.t / 1000.0)
    # Deterministic: the same seed gives the same poses.
    run_method(dataset, make_method("noisy-oracle", rotation_deg=10.0, translation_m=0.0, size_rel=0.0, seed=3), tmp_path / "again.json")
    again, _ = read_predictions(tmp_path / "again.json")
    for a, b in zip(again, back):
        np.testing.assert_array_equal(a.R, b.R)
        np.testing.assert_array_equal(a.t, b.t)


def test_command_adapter_round_trip_and_per_image_errors(dataset, tmp_path):
    script = tmp_path / "method.py"
    script.write_text(textwrap.dedent("""
        import json, sys
        print("loading weights...", flush=True)          # logging on stdout must not confuse the protocol
        for line in sys.stdin:
            req = json.loads(line)
            if req["type"] == "end":
                break
            if req["im_id"] == 2:
                print(json.dumps({"error": "no detection"}), flush=True)
                continue
            preds = [{"obj_id": i["obj_id"], "inst": i["inst"], "R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
                      "t": [0.0, 0.0, 0.5 + 0.1 * i["inst"]], "size": [0.1, 0.1, 0.1], "score": 0.5}
                     for i in req["instances"]]
            print(json.dumps({"predictions": preds}), flush=True)
    """))
    method = make_method("command", cmd=f"{sys.executable} {script}", timeout_s=30, name="identity")
    out = tmp_path / "identity.json"
    preds = run_method(dataset, method, out, method_name="identity")
    assert len(preds) == 5  # images 0 (3 instances) and 1 (2); image 2 answered an error
    assert method.failures == [{"scene_id": 1, "im_id": 2, "reason": "no detection"}]
    back, name = read_predictions(out)
    assert name == "identity"
    np.testing.assert_allclose(back[2].t, [0, 0, 0.7])
    assert all(p.time >= 0 for p in back)


def test_command_that_dies_fails_with_its_name(dataset, tmp_path):
    method = make_method("command", cmd=f"{sys.executable} -c 'import sys; sys.exit(3)'", timeout_s=30)
    with pytest.raises(PoseforgeError, match="exited \\(code 3\\)"):
        run_method(dataset, method, tmp_path / "x.json")
    assert not (tmp_path / "x.json").exists()


def test_command_adapter_drops_non_finite_predictions(dataset, tmp_path):
    script = tmp_path / "nan_method.py"
    script.write_text(textwrap.dedent("""
        import json, sys
        for line in sys.stdin:
            req = json.loads(line)
            if req["type"] == "end":
                break
            preds = [{"obj_id": i["obj_id"], "inst": i["inst"], "R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
                      "t": [float("nan") if i["inst"] == 0 else 0.0, 0.0, 0.6]} for i in req["instances"]]
            print(json.dumps({"predictions": preds}), flush=True)
    """))
    method = make_method("command", cmd=f"{sys.executable} {script}", timeout_s=30)
    out = tmp_path / "nan.json"
    preds = run_method(dataset, method, out)
    assert len(preds) == 3  # 6 instances, the 3 with inst 0 answered NaN
    assert len(method.failures) == 3 and all("non-finite" in f["reason"] for f in method.failures)
    back, _ = read_predictions(out)  # the file stays readable by eval
    assert len(back) == 3


def test_malformed_prediction_fields_name_the_file(tmp_path):
    from pipeline.core.errors import InputError

    base = {"scene_id": 1, "im_id": 0, "obj_id": 1, "R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "t": [0, 0, 1]}
    for bad, message in (({"score": "high"}, "score and time"), ({"shape_points": [[0, 0, 0], [1, 2]]}, "shape_points"),
                         ({"inst": "first"}, "inst")):
        p = tmp_path / "bad.json"
        p.write_text(json.dumps({"predictions": [{**base, **bad}]}))
        with pytest.raises(InputError, match=message) as err:
            read_predictions(p)
        assert str(p) in str(err.value)


def test_an_interrupted_run_resumes_without_asking_the_method_again(dataset, tmp_path):
    out = tmp_path / "resumed.json"

    class Recording:
        """The noisy oracle, recording what it is asked; optionally dies at the n-th image."""
        name = "flaky"

        def __init__(self, die_at=None):
            self.asked, self.die_at = [], die_at
            self.oracle = make_method("noisy-oracle", rotation_deg=3.0, seed=1)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def predict(self, query):
            if len(self.asked) == self.die_at:
                raise KeyboardInterrupt
            self.asked.append((query.scene_id, query.im_id))
            return self.oracle.predict(query)

    first = Recording(die_at=2)
    with pytest.raises(KeyboardInterrupt):
        run_method(dataset, first, out)
    assert not out.exists() and first.asked == [(1, 0), (1, 1)]
    second = Recording()
    preds = run_method(dataset, second, out)
    assert second.asked == [(1, 2)]  # images 0 and 1 came from the progress file
    uninterrupted = run_method(dataset, Recording(), tmp_path / "ref.json")
    assert len(preds) == len(uninterrupted) == 6
    for a, b in zip(preds, uninterrupted):
        np.testing.assert_array_equal(a.R, b.R)
        np.testing.assert_array_equal(a.t, b.t)
    assert not (tmp_path / "resumed.json.progress.jsonl").exists()
