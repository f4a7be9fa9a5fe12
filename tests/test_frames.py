"""The pose convention: every named frame conversion checked against hand-derived values."""
import numpy as np
import pytest

from pipeline.core import frames
from pipeline.core.symmetry import axis_rotation


def random_rigid(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    R = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    return frames.make_transform(R, rng.normal(size=3))


def test_gltf_to_blender_axes_match_blenders_importer():
    # Blender (x, y, z) = (x_gltf, -z_gltf, y_gltf): glTF up (+y) is Blender up (+z),
    # glTF forward-facing +z is Blender -y.
    p = np.array([[1.0, 2.0, 3.0], [0.0, 1.0, 0.0]])
    np.testing.assert_allclose(frames.gltf_to_blender_points(p), [[1.0, -3.0, 2.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(frames.blender_to_gltf_points(frames.gltf_to_blender_points(p)), p)
    assert np.isclose(np.linalg.det(frames.GLTF_TO_BLENDER[:3, :3]), 1.0)


def test_transform_conversion_commutes_with_point_conversion():
    rng = np.random.default_rng(0)
    T = random_rigid(rng)
    pts = rng.normal(size=(20, 3))
    moved_then_converted = frames.gltf_to_blender_points(pts @ T[:3, :3].T + T[:3, 3])
    Tb = frames.gltf_to_blender_transform(T)
    converted_then_moved = frames.gltf_to_blender_points(pts) @ Tb[:3, :3].T + Tb[:3, 3]
    np.testing.assert_allclose(moved_then_converted, converted_then_moved, atol=1e-12)
    np.testing.assert_allclose(frames.blender_to_gltf_transform(Tb), T, atol=1e-12)


def test_look_at_puts_target_on_principal_point_with_world_up_pointing_up_in_image():
    K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
    T = frames.look_at_opencv(eye=[0.3, 0.8, 1.5], target=[0.0, 0.1, 0.0])
    R_cw = T[:3, :3].T
    def proj(p):
        pc = R_cw @ (np.asarray(p) - T[:3, 3])
        return frames.project_points(K, pc[None])[0], pc[2]
    uv, z = proj([0.0, 0.1, 0.0])
    np.testing.assert_allclose(uv, [320, 240], atol=1e-9)
    assert z > 0
    uv_up, _ = proj([0.0, 0.2, 0.0])  # a point above the target appears higher (smaller v)
    assert uv_up[1] < 240
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(T[:3, :3]), 1.0)


def test_look_at_straight_down_is_defined():
    T = frames.look_at_opencv(eye=[0, 2.0, 0], target=[0, 0, 0])
    assert np.all(np.isfinite(T))
    np.testing.assert_allclose(T[:3, 2], [0, -1, 0], atol=1e-12)


def test_opencv_camera_to_blender_camera_looks_along_minus_z():
    T = frames.look_at_opencv(eye=[0.0, 1.0, 2.0], target=[0.0, 0.0, 0.0])
    M = frames.opencv_camera_to_blender_matrix_world(T)
    # Blender camera looks along its local -z; in Blender world that must point at the
    # target converted to Blender axes.
    eye_b = frames.gltf_to_blender_points(np.array([[0.0, 1.0, 2.0]]))[0]
    view_dir = -M[:3, 2]
    to_target = -eye_b / np.linalg.norm(eye_b)
    np.testing.assert_allclose(view_dir, to_target, atol=1e-12)
    # Blender camera +y (image up) is opposite OpenCV +y (image down).
    np.testing.assert_allclose(M[:3, 1], -frames.GLTF_TO_BLENDER[:3, :3] @ T[:3, 1], atol=1e-12)
    np.testing.assert_allclose(frames.blender_matrix_world_to_opencv_camera(M), T, atol=1e-12)


def test_object_pose_in_camera_matches_direct_projection():
    rng = np.random.default_rng(1)
    T_wc, T_wo = random_rigid(rng), random_rigid(rng)
    R, t = frames.object_pose_in_camera(T_wc, T_wo)
    x_obj = rng.normal(size=(5, 3))
    x_world = x_obj @ T_wo[:3, :3].T + T_wo[:3, 3]
    x_cam_direct = (x_world - T_wc[:3, 3]) @ T_wc[:3, :3]
    np.testing.assert_allclose(x_obj @ R.T + t, x_cam_direct, atol=1e-12)


def test_bop_boundary_converts_metres_to_millimetres_and_back():
    R = axis_rotation("z", 0.3)
    R_flat, t_mm = frames.pose_to_bop(R, [0.1, -0.2, 1.5])
    assert t_mm == pytest.approx([100.0, -200.0, 1500.0])
    assert len(R_flat) == 9 and R_flat[1] == pytest.approx(R[0, 1])  # row-major
    R2, t2 = frames.pose_from_bop(R_flat, t_mm)
    np.testing.assert_allclose(R2, R)
    np.testing.assert_allclose(t2, [0.1, -0.2, 1.5])
    np.testing.assert_allclose(frames.canonical_points_to_bop_model([[0.05, 0, 0]]), [[50.0, 0, 0]])
    np.testing.assert_allclose(frames.bop_model_points_to_canonical([[50.0, 0, 0]]), [[0.05, 0, 0]])


def test_invert_transform_batched():
    rng = np.random.default_rng(2)
    Ts = np.stack([random_rigid(rng) for _ in range(4)])
    inv = frames.invert_transform(Ts)
    for T, Ti in zip(Ts, inv):
        np.testing.assert_allclose(T @ Ti, np.eye(4), atol=1e-12)


def test_similarities_and_the_source_to_canonical_conversion():
    R = axis_rotation("y", 0.8) @ axis_rotation("x", -0.3)
    T = frames.make_similarity(R, 0.001, [0.1, -0.2, 0.05])  # a model stored in mm, rotated, offset
    assert frames.similarity_scale(T) == pytest.approx(0.001)
    np.testing.assert_allclose(frames.invert_similarity(T) @ T, np.eye(4), atol=1e-12)
    src = np.array([[100.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # mm
    canon = frames.source_to_canonical_points(src, T)
    np.testing.assert_allclose(canon[1], [0.1, -0.2, 0.05])
    assert np.linalg.norm(canon[0] - canon[1]) == pytest.approx(0.1)  # 100 mm = 0.1 m
    np.testing.assert_allclose(frames.canonical_to_source_points(canon, T), src, atol=1e-9)
    np.testing.assert_allclose(frames.make_similarity(t=[1, 2, 3])[:3, 3], [1, 2, 3])
