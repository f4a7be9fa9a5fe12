"""Masks and visibility come from ground truth: a dataset rendered with the parametric
or the active-stereo D415 model has exactly the ideal model's masks, GT depth, poses and
visibility; only the sensor depth (``depth/``) and ``px_count_valid`` differ."""
from __future__ import annotations

import json

import numpy as np
import pytest
from benchmark_fixtures import make_catalog
from PIL import Image
from test_render_command import ARGS, run_cli

pytestmark = pytest.mark.blender
ONE_OBJECT = ["--visibility", "1,0.5", "--views", "1"]


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    catalog = make_catalog(tmp_path_factory.mktemp("catalog"), names=("crate",)).root
    out = {}
    for model in ("ideal", "parametric", "active-stereo"):
        d = tmp_path_factory.mktemp(model)
        assert run_cli(["render", "benchmark", "--catalog", str(catalog), "--out", str(d), *ARGS, *ONE_OBJECT,
                        "--depth", model]) == 0
        out[model] = d
    return out


def _scene(d):
    return d / "test" / "000001"


def _png(p):
    return np.asarray(Image.open(p))


def test_ground_truth_is_the_same_whatever_the_depth_model(datasets):
    ideal = _scene(datasets["ideal"])
    masks = sorted(p.relative_to(ideal) for p in ideal.glob("mask*/*.png"))
    assert len(masks) == 4  # 2 images x (mask + mask_visib)
    info_ideal = json.loads((ideal / "scene_gt_info.json").read_text())
    for model in ("parametric", "active-stereo"):
        other = _scene(datasets[model])
        for rel in masks:
            np.testing.assert_array_equal(_png(other / rel), _png(ideal / rel), err_msg=f"{model}: {rel}")
        for rel in sorted(p.relative_to(ideal) for p in ideal.glob("depth_gt/*.png")):
            np.testing.assert_array_equal(_png(other / rel), _png(ideal / rel))
        assert (other / "scene_gt.json").read_text() == (ideal / "scene_gt.json").read_text()
        info = json.loads((other / "scene_gt_info.json").read_text())
        for im, insts in info_ideal.items():
            for a, b in zip(insts, info[im]):
                assert {k: v for k, v in a.items() if k != "px_count_valid"} == \
                       {k: v for k, v in b.items() if k != "px_count_valid"}
                assert b["px_count_valid"] <= a["px_count_valid"]


def test_sensor_depth_is_the_models_own_and_close_to_ground_truth(datasets):
    gt = _png(_scene(datasets["ideal"]) / "depth_gt" / "000000.png").astype(np.float64) * 0.1  # mm
    for model in ("parametric", "active-stereo"):
        depth = _png(_scene(datasets[model]) / "depth" / "000000.png").astype(np.float64) * 0.1
        valid = (depth > 0) & (gt > 0)
        assert valid.mean() > 0.5, model
        assert not np.array_equal(depth, gt), model  # noise and quantization, not a copy
        err = np.abs(depth[valid] - gt[valid])
        assert np.median(err) < 0.01 * np.median(gt[valid]), (model, np.median(err))
