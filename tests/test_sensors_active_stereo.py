"""Active-stereo D415 model: Blender IR renders with the projected pattern, SGM depth
against ground truth, occlusion holes where geometry predicts, scene left as found."""
import numpy as np
import pytest

from pipeline.core.errors import InputError
from pipeline.core.frames import invert_transform, look_at_opencv
from pipeline.scene.raw_frame import RawFrame, read_raw_frame
from pipeline.scene.scene_spec import SceneSpec
from pipeline.sensors import get_depth_model
from pipeline.sensors.pattern import pattern_from_profile

W, H, F = 320, 240, 300.0
K = [[F, 0.0, 159.5], [0.0, F, 119.5], [0.0, 0.0, 1.0]]
Z_WALL, Z_BOX, HALF = 1.0, 0.75, 0.05


def wall_spec_dict(box: bool) -> dict:
    """Camera at the origin looking along -z; a grey wall at 1 m facing it; optionally a
    10 cm cube with its front face at 0.75 m on the optical axis."""
    objects = [{
        "instance_id": 1, "role": "distractor", "source": "primitive", "shape": "box", "size": [6.0, 6.0, 0.02],
        "T_world_object": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, -Z_WALL - 0.01], [0, 0, 0, 1]],
        "material": {"kind": "principled", "params": {"base_color": [0.7, 0.7, 0.7], "roughness": 0.8}},
    }]
    if box:
        objects.append({
            "instance_id": 2, "role": "target", "source": "primitive", "shape": "box", "size": [2 * HALF] * 3,
            "T_world_object": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, -Z_BOX - HALF], [0, 0, 0, 1]],
            "material": {"kind": "principled", "params": {"base_color": [0.6, 0.5, 0.4], "roughness": 0.6}},
        })
    return {
        "spec_version": 1, "frame": {"split": "test", "scene_id": 1, "im_id": int(box)},
        "camera": {"K": K, "width": W, "height": H, "T_world_cam": look_at_opencv((0, 0, 0), (0, 0, -1)).tolist()},
        "objects": objects,
        "lights": [{"kind": "point", "T_world_light": [[1, 0, 0, 0.3], [0, 1, 0, 0.5], [0, 0, 1, 0], [0, 0, 0, 1]],
                    "power": 20.0, "size": 0.05}],
        "world": {"color": [0.2, 0.2, 0.2], "strength": 0.5},
        "render": {"samples": 2, "denoiser": None, "seed": 0, "max_bounces": 2},
        "passes": ["depth", "instance"],
    }


@pytest.fixture(scope="module")
def executor():
    from blender_addon.executor import Executor

    return Executor(threads=2)


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    # The profile's IR intrinsics at half size (the D415's 640x360 mode), 4 samples.
    return get_depth_model("active-stereo", ir_scale=0.5, samples=4,
                           pattern_dir=tmp_path_factory.mktemp("patterns"))


def render(executor, model, box: bool, out):
    spec = SceneSpec.from_dict(wall_spec_dict(box))
    spec.ir = model.ir_spec(spec)
    spec.passes.append("ir")
    executor.execute(spec.to_dict(), out)
    return spec, read_raw_frame(out)


@pytest.fixture(scope="module")
def wall(executor, model, tmp_path_factory):
    return render(executor, model, False, tmp_path_factory.mktemp("wall") / "frame")


@pytest.fixture(scope="module")
def wall_and_box(executor, model, tmp_path_factory):
    return render(executor, model, True, tmp_path_factory.mktemp("box") / "frame")


@pytest.mark.blender
def test_plane_at_1m_within_1_percent(wall, model):
    spec, frame = wall
    assert frame.ir_left.shape == (360, 640) and frame.ir_right.shape == (360, 640)
    depth = model.simulate(frame, spec, np.random.default_rng(0))
    plane = frame.depth > 0
    assert plane.all() and np.allclose(frame.depth, Z_WALL, atol=1e-4)
    valid = depth > 0
    assert valid[plane].mean() >= 0.90
    err = depth[valid].astype(np.float64) - frame.depth[valid]
    assert np.sqrt(np.mean(err ** 2)) < 0.01 * Z_WALL
    assert abs(np.median(err)) < 0.002
    again = model.simulate(frame, spec, np.random.default_rng(0))
    assert np.array_equal(depth, again)


@pytest.mark.blender
def test_projector_pattern_lands_where_geometry_says(wall, model):
    """Each left-IR pixel sees a wall point; projecting it into the projector must find
    the pattern the render shows there (checks pose, axes, flip and scale of the light)."""
    import cv2

    spec, frame = wall
    ir = spec.ir
    Kir = np.asarray(ir.K)
    h, w = frame.ir_left.shape
    vv, uu = np.mgrid[0:h, 0:w].astype(np.float64)
    T_rgb_left = np.asarray(ir.T_cam_left)
    z_left = Z_WALL + T_rgb_left[2, 3]          # wall is fronto-parallel in both frames
    pts = np.stack([(uu - Kir[0, 2]) / Kir[0, 0] * z_left, (vv - Kir[1, 2]) / Kir[1, 1] * z_left,
                    np.full_like(uu, z_left)], axis=-1)
    T_proj_left = invert_transform(np.asarray(ir.T_left_projector))
    p = pts @ T_proj_left[:3, :3].T + T_proj_left[:3, 3]
    Kp = np.asarray(ir.K_projector)
    up = (Kp[0, 0] * p[..., 0] / p[..., 2] + Kp[0, 2]).astype(np.float32)
    vp = (Kp[1, 1] * p[..., 1] / p[..., 2] + Kp[1, 2]).astype(np.float32)
    pattern = pattern_from_profile(model.profile)
    expected = cv2.remap(pattern, up, vp, cv2.INTER_LINEAR)
    rendered = frame.ir_left
    corr = np.corrcoef(expected.ravel(), rendered.ravel())[0, 1]
    shifted = np.corrcoef(np.roll(expected, 2, axis=1).ravel(), rendered.ravel())[0, 1]
    assert corr > 0.6 and shifted < 0.3 * corr, (corr, shifted)


@pytest.mark.blender
def test_holes_in_the_occlusion_shadows(wall_and_box, model):
    spec, frame = wall_and_box
    depth = model.simulate(frame, spec, np.random.default_rng(1))
    p = model.profile
    b_right = p.baseline_m - p.T_left_rgb[0, 3]      # right IR camera: 40 mm right of RGB
    b_left = p.T_left_rgb[0, 3]                      # left IR camera: 15 mm left of RGB
    u_l, u_r = K[0][2] - F * HALF / Z_BOX, K[0][2] + F * HALF / Z_BOX
    w_right = F * b_right * (1 / Z_BOX - 1 / Z_WALL)  # 4 px
    w_left = F * b_left * (1 / Z_BOX - 1 / Z_WALL)    # 1.5 px
    rows = slice(int(K[1][2] - 0.6 * F * HALF / Z_BOX), int(K[1][2] + 0.6 * F * HALF / Z_BOX))
    invalid = depth[rows] == 0
    cols = np.arange(W)
    left_band = (cols > u_l - w_right) & (cols < u_l)
    right_band = (cols > u_r) & (cols < u_r + w_left)
    # SGM fattens the foreground into part of the shadow; most of it stays a hole.
    assert invalid[:, left_band].mean() > 0.6
    assert invalid[:, right_band].mean() > 0.5
    box_inside = (cols > u_l + 3) & (cols < u_r - 3)
    wall_far = (cols < u_l - w_right - 4) | (cols > u_r + w_left + 4)
    assert invalid[:, box_inside].mean() < 0.05
    assert invalid[:, wall_far].mean() < 0.05
    # The wide hole is on the side of the right-hand camera, as the formula predicts.
    near_left = (cols >= u_l - 8) & (cols < u_l)
    near_right = (cols > u_r) & (cols <= u_r + 8)
    assert invalid[:, near_left].sum() > 1.5 * invalid[:, near_right].sum()
    # where it measures the box, it measures the box
    box_depth = depth[rows][:, box_inside]
    assert np.median(np.abs(box_depth[box_depth > 0] - Z_BOX)) < 0.005


@pytest.mark.blender
def test_render_ir_pair_leaves_the_scene_as_found(executor, model, tmp_path):
    import bpy

    from blender_addon.ir import render_ir_pair

    d = wall_spec_dict(False)
    spec = SceneSpec.from_dict(d)
    small = get_depth_model("active-stereo", ir_scale=0.125, samples=1, pattern_dir=tmp_path)
    spec.ir = small.ir_spec(spec)
    spec.passes.append("ir")
    executor.clear()
    executor._build_camera(spec)
    executor._build_objects(spec)
    executor._build_world(spec)
    executor._build_lights(spec)
    sc = bpy.context.scene
    before = (sc.camera.name, sc.render.resolution_x, sc.render.resolution_y, sc.render.use_compositing,
              sc.view_settings.view_transform, sc.render.image_settings.color_mode, sc.cycles.samples,
              sorted(o.name for o in sc.objects), [o.data.energy for o in sc.objects if o.type == "LIGHT"])
    try:
        timings = render_ir_pair(spec.to_dict(), tmp_path)
        after = (sc.camera.name, sc.render.resolution_x, sc.render.resolution_y, sc.render.use_compositing,
                 sc.view_settings.view_transform, sc.render.image_settings.color_mode, sc.cycles.samples,
                 sorted(o.name for o in sc.objects), [o.data.energy for o in sc.objects if o.type == "LIGHT"])
    finally:
        executor.clear()
    assert after == before
    assert timings["render"] > 0 and timings["total"] >= timings["render"]
    from PIL import Image

    for side in ("ir_left", "ir_right"):
        with Image.open(tmp_path / f"{side}.png") as im:
            assert im.size == (160, 90) and im.mode.startswith("I")
            assert np.asarray(im).max() > 255       # 16-bit, not an 8-bit image in disguise


def test_missing_ir_pair_is_a_clear_error(model):
    spec = SceneSpec.from_dict(wall_spec_dict(False))
    frame = RawFrame(rgb=None, depth=np.ones((H, W), np.float32), instance=np.zeros((H, W), np.int32))
    with pytest.raises(InputError, match="needs the IR pair"):
        model.simulate(frame, spec, np.random.default_rng(0))


def test_subpixel_refinement_removes_sgbm_pixel_locking():
    """A dot image shifted by a known fractional disparity: SGBM alone is biased towards
    integers; the Gauss-Newton refinement recovers the shift."""
    import cv2

    from pipeline.sensors.pattern import dot_pattern
    from pipeline.sensors.profile import load_profile
    from pipeline.sensors.stereo import refine_subpixel, sgbm_disparity

    left = dot_pattern(320, 180, seed=3, dots_per_kilopixel=150, dot_sigma_px=0.9, background=0.05)
    true_d = 12.3
    xs, ys = np.meshgrid(np.arange(320, dtype=np.float32), np.arange(180, dtype=np.float32))
    right = cv2.remap(left, xs + np.float32(true_d), ys, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    L, R = (np.rint(np.clip(i, 0, 1) * 255).astype(np.uint8) for i in (left, right))
    sgbm = load_profile()["active_stereo"]["sgbm"]
    d0 = sgbm_disparity(L, R, sgbm, 32)
    inner = np.zeros_like(d0, dtype=bool)
    inner[20:-20, 60:-20] = True
    ok = inner & (d0 > 0)
    assert ok.sum() > 0.9 * inner.sum()
    d1 = refine_subpixel(L, R, d0, window=11, iterations=2)
    bias0, bias1 = abs(np.mean(d0[ok]) - true_d), abs(np.mean(d1[ok]) - true_d)
    assert bias0 > 0.05 and bias1 < 0.05 and bias1 < 0.5 * bias0   # measured: 0.11 → 0.02 px
    assert np.sqrt(np.mean((d1[ok] - true_d) ** 2)) < 0.1
