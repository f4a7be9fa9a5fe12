"""The registry pattern (depth models, job backends) and the BOP field schema."""
from __future__ import annotations

import numpy as np
import pytest

from pipeline.bop import schema
from pipeline.core.errors import InputError
from pipeline.core.registry import Registry
from pipeline.jobs import BACKENDS, Backend, LocalBackend, RayBackend, make_backend
from pipeline.sensors import DEPTH_MODELS, DepthModel, IdealDepth, get_depth_model


def test_registry_loads_lazily_and_names_unknown_entries():
    reg: Registry = Registry("widget")
    reg.register("json", "json:dumps", "stdlib encoder")
    reg.register("abs", abs)
    assert list(reg) == ["json", "abs"] and reg.names() == ("json", "abs") and len(reg) == 2
    assert "json" in reg and "yaml" not in reg and reg["json"].summary == "stdlib encoder"
    import json

    assert reg.load("json") is json.dumps and reg.load("abs") is abs
    with pytest.raises(InputError, match=r"unknown widget 'yaml' \(known: json, abs\)"):
        reg.load("yaml")
    with pytest.raises(ValueError, match="registered twice"):
        reg.register("abs", abs)
    with pytest.raises(ValueError, match="not 'module:attr'"):
        reg.register("bad", "json.dumps")


def test_depth_models_follow_the_protocol():
    assert DEPTH_MODELS.names() == ("ideal", "parametric", "active-stereo")
    for name in DEPTH_MODELS:
        model = get_depth_model(name)
        assert isinstance(model, DepthModel) and model.name == name
    assert get_depth_model("active-stereo").needs_passes == ("ir",)
    # ideal: quantized to 1 mm, profile ignored (as before the registry)
    ideal = get_depth_model("ideal", profile={"not": "read"})
    assert type(ideal) is IdealDepth

    class Frame:
        depth = np.array([[0.0, 1.23449, 0.5006]], dtype=np.float32)

    out = ideal.simulate(Frame(), None, np.random.default_rng(0))
    assert out.dtype == np.float32 and np.allclose(out, [[0.0, 1.234, 0.501]], atol=1e-6)
    with pytest.raises(InputError, match=r"unknown depth model 'lidar' \(known: ideal, parametric, active-stereo\)"):
        get_depth_model("lidar")


def test_backends_follow_the_protocol():
    assert BACKENDS.names() == ("local", "ray")
    assert BACKENDS.load("local") is LocalBackend and BACKENDS.load("ray") is RayBackend
    local = make_backend("local", 3, None, None)
    assert isinstance(local, Backend) and local.workers == 3
    with pytest.raises(InputError, match=r"unknown backend 'slurm' \(known: local, ray\)"):
        make_backend("slurm", 1, None, None)


def test_pose_methods_use_the_same_registry():
    from pipeline.adapters import (
        REGISTRY,
        MethodEntry,
        PoseMethod,
        make_method,
        method_entry,
        register,
    )
    from pipeline.core.registry import EntryRegistry

    assert isinstance(REGISTRY, EntryRegistry) and REGISTRY.kind == "method adapter"
    assert REGISTRY.names()[:2] == ("command", "depth-box")
    assert all(isinstance(e, MethodEntry) and e.modes for e in REGISTRY.values())
    assert method_entry("model-icp").modes == ("model-based", "generated-model")
    assert isinstance(make_method("depth-box"), PoseMethod)
    with pytest.raises(InputError, match=r"unknown method adapter 'nope' \(known: command, depth-box, "):
        method_entry("nope")
    with pytest.raises(ValueError, match="registered twice"):
        register(MethodEntry("depth-box", "pipeline.adapters.depth_box:DepthBox", modes=("category-level",)))
    with pytest.raises(ValueError, match="unknown query modes"):
        register(MethodEntry("other", "pipeline.adapters.depth_box:DepthBox", modes=("telepathy",)))
    assert "other" not in REGISTRY


def test_schema_builders_write_the_fields_the_schema_names():
    K = np.array([[500.0, 0, 319.5], [0, 510.0, 239.5], [0, 0, 1]])
    cam = schema.camera_entry(K, 640, 480, 0.1)
    assert tuple(cam) == schema.CAMERA.names and schema.CAMERA.problems(cam) == []
    assert (cam["fx"], cam["fy"], cam["cx"], cam["cy"]) == (500.0, 510.0, 319.5, 239.5)
    R = np.eye(3)
    entry = schema.scene_camera_entry(K, 0.1, R, [1.0, -2.0, 300.0])
    assert tuple(entry) == schema.SCENE_CAMERA.names and schema.SCENE_CAMERA.problems(entry) == []
    assert np.array_equal(schema.camera_K(entry), K)
    R_back, t_back, obj_id = schema.parse_scene_gt_entry({"cam_R_m2c": R.ravel().tolist(),
                                                         "cam_t_m2c": [1, 2, 3], "obj_id": 7})
    assert np.array_equal(R_back, R) and t_back.tolist() == [1.0, 2.0, 3.0] and obj_id == 7


def test_schema_problems_name_missing_and_mistyped_fields():
    good = {"bbox_obj": [0, 0, 4, 5], "bbox_visib": [1, 1, 2, 2], "px_count_all": 20, "px_count_valid": 18,
            "px_count_visib": 4, "visib_fract": 0.2}
    assert schema.SCENE_GT_INFO.problems(good) == []
    bad = dict(good, bbox_obj=[0, 0, 4], px_count_all=True, visib_fract=float("nan"))
    del bad["px_count_valid"]
    assert schema.SCENE_GT_INFO.problems(bad) == [
        "bbox_obj must be a list of 4 ints", "px_count_all must be int, got True", "missing field 'px_count_valid'",
        "visib_fract must be num, got nan"]
    assert schema.SCENE_GT_INFO.problems([1, 2]) == ["expected an object, got list"]
    # optional DR fields: absent is fine, present must be typed
    side = {"obj_id": 1, "catalog_id": "a", "category": None, "symmetry": "none", "size": [0.1, 0.2, 0.3],
            "occlusion_level": 0.0, "visib_fract_measured": 0.5, "shape_points_file": "models/x.npy"}
    assert schema.SIDECAR.problems(side) == []
    assert schema.SIDECAR.problems(dict(side, variant="2")) == ["variant must be int, got '2'"]


def test_sidecar_builder_writes_the_schema_fields_in_order():
    entry = schema.sidecar_entry(3, "mug-1", None, "y-cylinder", (0.1, 0.12, 0.1), 0.25, 0.61, "models/s/obj_000003.npy")
    assert tuple(entry) == tuple(f.name for f in schema.SIDECAR.fields if f.required)
    assert schema.SIDECAR.problems(entry) == [] and entry["size"] == [0.1, 0.12, 0.1]
