"""The BOP field schema (pipeline.bop.schema): every builder writes the schema's fields in
the schema's order (the key order of the written JSON), the typed records read them back,
and the BOP19 targets are counted as BOP defines them."""
import dataclasses
import json

import numpy as np
import pytest

from pipeline.bop import schema
from pipeline.bop.targets import targets_for_scene


def _R(angle=0.3):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_builders_write_the_schema_fields_in_order_and_typed():
    K = np.array([[500.0, 0, 319.5], [0, 501.0, 239.5], [0, 0, 1]])
    built = {
        schema.CAMERA: schema.camera_entry(K, 640, 480, 0.1),
        schema.SCENE_CAMERA: schema.scene_camera_entry(K, 0.1, _R(), [1.0, 2.0, 3.0]),
        schema.SCENE_GT: schema.scene_gt_entry(_R(), np.array([10.0, -20.0, 500.0]), 7),
        schema.SCENE_GT_INFO: schema.gt_info_entry([1, 2, 30, 40], [3, 4, 20, 30], 900, 880, 450, 0.5),
        schema.SIDECAR: schema.sidecar_entry(7, "mug", None, "z:inf", [0.1, 0.2, 0.3], 0.25, 0.5, "models/x.npy"),
        schema.TARGET: schema.target_entry(1, 0, 7, 2),
    }
    for entry_schema, entry in built.items():
        assert tuple(entry) == entry_schema.required_names, entry_schema.file
        assert entry_schema.problems(entry) == [], entry_schema.file
    # values land in the field that names them (not merely in order)
    cam = built[schema.CAMERA]
    assert (cam["fx"], cam["fy"], cam["cx"], cam["cy"], cam["width"], cam["height"]) == (500.0, 501.0, 319.5, 239.5, 640, 480)
    gt = built[schema.SCENE_GT]
    np.testing.assert_allclose(np.reshape(gt["cam_R_m2c"], (3, 3)), _R())
    assert gt["cam_t_m2c"] == [10.0, -20.0, 500.0] and gt["obj_id"] == 7
    info = built[schema.SCENE_GT_INFO]
    assert (info["px_count_all"], info["px_count_valid"], info["px_count_visib"]) == (900, 880, 450)
    assert built[schema.TARGET] == {"scene_id": 1, "im_id": 0, "obj_id": 7, "inst_count": 2}
    side = built[schema.SIDECAR]
    assert side["catalog_id"] == "mug" and side["category"] is None and side["shape_points_file"] == "models/x.npy"


def test_written_json_keeps_the_bop_key_order():
    # the bytes a dataset holds: BOP's field order, numbers as Python floats / ints
    gt = schema.scene_gt_entry(np.eye(3), [0.0, 0.0, 400.0], 3)
    assert json.dumps(gt) == ('{"cam_R_m2c": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], '
                              '"cam_t_m2c": [0.0, 0.0, 400.0], "obj_id": 3}')
    info = schema.gt_info_entry(np.array([1, 2, 3, 4]), [5, 6, 7, 8], np.int64(10), 9, 5, np.float32(0.5))
    assert json.dumps(info) == ('{"bbox_obj": [1, 2, 3, 4], "bbox_visib": [5, 6, 7, 8], "px_count_all": 10, '
                                '"px_count_valid": 9, "px_count_visib": 5, "visib_fract": 0.5}')
    variant = schema.sidecar_variant_fields(3, 2, "hsv")
    assert list(variant) == ["base_obj_id", "variant", "variant_kind"] == list(schema.SIDECAR.optional_names)


def test_typed_records_mirror_the_schema_and_round_trip():
    assert [f.name for f in dataclasses.fields(schema.GtInfo)] == list(schema.SCENE_GT_INFO.names)
    assert [f.name for f in dataclasses.fields(schema.SidecarInstance)] == list(schema.SIDECAR.required_names)
    assert [f.name for f in dataclasses.fields(schema.Target)] == list(schema.TARGET.names)
    entry = schema.gt_info_entry([1, 2, 3, 4], [-1, -1, -1, -1], 12, 12, 0, 0.0)
    info = schema.GtInfo.from_entry(entry)
    assert info.bbox_visib == [-1, -1, -1, -1] and info.px_count_all == 12
    assert info.to_entry() == entry
    t = schema.Target.from_entry({"scene_id": 2, "im_id": 5, "obj_id": 9, "inst_count": 1})
    assert t.to_entry() == {"scene_id": 2, "im_id": 5, "obj_id": 9, "inst_count": 1}
    assert {t, schema.Target(2, 5, 9, 1)} == {t}  # hashable, compared by value
    with pytest.raises(KeyError):
        schema.GtInfo.from_entry({k: v for k, v in entry.items() if k != "visib_fract"})


def test_parsers_read_pose_and_K_in_bop_units():
    R, t, obj_id = schema.parse_scene_gt_entry(schema.scene_gt_entry(_R(0.7), [1.0, 2.0, 3.0], 4))
    np.testing.assert_allclose(R, _R(0.7))
    np.testing.assert_allclose(t, [1.0, 2.0, 3.0])
    assert obj_id == 4 and R.dtype == np.float64
    K = np.array([[300.0, 0, 80.0], [0, 310.0, 60.0], [0, 0, 1]])
    np.testing.assert_array_equal(schema.camera_K(schema.scene_camera_entry(K, 1.0, np.eye(3), np.zeros(3))), K)
    assert schema.visib_fract({}, 1.0) == 1.0 and schema.visib_fract({"visib_fract": 0.25}, 1.0) == 0.25


def test_targets_count_instances_at_least_a_tenth_visible():
    def info(v):
        return schema.gt_info_entry([0, 0, 1, 1], [0, 0, 1, 1], 100, 100, round(100 * v), v)

    gt = {"0": [schema.scene_gt_entry(np.eye(3), [0, 0, 1], o) for o in (1, 2, 1, 1)],
          "1": [schema.scene_gt_entry(np.eye(3), [0, 0, 1], 2)]}
    gt_info = {"0": [info(0.5), info(0.1), info(0.09), info(1.0)], "1": [info(0.0)]}
    # image 0: obj 1 twice (0.5, 1.0; 0.09 is below BOP19's 0.1), obj 2 once (exactly 0.1); image 1: none
    assert targets_for_scene(4, gt, gt_info) == [
        {"scene_id": 4, "im_id": 0, "obj_id": 1, "inst_count": 2}, {"scene_id": 4, "im_id": 0, "obj_id": 2, "inst_count": 1}]
    assert targets_for_scene(4, gt, gt_info, visib_min=0.0)[-1] == {"scene_id": 4, "im_id": 1, "obj_id": 2, "inst_count": 1}
