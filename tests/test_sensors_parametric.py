"""Parametric D415 model: noise against the stereo formula, range limits, occlusion
shadows on the side geometry predicts, determinism; profile and pattern checks."""
import copy

import numpy as np
import pytest

from pipeline.core.errors import InputError
from pipeline.core.frames import look_at_opencv
from pipeline.geometry.spec_geometry import raycast_scene_for_spec
from pipeline.scene.raw_frame import RawFrame
from pipeline.scene.scene_spec import SceneSpec
from pipeline.sensors import get_depth_model
from pipeline.sensors.pattern import dot_pattern, pattern_from_profile
from pipeline.sensors.profile import DEFAULT_PROFILE, load_profile
from pipeline.sensors.stereo import register_depth

W, H, F = 640, 480, 640.0  # inside the D415 IR field of view (41° vertical vs 42.7°)
K = [[F, 0.0, 319.5], [0.0, F, 239.5], [0.0, 0.0, 1.0]]


def wall_spec(wall_z: float, box_z: "float | None" = None, box_size: float = 0.1) -> SceneSpec:
    """Camera at the world origin looking along -z; a wall facing it at distance
    ``wall_z``; optionally a cube whose front face is at ``box_z``, centred on the axis."""
    objects = [{
        "instance_id": 1, "role": "distractor", "source": "primitive", "shape": "box",
        "size": [6.0, 6.0, 0.02],
        "T_world_object": np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, -wall_z - 0.01], [0, 0, 0, 1.0]]).tolist(),
    }]
    if box_z is not None:
        objects.append({
            "instance_id": 2, "role": "target", "source": "primitive", "shape": "box",
            "size": [box_size] * 3,
            "T_world_object": np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, -box_z - box_size / 2], [0, 0, 0, 1.0]]).tolist(),
        })
    return SceneSpec.from_dict({
        "spec_version": 1,
        "frame": {"split": "test", "scene_id": 1, "im_id": 0},
        "camera": {"K": K, "width": W, "height": H,
                   "T_world_cam": look_at_opencv((0, 0, 0), (0, 0, -1)).tolist()},
        "objects": objects,
        "lights": [],
    })


def gt_frame(spec: SceneSpec) -> RawFrame:
    res = raycast_scene_for_spec(spec).render(spec.camera.K, spec.camera.T_world_cam, W, H)
    return RawFrame(rgb=None, depth=res.depth.astype(np.float32), instance=res.instance)


def fine_profile(**parametric):
    """D415 with 0.1 mm output (BOP's depth_scale) so the 1 mm rounding does not mask
    the disparity noise at 0.5 m; other parametric options overridable."""
    data = copy.deepcopy(load_profile().data)
    data["depth"]["unit_m"] = 0.0001
    data["parametric"].update(parametric)
    return data


@pytest.mark.parametrize("z", [0.5, 1.0, 2.0])
def test_noise_matches_stereo_formula(z):
    spec = wall_spec(z)
    frame = gt_frame(spec)
    model = get_depth_model("parametric", fine_profile())
    meas = model.simulate(frame, spec, np.random.default_rng(0))
    valid = meas > 0
    assert valid.mean() > 0.99
    err = meas[valid].astype(np.float64) - frame.depth[valid]
    p = model.profile
    sigma_formula = z ** 2 * 0.08 / (p.fx_ir * p.baseline_m)
    rms = np.sqrt(np.mean(err ** 2))
    assert abs(rms / sigma_formula - 1.0) < 0.15, (rms, sigma_formula)
    assert abs(err.mean()) < 0.05 * sigma_formula


def test_default_output_is_whole_millimetres_and_noise_grows_with_distance():
    model = get_depth_model("parametric")
    rms = []
    for z in (1.0, 2.0):
        spec = wall_spec(z)
        frame = gt_frame(spec)
        meas = model.simulate(frame, spec, np.random.default_rng(1))
        v = meas[meas > 0].astype(np.float64)
        assert np.allclose(v * 1000.0, np.rint(v * 1000.0), atol=1e-3)
        # the 1 mm rounding adds unit²/12 to the variance (Sheppard)
        expected = np.hypot(z ** 2 * 0.08 / (920.0 * 0.055), 0.001 / np.sqrt(12))
        rms.append(np.sqrt(np.mean((v - z) ** 2)))
        assert abs(rms[-1] / expected - 1.0) < 0.15
    assert rms[1] / rms[0] == pytest.approx(4.0, rel=0.15)  # σ_z ∝ z²


@pytest.mark.parametrize("z", [0.6, 1.5])
def test_band_without_depth_where_the_right_camera_cannot_see(z):
    """With the D415's own RGB intrinsics (at 1/3 size) the depth registered to RGB has no
    values on the left, up to where the right IR image begins, and none on the far right,
    beyond the left IR image — as aligned D415 depth does."""
    p = load_profile()
    Krgb = p.K_rgb(1 / 3)
    w, h = p.rgb_size(1 / 3)
    spec = wall_spec(z)
    spec.camera.K, spec.camera.width, spec.camera.height = Krgb.tolist(), w, h
    res = raycast_scene_for_spec(spec).render(Krgb, spec.camera.T_world_cam, w, h)
    frame = RawFrame(rgb=None, depth=res.depth.astype(np.float32), instance=res.instance)
    valid = get_depth_model("parametric").simulate(frame, spec, np.random.default_rng(0)) > 0
    Kir, t_rgb = p.K_ir(), p.T_left_rgb[0, 3]
    # x (left IR frame) of the right image's first column and the left image's last one, at z
    x_right_edge = p.baseline_m + z * (-0.5 - Kir[0, 2]) / Kir[0, 0]
    x_left_edge = z * (p["ir"]["width"] - 0.5 - Kir[0, 2]) / Kir[0, 0]
    u_first = Krgb[0, 2] + Krgb[0, 0] * (x_right_edge - t_rgb) / z
    u_last = Krgb[0, 2] + Krgb[0, 0] * (x_left_edge - t_rgb) / z
    cols = np.arange(w)
    assert 5 < u_first < 60 and u_last < w - 2
    assert not valid[:, cols < u_first - 1].any()
    assert not valid[:, cols > u_last + 1].any()
    assert valid[:, (cols > u_first + 1) & (cols < u_last - 1)].mean() > 0.99


def test_range_limits():
    model = get_depth_model("parametric", fine_profile())
    assert model.profile.min_depth_m == pytest.approx(920 * 0.055 / 128)  # 0.395 m
    for z, want_valid in ((0.35, False), (0.45, True)):
        spec = wall_spec(z)
        meas = model.simulate(gt_frame(spec), spec, np.random.default_rng(2))
        assert (meas > 0).mean() == (pytest.approx(1.0, abs=0.01) if want_valid else 0.0)
    far = copy.deepcopy(model.profile.data)
    far["depth"]["max_depth_m"] = 1.5
    spec = wall_spec(2.0)
    assert not np.any(get_depth_model("parametric", far).simulate(gt_frame(spec), spec, np.random.default_rng(0)))


def test_occlusion_shadows_on_predicted_sides():
    z_box, z_wall, half = 0.75, 1.0, 0.05
    spec = wall_spec(z_wall, box_z=z_box, box_size=2 * half)
    frame = gt_frame(spec)
    model = get_depth_model("parametric")
    meas = model.simulate(frame, spec, np.random.default_rng(3))
    p = model.profile
    b_right = p.baseline_m - p.T_left_rgb[0, 3]          # right IR: 40 mm right of the RGB camera
    b_left = p.T_left_rgb[0, 3]                          # left IR: 15 mm left of it
    cx = K[0][2]
    u_left_edge = cx - F * half / z_box                  # box's left edge in the image
    u_right_edge = cx + F * half / z_box
    w_right = F * b_right * (1 / z_box - 1 / z_wall)     # ≈ 8 px: hidden from the right IR camera
    w_left = F * b_left * (1 / z_box - 1 / z_wall)       # ≈ 3 px: hidden from the left IR camera
    rows = slice(int(240 - 0.6 * F * half / z_box), int(240 + 0.6 * F * half / z_box))
    invalid = meas[rows] == 0
    cols = np.arange(W)

    left_band = (cols > u_left_edge - w_right + 1) & (cols < u_left_edge - 1)
    right_band = (cols > u_right_edge + 1) & (cols < u_right_edge + w_left - 1)
    assert left_band.sum() >= 5 and right_band.sum() >= 1
    assert invalid[:, left_band].mean() == 1.0
    assert invalid[:, right_band].mean() == 1.0
    # The shadow is on the predicted side only: its width there matches the formula.
    row_invalid_left = invalid[:, (cols > u_left_edge - 20) & (cols < u_left_edge)].sum(axis=1)
    assert np.median(row_invalid_left) == pytest.approx(w_right, abs=1.5)
    # Flat visible surfaces keep their depth.
    box_inside = (cols > u_left_edge + 3) & (cols < u_right_edge - 3)
    wall_far = (cols < u_left_edge - w_right - 3) | (cols > u_right_edge + w_left + 3)
    assert invalid[:, box_inside].mean() == 0.0
    assert invalid[:, wall_far].mean() < 0.001
    # Ray-cast shadows agree with the analytic band everywhere on these rows.
    shadow = model.shadow_mask(frame.depth, spec)[rows]
    assert shadow[:, left_band].all() and not shadow[:, box_inside].any()


def test_shadow_prefilter_agrees_with_exhaustive_ray_casting():
    from spec_fixtures import make_spec

    spec = SceneSpec.from_dict(make_spec(width=320, height=240, fx=300.0, fy=300.0, cx=159.5, cy=119.5))
    c = spec.camera
    depth = raycast_scene_for_spec(spec).render(c.K, c.T_world_cam, c.width, c.height).depth
    model = get_depth_model("parametric")
    fast = model.shadow_mask(depth, spec)
    exact = model.shadow_mask(depth, spec, exhaustive=True)
    assert exact.sum() > 200                      # the tabletop has real shadows
    assert not np.any(fast & ~exact)              # the rays decide: no false shadows
    assert (fast & exact).sum() >= 0.99 * exact.sum()


def test_edge_effects_stay_at_edges_and_shadows_can_be_off():
    spec = wall_spec(1.0, box_z=0.75)
    frame = gt_frame(spec)
    opts = dict(edge_fattening_px=1.0, flying_pixel_fraction=0.0)
    model = get_depth_model("parametric", fine_profile(**opts), shadows=False)
    meas = model.simulate(frame, spec, np.random.default_rng(4))
    # Fattening 1 px: the wall pixels right of the box take the box's depth (≈ 0.75 m).
    u_right = int(np.floor(319.5 + F * 0.05 / 0.75))
    assert np.all(np.abs(meas[230:250, u_right + 1] - 0.75) < 0.01)
    assert np.all(np.abs(meas[230:250, u_right + 3] - 1.0) < 0.02)


def test_deterministic_given_seed():
    spec = wall_spec(1.0, box_z=0.7)
    frame = gt_frame(spec)
    depth_before, instance_before = frame.depth.copy(), frame.instance.copy()
    model = get_depth_model("parametric")
    a = model.simulate(frame, spec, np.random.default_rng(7))
    b = model.simulate(frame, spec, np.random.default_rng(7))
    c = model.simulate(frame, spec, np.random.default_rng(8))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    # Ground truth (what masks and visibility come from) is never touched.
    assert np.array_equal(frame.depth, depth_before) and np.array_equal(frame.instance, instance_before)
    ideal = get_depth_model("ideal").simulate(frame, spec, np.random.default_rng(0))
    both = (a > 0) & (ideal > 0)
    assert both.mean() > 0.95 and np.median(np.abs(a[both] - ideal[both])) < 0.005


def test_grazing_surfaces_are_invalid():
    spec = wall_spec(1.0)
    # Tilt the wall 70° about the vertical axis: rays across the image meet it at
    # 42°..98° from its normal, so part of it lies beyond the 80° threshold.
    a = np.deg2rad(70.0)
    T = np.array(spec.objects[0].T_world_object)
    T[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
    spec.objects[0].T_world_object = T.tolist()
    frame = gt_frame(spec)
    meas = get_depth_model("parametric").simulate(frame, spec, np.random.default_rng(0))
    n_cam = np.array([np.sin(a), 0.0, -np.cos(a)])             # OpenCV camera = world with y, z flipped
    vv, uu = np.mgrid[0:H, 0:W]
    rays = np.stack([(uu - K[0][2]) / F, (vv - K[1][2]) / F, np.ones((H, W))], axis=-1)
    angle = np.degrees(np.arccos(np.abs(rays @ n_cam) / np.linalg.norm(rays, axis=-1)))
    seen = frame.depth > 0
    steep, mild = seen & (angle > 81.0), seen & (angle < 79.0)
    assert steep.sum() > 5000 and mild.sum() > 5000
    assert (meas[steep] > 0).mean() < 0.01
    assert (meas[mild] > 0).mean() > 0.99
    # the normals from the depth map are the wall's
    from pipeline.sensors.parametric import incidence_cos

    cos = incidence_cos(frame.depth, K)
    inner = seen & (angle < 88.0)
    inner[:, :2] = inner[:, -2:] = False
    assert np.abs(np.degrees(np.arccos(np.clip(cos[inner], 0, 1))) - angle[inner]).max() < 0.5


def test_registration_moves_depth_by_the_baseline_parallax():
    z = np.zeros((60, 80), np.float32)
    z[20:40, 30:50] = 0.5
    Ks = np.array([[100.0, 0, 39.5], [0, 100.0, 29.5], [0, 0, 1]])
    T = np.eye(4)
    T[0, 3] = -0.01                       # destination camera 1 cm to the right
    out = register_depth(z, Ks, Ks, T, 80, 60)
    cols = np.nonzero(out[30] > 0)[0]     # shift = f·b/z = 2 px to the left
    assert cols.min() == 28 and cols.max() == 47
    assert np.allclose(out[out > 0], 0.5)
    Kh = Ks.copy()
    Kh[:2] *= 2
    Kh[:2, 2] = [79.5, 59.5]
    up = register_depth(z, Ks, Kh, np.eye(4), 160, 120)   # double resolution: no gaps
    assert np.all(up[41:79, 61:99] == np.float32(0.5))


def test_profile_validation_names_file_and_field(tmp_path):
    p = load_profile()
    assert p.name.startswith("Intel RealSense D415")
    assert p.K_rgb()[0, 0] == 1380 and p.ir_size() == (1280, 720) and p.ir_size(0.5) == (640, 360)
    assert p.T_left_right[0, 3] == pytest.approx(0.055)
    bad = DEFAULT_PROFILE.read_text().replace("baseline_m: 0.055", "baseline_m: -1")
    path = tmp_path / "bad.yaml"
    path.write_text(bad)
    with pytest.raises(InputError, match=r"bad\.yaml: .*ir\.baseline_m"):
        load_profile(path)
    path.write_text("schema_version: 1\nrgb: [1, 2\n")
    with pytest.raises(InputError, match=r"bad\.yaml: invalid YAML at line"):
        load_profile(path)
    with pytest.raises(InputError, match="not found"):
        load_profile(tmp_path / "none.yaml")
    with pytest.raises(InputError, match="unknown depth model"):
        get_depth_model("lidar")


def test_pattern_is_deterministic_with_the_asked_density():
    a = dot_pattern(320, 180, seed=1, dots_per_kilopixel=60, dot_sigma_px=0.8)
    b = dot_pattern(320, 180, seed=1, dots_per_kilopixel=60, dot_sigma_px=0.8)
    c = dot_pattern(320, 180, seed=2, dots_per_kilopixel=60, dot_sigma_px=0.8)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    import cv2

    peaks = (a == cv2.dilate(a, np.ones((3, 3), np.uint8))) & (a > 0.5)
    assert peaks.sum() == pytest.approx(320 * 180 * 0.06, rel=0.2)   # overlaps merge a few
    full = pattern_from_profile(load_profile())
    assert full.shape == (720, 1280) and full.min() >= 0.0 and full.max() <= 1.0


def test_one_sided_gradient_picks_the_smaller_side_with_replicated_borders():
    from pipeline.sensors.parametric import one_sided_gradient

    rng = np.random.default_rng(4)
    for shape in [(37, 53), (2, 9), (1, 6)]:
        z = rng.uniform(0.3, 2.0, shape).astype(np.float32)
        z[rng.random(shape) < 0.2] = 0.0
        for axis in (0, 1):
            zp = np.concatenate([np.take(z, [0], axis), z, np.take(z, [-1], axis)], axis=axis)
            n = z.shape[axis]
            fwd = np.take(zp, np.arange(2, n + 2), axis) - z
            bwd = z - np.take(zp, np.arange(0, n), axis)
            expect = np.where(np.abs(fwd) <= np.abs(bwd), fwd, bwd)
            np.testing.assert_array_equal(one_sided_gradient(z, axis), expect)


def test_in_view_test_of_a_rotated_shifted_view_matches_projection():
    from pipeline.sensors.parametric import ParametricStereoDepth

    rng = np.random.default_rng(6)
    P = np.stack([rng.uniform(-1, 1, 20000), rng.uniform(-0.6, 0.6, 20000), rng.uniform(-0.1, 2.0, 20000)]).astype(np.float32)
    Kx = np.array([[880.0, 0, 630.0], [0, 880.0, 350.0], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = np.array([[np.cos(0.1), 0, np.sin(0.1)], [0, 1, 0], [-np.sin(0.1), 0, np.cos(0.1)]])
    T[:3, 3] = [0.03, 0.01, -0.02]
    shift = np.eye(4)
    shift[0, 3] = 0.055
    views = [(np.eye(4), Kx, (1200, 700), True), (shift, Kx, (1200, 700), False), (T, Kx, (1200, 700), True)]
    ok = np.ones(P.shape[1], bool)
    ParametricStereoDepth._and_in_views(ok, P, views)
    expect = np.ones(P.shape[1], bool)
    margin = np.zeros(P.shape[1], bool)  # points within 1e-3 px of an edge: rounding decides
    P64 = P.astype(np.float64)
    for T_left_x, K_x, (w, h), rows in views:
        Q = np.linalg.inv(T_left_x)[:3, :3] @ P64 + np.linalg.inv(T_left_x)[:3, 3:4]
        u = K_x[0, 0] * Q[0] / Q[2] + K_x[0, 2]
        v = K_x[1, 1] * Q[1] / Q[2] + K_x[1, 2]
        inside = (Q[2] > 1e-6) & (u >= -0.5) & (u < w - 0.5)
        edges = [np.abs(u + 0.5), np.abs(u - w + 0.5)]
        if rows:
            inside &= (v >= -0.5) & (v < h - 0.5)
            edges += [np.abs(v + 0.5), np.abs(v - h + 0.5)]
        expect &= inside
        margin |= np.min(edges, axis=0) < 1e-3
    assert 0.2 < expect.mean() < 0.8
    np.testing.assert_array_equal(ok[~margin], expect[~margin])


def comb_spec(n_bars: int = 10) -> SceneSpec:
    """320x240: a wall at 1.2 m behind ``n_bars`` thin bars (2-6 px wide; boxes and
    cylinders, tilted, at 0.45-0.66 m), all inside the image, over a floor that reaches
    behind the camera: many thin occlusion shadows for every centre."""
    from pipeline.core.frames import make_transform
    from pipeline.core.symmetry import axis_rotation

    d = wall_spec(1.2).to_dict()
    w, h, f = 320, 240, 300.0
    d["camera"].update(K=[[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]], width=w, height=h)
    d["objects"].append({"instance_id": 2, "role": "distractor", "source": "primitive", "shape": "box",
                         "size": [2.0, 0.02, 3.0], "T_world_object": make_transform(np.eye(3), [0, -0.2, -0.5]).tolist()})
    for i in range(n_bars):
        x = -0.2 + 0.4 * i / (n_bars - 1)
        R = axis_rotation([0.3, 0.2, 1.0], 0.15 * (i % 5 - 2))
        d["objects"].append({"instance_id": 10 + i, "role": "occluder", "source": "primitive",
                             "shape": "cylinder" if i % 3 == 0 else "box", "size": [0.004 + 0.003 * (i % 3), 0.18, 0.006],
                             "T_world_object": make_transform(R, [x, 0.02 * (i % 4), -0.45 - 0.07 * (i % 4)]).tolist()})
    return SceneSpec.from_dict(d)


def test_shadow_pretests_miss_nothing_on_thin_shadows():
    """Image-space candidates and the box test drop no ray that hits: with every
    occluder in view the shadows equal those of one ray per surface pixel and centre."""
    spec = comb_spec()
    c = spec.camera
    depth = raycast_scene_for_spec(spec).render(c.K, c.T_world_cam, c.width, c.height).depth.astype(np.float32)
    model = get_depth_model("parametric")
    exact = model.shadow_mask(depth, spec, exhaustive=True)
    fast = model.shadow_mask(depth, spec)
    assert exact.sum() > 5000 and (depth > 0).all()     # thin shadows on a wall and a floor
    np.testing.assert_array_equal(fast, exact)
    where = np.zeros_like(exact)
    where[:, ::3] = True                                # only these pixels are asked for
    np.testing.assert_array_equal(model.shadow_mask(depth, spec, where=where), exact & where)


def test_box_pretest_is_exact_for_every_ray():
    """The box test alone, on every surface pixel, both ways of pairing rays and parts
    (all rays against all parts; a grid of landing points for the narrow parts): the rays
    it skips are unblocked, and it skips about half of them; the floor reaches behind the
    camera (no projection from the centres)."""
    from pipeline.core.frames import invert_transform
    from pipeline.sensors.shadows import ShadowCaster

    spec = comb_spec()
    c = spec.camera
    scene = raycast_scene_for_spec(spec)
    depth = scene.render(c.K, c.T_world_cam, c.width, c.height).depth
    rows, cols = np.nonzero(depth > 0)
    z = depth[rows, cols]
    p = load_profile()
    reference = ShadowCaster(scene, c.K, c.T_world_cam, depth.shape, prefilter=False)
    for dense_limit in (0, 10**9):
        caster = ShadowCaster(scene, c.K, c.T_world_cam, depth.shape, min_rays=0)
        caster.DENSE_LIMIT = dense_limit
        for T_left_x in (np.eye(4), p.T_left_right, p.T_left_projector):
            T = invert_transform(p.T_left_rgb) @ T_left_x
            hidden = reference.hidden(T, rows, cols, z)
            cast = caster.cast_mask(T, rows, cols, z)
            assert hidden.sum() > 2000
            assert not np.any(hidden & ~cast)           # every blocked ray is cast
            assert cast.mean() < 0.6                    # and ~half the free ones are not (~5 % hit)
            np.testing.assert_array_equal(caster.hidden(T, rows, cols, z), hidden)


def test_new_geometry_is_never_served_from_the_scene_cache():
    spec = wall_spec(1.0, box_z=0.75)
    moved = wall_spec(1.0, box_z=0.75)
    moved.objects[1].T_world_object[0][3] = 0.08       # the box 8 cm to the right
    model = get_depth_model("parametric")
    a = model.shadow_mask(gt_frame(spec).depth, spec)
    b = model.shadow_mask(gt_frame(moved).depth, moved)
    assert not np.array_equal(a, b)
    np.testing.assert_array_equal(b, get_depth_model("parametric").shadow_mask(gt_frame(moved).depth, moved))
    recoloured = wall_spec(1.0, box_z=0.75)
    recoloured.objects[1].material.params = {"base_color": [1, 0, 0]}
    from pipeline.sensors.parametric import geometry_key

    assert geometry_key(recoloured) == geometry_key(spec) != geometry_key(moved)
