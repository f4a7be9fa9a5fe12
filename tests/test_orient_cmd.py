"""``ingest --orient-cmd``: an external up/forward proposer over JSON lines (a fixture
script here, in place of an Orient-Anything-style network)."""
from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np
import pytest
import trimesh
from asset_fixtures import glb_bytes, l_shape, similarity, textured

from pipeline.assets.catalog import Catalog
from pipeline.commands import ingest as ingest_cmd
from pipeline.core.errors import PoseforgeError
from pipeline.core.io_utils import read_json
from pipeline.core.subprocess_jsonl import JsonLinesProcess

#: The proposer: logs every request (with its pid and what it found at model_path) to
#: LOG, prints a log line of its own, and answers up = the proposal's +x, forward = its
#: +y; "error" for sources whose name contains "err"; exits on a source named "*crash*".
PROPOSER = r'''
import json, os, sys
import trimesh
log = open(sys.argv[1], "a")
print("proposer: loading weights", flush=True)
for line in sys.stdin:
    req = json.loads(line)
    if req["type"] == "end":
        log.write(json.dumps({"end": True, "pid": os.getpid()}) + "\n"); log.flush()
        break
    m = trimesh.load(req["model_path"], force="mesh")
    views = {}
    for v in req["views"]:  # what a vision model sees, and where the model projects in it
        import numpy as np
        from PIL import Image
        img = np.asarray(Image.open(v["path"]).convert("RGB")).astype(int)
        grey = (img[..., 0] == img[..., 1]) & (img[..., 1] == img[..., 2]) & (img[..., 0] > 40)
        ys, xs = np.nonzero(grey)
        T = np.linalg.inv(np.array(v["T_world_cam"]))
        p = m.vertices @ T[:3, :3].T + T[:3, 3]
        uv = p[:, :2] / p[:, 2:] @ np.array(v["K"])[:2, :2].T + np.array(v["K"])[:2, 2]
        views[v["name"]] = {"shape": list(img.shape), "silhouette": [int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max())],
                            "projected": [float(uv[:, 0].min()), float(uv[:, 1].min()), float(uv[:, 0].max()), float(uv[:, 1].max())]}
    log.write(json.dumps({"pid": os.getpid(), "req": req, "extents": list(m.extents), "views": views,
                          "centre": list(m.bounds.mean(axis=0))}) + "\n"); log.flush()
    name = os.path.basename(req["source_path"])
    if "crash" in name:
        sys.exit(3)
    if "err" in name:
        print(json.dumps({"error": "cannot see it"}), flush=True)
    else:
        print(json.dumps({"up": [2.0, 0.0, 0.0], "forward": [0.3, 1.0, 0.0], "confidence": 0.8}), flush=True)
'''


def _cli(argv) -> int:
    parser = argparse.ArgumentParser()
    ingest_cmd.add_parser(parser.add_subparsers())
    args = parser.parse_args(["ingest", *argv])
    return args.func(args)


@pytest.fixture()
def setup(tmp_path):
    script = tmp_path / "proposer.py"
    script.write_text(PROPOSER)
    src = tmp_path / "src"
    src.mkdir()
    shape = textured(l_shape())
    shape.apply_transform(similarity(((1, 2, 3), 0.7), 1.0, (0.3, -0.2, 0.5)))
    for name in ("a.glb", "b.glb", "c_err.glb"):
        moved = shape.copy()
        moved.apply_transform(similarity(((0, 1, 0), 0.1 * len(name) + ord(name[0])), 1.0, (0, 0, 0)))
        (src / name).write_bytes(glb_bytes(moved))
    log = tmp_path / "requests.jsonl"
    cmd = f"{sys.executable} {script} {log}"
    return src, cmd, log


def test_orient_cmd_reframes_models_in_one_long_lived_process(tmp_path, setup, capsys):
    src, cmd, log = setup
    assert _cli([str(src), "--catalog", str(tmp_path / "geo"), "-q"]) == 0
    assert _cli([str(src), "--catalog", str(tmp_path / "cat"), "--orient-cmd", cmd, "-q"]) == 0
    geo, cat = Catalog.load(tmp_path / "geo"), Catalog.load(tmp_path / "cat")
    entries = [json.loads(line) for line in log.read_text().splitlines()]
    requests = [e for e in entries if "req" in e]
    assert len(requests) == 3 and entries[-1].get("end")
    assert len({e["pid"] for e in entries}) == 1  # one process for the whole batch (workers default to 1)
    for e in requests:
        req = e["req"]
        assert req["type"] == "model" and req["frame"].startswith("+x forward, +y up")
        # rendered views of the model it is shown: the silhouettes are where its vertices project
        assert [v["name"] for v in req["views"]] == ["front", "side", "top"]
        for name, seen in e["views"].items():
            assert seen["shape"] == [256, 256, 3]
            assert np.allclose(seen["silhouette"], seen["projected"], atol=1.0), (name, seen)
        x0, y0, x1, y1 = e["views"]["front"]["silhouette"]  # from +x: z across, y up (nearly orthographic)
        assert (x1 - x0) / (y1 - y0) == pytest.approx(e["extents"][2] / e["extents"][1], rel=0.08)
        assert 0.0 <= req["proposal"]["up_confidence"] <= 1.0
        # the model it was shown: the geometric proposal's frame, in metres, box-centred
        g = geo.get(req["id"])
        assert np.allclose(sorted(e["extents"]), sorted(g.size), atol=1e-6) and np.allclose(e["centre"], 0, atol=1e-6)
    assert "[orient-cmd] proposer: loading weights" in capsys.readouterr().err  # its logging, not parsed
    for rec in cat:
        g = geo.get(rec.id)
        o = rec.orientation
        if "err" in rec.source_path:
            assert o["up_source"] != "orient-cmd" and np.allclose(rec.T, g.T)
            assert any(w.startswith("orient-cmd: it answered error: cannot see it") for w in rec.warnings)
            continue
        assert o["up_source"] == "orient-cmd" and o["forward_source"] == "orient-cmd"
        assert o["up_confidence"] == pytest.approx(0.8) and o["forward_sign_guess"] is False
        # new up = old +x, new forward = old +y (made perpendicular), new side = old -z
        R_rel = rec.T[:3, :3] @ np.linalg.inv(g.T[:3, :3])
        assert np.allclose(R_rel, [[0, 1, 0], [1, 0, 0], [0, 0, -1]], atol=1e-9)
        assert np.allclose(rec.size, [g.size[1], g.size[0], g.size[2]], atol=1e-9)
        model = trimesh.load(str(tmp_path / "cat" / rec.files["glb"]), force="mesh")
        assert np.allclose(model.bounds.mean(axis=0), 0.0, atol=1e-6)  # re-centred on the box
        assert np.allclose(model.extents, rec.size, atol=1e-6)


def test_a_proposer_that_dies_fails_its_model_and_names_the_command(tmp_path, setup):
    src, cmd, log = setup
    (src / "b2_crash.glb").write_bytes(glb_bytes(textured(trimesh.creation.box((0.1, 0.2, 0.3)))))
    assert _cli([str(src), "--catalog", str(tmp_path / "cat"), "--orient-cmd", cmd, "-q"]) == 0
    failures = read_json(tmp_path / "cat" / "failures.json")
    (crash,) = failures
    assert "b2_crash" in crash["file"] and "orientation proposer exited (code 3) before answering" in crash["reason"]
    assert f"(--orient-cmd '{cmd}')" in crash["reason"]
    # the other models are in: the one after the crash was served by a fresh proposer
    cat = Catalog.load(tmp_path / "cat")
    assert sorted(os.path.basename(r.source_path) for r in cat) == ["a.glb", "b.glb", "c_err.glb"]
    pids = [json.loads(line)["pid"] for line in log.read_text().splitlines()]
    assert len(set(pids)) == 2


def test_jsonl_process_errors_name_the_command(tmp_path):
    with pytest.raises(PoseforgeError, match="cannot start"):
        JsonLinesProcess([str(tmp_path / "nope")]).start()
    silent = JsonLinesProcess([sys.executable, "-c", "import time; time.sleep(30)"], timeout_s=0.5).start()
    with pytest.raises(PoseforgeError, match="gave no answer within 0 s") as err:
        silent.ask({"type": "x"})
    assert "time.sleep" in str(err.value)
    silent.close(wait_s=0.1)
    assert silent.proc.poll() is not None
