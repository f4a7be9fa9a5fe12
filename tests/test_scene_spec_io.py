"""Scene specs and raw frames survive a round trip; malformed input is named."""
import json

import numpy as np
import pytest

from pipeline.core.errors import InputError
from pipeline.geometry.spec_geometry import primitive_mesh, raycast_scene_for_spec
from pipeline.scene.raw_frame import RawFrame, is_complete, read_raw_frame, write_raw_frame
from pipeline.scene.scene_spec import (
    CameraSpec,
    LightSpec,
    MaterialSpec,
    ObjectSpec,
    SceneSpec,
    SurfaceSpec,
)


def make_spec():
    return SceneSpec(
        frame={"split": "test", "scene_id": 3, "im_id": 12},
        camera=CameraSpec(K=[[100, 0, 31.5], [0, 100, 23.5], [0, 0, 1]], width=64, height=48,
                          T_world_cam=[[1, 0, 0, 0], [0, -1, 0, 0.0], [0, 0, -1, 1.0], [0, 0, 0, 1]]),
        objects=[ObjectSpec(instance_id=1, role="target", source="primitive", shape="cylinder", size=[0.1, 0.2, 0.1],
                            T_world_object=np.eye(4).tolist(), material=MaterialSpec("principled", params={"base_color": [1, 0, 0]}))],
        lights=[LightSpec(kind="point", T_world_light=np.eye(4).tolist(), power=50.0)],
        support=SurfaceSpec(size=[1.0, 0.05, 1.0], height=-0.1),
    )


def test_spec_round_trip_through_json():
    spec = make_spec()
    text = json.dumps(spec.to_dict())
    back = SceneSpec.from_dict(json.loads(text))
    assert back.to_dict() == spec.to_dict()
    assert back.key == "test/000003/000012"
    assert back.targets[0].shape == "cylinder"


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d.update(spec_version=99), "version"),
    (lambda d: d["objects"][0].update(instance_id=0), "instance ids"),
    (lambda d: d["camera"].update(K=[[1, 0], [0, 1]]), "camera.K"),
    (lambda d: d.update(passes=["rgb", "nope"]), "unknown pass"),
    (lambda d: d["objects"][0].update(shape="torus"), "primitive"),
])
def test_malformed_specs_are_rejected_with_the_field_named(mutate, message):
    d = make_spec().to_dict()
    mutate(d)
    with pytest.raises(InputError, match=message):
        SceneSpec.from_dict(d)


def test_spec_geometry_places_primitives_and_support():
    spec = make_spec()
    scene = raycast_scene_for_spec(spec)
    cam = np.asarray(spec.camera.T_world_cam)
    res = scene.render(np.asarray(spec.camera.K), cam, 64, 48)
    assert (res.instance == 1).any()
    # The camera sits at (0, 0, 1) looking along world -z (image down = world -y), so the
    # image centre sees the cylinder's side at z = 0.05 (64-gon: within 0.3 mm).
    centre = res.depth[23:25, 31:33]
    np.testing.assert_allclose(centre, 0.95, atol=1e-3)
    m = primitive_mesh("box", (0.1, 0.2, 0.3))
    np.testing.assert_allclose(m.extents, (0.1, 0.2, 0.3))


def test_raw_frame_round_trip_and_completion_marker(tmp_path):
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 2.0, size=(48, 64)).astype(np.float32)
    depth[:5] = 0
    inst = np.where(depth > 1.0, 2, 0).astype(np.int32)
    frame = RawFrame(rgb=rng.integers(0, 255, (48, 64, 3), dtype=np.uint8), depth=depth, instance=inst,
                     amodal={2: inst > 0}, meta={"render_s": 1.0})
    d = tmp_path / "frame"
    write_raw_frame(d, frame, spec=make_spec().to_dict())
    assert is_complete(d)
    back = read_raw_frame(d)
    np.testing.assert_array_equal(back.depth, depth)
    np.testing.assert_array_equal(back.instance, inst)
    np.testing.assert_array_equal(back.rgb, frame.rgb)
    np.testing.assert_array_equal(back.amodal[2], inst > 0)
    (d / "meta.json").unlink()
    with pytest.raises(InputError, match="incomplete"):
        read_raw_frame(d)


def test_dark_16_bit_ir_images_keep_their_scale(tmp_path):
    dark = np.full((12, 16), 100.0 / 65535.0)  # every value below 256 in 16-bit units
    frame = RawFrame(rgb=None, depth=np.ones((12, 16), np.float32), instance=np.zeros((12, 16), np.int32),
                     ir_left=dark, ir_right=dark * 2, meta={})
    write_raw_frame(tmp_path / "f", frame)
    back = read_raw_frame(tmp_path / "f")
    np.testing.assert_allclose(back.ir_left, dark, atol=1e-7)
    np.testing.assert_allclose(back.ir_right, dark * 2, atol=1e-7)
