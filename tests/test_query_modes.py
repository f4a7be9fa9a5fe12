"""Query modes: each setting gives a method what it says and nothing more, anchors and
pairs follow their documented rules, the command adapter is driven through the CLI in
every mode, and the generator command runs once per object with a cache."""
import json
import sys

import numpy as np
import pytest
from baseline_fixtures import small_benchmark

from pipeline.adapters import iter_pair_queries, iter_queries, make_method, resolve_mode
from pipeline.bop.reader import BopDataset
from pipeline.cli import main
from pipeline.core.errors import InputError
from pipeline.evaluation.predictions import read_pairs_file, read_prediction_file
from pipeline.evaluation.references import anchor_views, camera_direction, canonical_pairs

FAKE_METHOD = f"{sys.executable} tests/fake_method.py"
FAKE_GENERATOR = f"{sys.executable} tests/fake_generator.py"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return small_benchmark(tmp_path_factory)


def test_anchor_and_pair_rules(dataset):
    ds = BopDataset(dataset)
    anchors = anchor_views(ds)
    assert sorted(anchors) == [(1, 1), (2, 2), (3, 3)]  # one scene per object
    for a in anchors.values():
        # im_id = view × 4 + level: the first canonical view, fully visible
        assert (a.im_id, a.inst) == (0, 0)
        assert ds.gt(a.scene_id, 0)[0].extra["occlusion_level"] == 0.0
    pairs = canonical_pairs(ds)
    assert pairs == [(1, 1, 0, 4), (2, 2, 0, 4), (3, 3, 0, 4)]  # view 1 at full visibility, per object
    assert canonical_pairs(BopDataset(dataset)) == pairs  # a pure function of the files
    for scene_id, obj_id, ref, query in pairs:
        d_r = camera_direction(ds.gt(scene_id, ref)[0])
        d_q = camera_direction(ds.gt(scene_id, query)[0])
        assert np.degrees(np.arccos(np.clip(d_r @ d_q, -1, 1))) > 1.0


def test_anchor_falls_back_to_the_nearest_fully_visible_view(dataset, tmp_path):
    """With the first view occluded in every image, the anchor is the fully visible image
    whose camera direction is nearest the first image's."""
    import shutil

    copy = tmp_path / "ds"
    shutil.copytree(dataset, copy)
    side = copy / "test" / "000001" / "scene_objaversepose.json"
    data = json.loads(side.read_text())
    data["0"][0]["occlusion_level"] = 0.5  # image 0 no longer fully visible
    side.write_text(json.dumps(data))
    ds = BopDataset(copy)
    a = anchor_views(ds)[(1, 1)]
    assert a.im_id == 4  # the only other fully visible image of object 1
    assert (1, 1, 4, 0) not in canonical_pairs(ds)  # image 0 is no pair candidate now


def test_each_mode_gives_what_it_says_and_nothing_more(dataset):
    ds = BopDataset(dataset)
    cat = list(iter_queries(ds, mode="category-level"))
    assert len(cat) == 24 and all("category" in i and "model_path" not in i for q in cat for i in q.instances)
    model = list(iter_queries(ds, mode="model-based"))
    inst = model[0].instances[0]
    assert inst["model_path"].endswith("models/obj_000001.ply") and "category" not in inst and "anchor" not in inst
    ref = list(iter_queries(ds, mode="reference-based"))
    assert len(ref) == 21  # the three anchor images are not asked
    assert all((q.scene_id, q.im_id) != (s, 0) for q in ref for s in (1, 2, 3))
    a = ref[0].instances[0]["anchor"]
    g = ds.gt(1, 0)[0]
    np.testing.assert_allclose(a["R"], g.R)
    np.testing.assert_allclose(a["t"], g.t / 1000.0)  # metres
    assert set(ref[0].instances[0]) == {"obj_id", "inst", "mask_visib_path", "bbox_visib", "anchor"}
    for q in ref:  # serializable, and no ground truth travels
        text = json.dumps(q.to_request())
        assert "cam_R_m2c" not in text and "category" not in text and "model_path" not in text
    gen = list(iter_queries(ds, mode="generated-model", generated_models={(1, 1): "g1.ply", (3, 3): "g3.ply"}))
    objs = {i["obj_id"] for q in gen for i in q.instances}
    assert objs == {1, 3}  # the object without a generated model is not asked
    assert all(i["generated_model_path"] == f"g{i['obj_id']}.ply" for q in gen for i in q.instances)
    pairs = iter_pair_queries(ds)
    assert [p.key for p in pairs] == [(s, o, r, q) for s, o, r, q in canonical_pairs(ds)]
    assert "R" not in pairs[0].to_request()["ref"] and "t" not in pairs[0].to_request()["query"]
    with pytest.raises(InputError, match="no image queries"):
        next(iter_queries(ds, mode="relative-rotation"))


def test_registry_modes_and_protocol_conformance():
    with pytest.raises(InputError, match="does not run in query mode 'category-level'"):
        resolve_mode("model-icp", "category-level")
    assert resolve_mode("depth-icp-relative", None) == "relative-rotation"
    from pipeline.adapters import PoseMethod, RelativeRotationMethod

    assert isinstance(make_method("depth-box"), PoseMethod)
    assert isinstance(make_method("depth-icp-relative"), RelativeRotationMethod)
    with pytest.raises(InputError, match="unknown method adapter"):
        make_method("foundationpose")


@pytest.mark.parametrize("mode", ["category-level", "model-based", "reference-based", "relative-rotation"])
def test_command_adapter_through_the_cli_in_every_mode(dataset, tmp_path, capsys, mode):
    out = tmp_path / "fake.json"
    rc = main(["predict", "--dataset", str(dataset), "--method", "command", "--mode", mode, "--cmd", FAKE_METHOD,
               "--name", "fake", "--out", str(out)])
    cap = capsys.readouterr()
    assert rc == 0 and "failed" not in cap.out, cap.err  # the fake method refuses requests that carry too much
    if mode == "relative-rotation":
        pairs, meta = read_pairs_file(out)
        assert meta == {"method": "fake", "pair_list": "canonical"} and len(pairs) == 3
        np.testing.assert_allclose(pairs[0].R, np.eye(3))
        return
    preds, meta = read_prediction_file(out)
    assert meta == {"method": "fake", "query_mode": mode}
    assert len(preds) == (21 if mode == "reference-based" else 24)
    p = preds[0]
    ds = BopDataset(dataset)
    g = ds.gt(p.scene_id, p.im_id)[p.inst]
    radius_m = ds.model_info(p.obj_id)["diameter"] / 2000.0
    assert np.linalg.norm(p.t - g.t / 1000.0) < radius_m  # centroid of the visible depth: on the object
    assert p.time >= 0


def test_generator_runs_once_per_object_caches_and_survives_a_failure(dataset, tmp_path, capsys):
    out, cache = tmp_path / "gen.json", tmp_path / "cache"
    argv = ["predict", "--dataset", str(dataset), "--method", "command", "--cmd", FAKE_METHOD, "--out", str(out),
            "--generator-cmd", f"{FAKE_GENERATOR} --fail 2", "--generator-cache", str(cache)]
    assert main(argv) == 0
    cap = capsys.readouterr()
    assert "generated models: 2 ready" in cap.out and "1 failed" in cap.out
    assert "obj_id 2: " in cap.err and "code 1" in cap.err
    preds, meta = read_prediction_file(out)
    assert meta["query_mode"] == "generated-model" and {p.obj_id for p in preds} == {1, 3}
    import trimesh

    mesh = trimesh.load(cache / "000001_000001" / "normalized.ply", force="mesh")
    radius = np.linalg.norm(mesh.vertices - (mesh.bounds[0] + mesh.bounds[1]) / 2, axis=1).max()
    assert radius == pytest.approx(1.0, abs=1e-6)  # unit sphere, whatever the generator's scale
    stamp = (cache / "000001_000001" / "meta.json").stat().st_mtime_ns
    assert main(argv) == 0  # re-run: cached objects are reused, the failed one is tried again
    assert (cache / "000001_000001" / "meta.json").stat().st_mtime_ns == stamp
    assert "1 failed" in capsys.readouterr().out
    rc = main(["predict", "--dataset", str(dataset), "--method", "model-icp", "--mode", "generated-model",
               "--out", str(tmp_path / "x.json")])
    assert rc != 0 and "--generator-cmd goes with --mode generated-model" in capsys.readouterr().err


def test_a_broken_image_costs_that_image_only(dataset, tmp_path):
    """A corrupt mask makes depth-box fail on its image; the run goes on, names the
    failure, and a re-run asks for that image again."""
    import shutil

    from pipeline.adapters import run_method

    copy = tmp_path / "ds"
    shutil.copytree(dataset, copy)
    (copy / "test" / "000002" / "mask_visib" / "000001_000000.png").write_bytes(b"not a png")
    method = make_method("depth-box")
    preds = run_method(BopDataset(copy), method, tmp_path / "box.json", mode="category-level")
    assert len(preds) == 23 and (2, 1) not in {(p.scene_id, p.im_id) for p in preds}
    assert len(method.failures) == 1 and "000001_000000.png" in method.failures[0]["reason"]
    assert method.failures[0]["scene_id"] == 2 and method.failures[0]["im_id"] == 1
