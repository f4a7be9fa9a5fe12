"""Procedural material presets: the params schema the executor builds node trees from."""
import numpy as np
import pytest

from pipeline.core.errors import InputError
from pipeline.planning import materials as M
from pipeline.scene.scene_spec import SceneSpec


def test_every_preset_draws_exactly_its_schema_within_the_ranges():
    assert set(M.PRESET_NAMES) >= {"wood", "metal", "fabric", "tiles", "concrete", "marble", "plastic", "paper"}
    rng = np.random.default_rng(0)
    for preset in M.PRESET_NAMES:
        for _ in range(20):
            p = M.sample_params(preset, rng)
            assert tuple(sorted(p)) == M.SCHEMA[preset]
            M.check_params(preset, p)
            for key, value in p.items():
                if key in ("color_a", "color_b"):
                    assert len(value) == 3 and all(0.0 <= c <= 1.0 for c in value)
                elif key == "offset":
                    assert len(value) == 3
                else:
                    lo, hi = M.param_range(preset, key)
                    assert lo <= value <= hi, (preset, key, value)
    # A few physical facts the recipes rely on.
    assert M.param_range("metal", "metallic")[0] >= 0.9
    assert M.param_range("wood", "metallic") == (0.0, 0.0)
    assert M.param_range("tiles", "grout_width")[1] < M.param_range("tiles", "tile_size")[0]


def test_draws_are_deterministic_and_cover_the_presets():
    a = [M.sample_material(np.random.default_rng(s)) for s in range(200)]
    b = [M.sample_material(np.random.default_rng(s)) for s in range(200)]
    assert [(m.preset, m.params) for m in a] == [(m.preset, m.params) for m in b]
    assert {m.preset for m in a} == set(M.PRESET_NAMES)
    only = {M.sample_material(np.random.default_rng(s), ["tiles", "wood"]).preset for s in range(50)}
    assert only == {"tiles", "wood"}


def test_check_params_names_the_problem():
    p = M.sample_params("wood", np.random.default_rng(1))
    with pytest.raises(InputError, match="missing.*ring_scale"):
        M.check_params("wood", {k: v for k, v in p.items() if k != "ring_scale"})
    with pytest.raises(InputError, match="unexpected.*bogus"):
        M.check_params("wood", {**p, "bogus": 1.0})
    with pytest.raises(InputError, match="color_a"):
        M.check_params("wood", {**p, "color_a": [1.0, 0.0]})
    with pytest.raises(InputError, match="unknown material preset"):
        M.sample_params("velvet", np.random.default_rng(0))


def test_hsv_to_linear_rgb_removes_the_srgb_curve():
    # sRGB 0.5 is linear 0.21404; pure red stays (1, 0, 0).
    np.testing.assert_allclose(M.hsv_to_linear_rgb(0.0, 0.0, 0.5), [0.21404] * 3, atol=1e-5)
    np.testing.assert_allclose(M.hsv_to_linear_rgb(0.0, 1.0, 1.0), [1.0, 0.0, 0.0], atol=1e-12)


def test_materials_survive_a_scene_spec_round_trip():
    mat = M.sample_material(np.random.default_rng(4))
    d = {"spec_version": 1, "frame": {"split": "test", "scene_id": 1, "im_id": 0},
         "camera": {"K": np.eye(3).tolist(), "width": 4, "height": 4, "T_world_cam": np.eye(4).tolist()},
         "objects": [], "lights": []}
    d["support"] = {"size": [1, 0.02, 1], "height": 0.0, "material": {"kind": mat.kind, "preset": mat.preset,
                                                                        "params": mat.params}}
    back = SceneSpec.from_dict(d)
    assert back.support.material.params == mat.params
    M.check_params(back.support.material.preset, back.support.material.params)
