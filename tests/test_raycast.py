"""Ray casting against analytic geometry: depth of planes and boxes, silhouettes, ROI."""
import numpy as np
import trimesh

from pipeline.core.frames import look_at_opencv, make_transform
from pipeline.core.symmetry import axis_rotation
from pipeline.geometry.raycast import RaycastScene, projected_bbox, render_model_depth

K = np.array([[500.0, 0, 79.5], [0, 450.0, 59.5], [0, 0, 1]])  # fx != fy, centre between pixels
W, H = 160, 120


def test_tilted_plane_depth_matches_analytic_planar_z():
    plane = trimesh.creation.box(extents=(4.0, 4.0, 0.001))
    T_plane = make_transform(axis_rotation("y", 0.4), [0, 0, 2.0])  # tilted about y, 2 m ahead
    scene = RaycastScene([plane], [T_plane])
    res = scene.render(K, np.eye(4), W, H)
    # Front face of the plane: n . x = d with n the plane normal, x = z * K^-1 [u v 1].
    n = T_plane[:3, :3] @ np.array([0, 0, 1.0])
    d = n @ (T_plane[:3, 3] - n * 0.0005)
    vv, uu = np.mgrid[0:H, 0:W]
    rays = np.stack([(uu - K[0, 2]) / K[0, 0], (vv - K[1, 2]) / K[1, 1], np.ones_like(uu, float)], -1)
    z_true = d / (rays @ n)
    assert np.all(res.instance == 1)
    np.testing.assert_allclose(res.depth, z_true, atol=1e-6)


def test_box_silhouette_area_and_ids_and_occlusion_order():
    near = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    far = trimesh.creation.box(extents=(0.5, 0.5, 0.1))
    scene = RaycastScene([near, far], [make_transform(np.eye(3), [0, 0, 1.0]), make_transform(np.eye(3), [0, 0, 2.0])], ids=[7, 3])
    res = scene.render(K, np.eye(4), W, H)
    # Near box front face at z = 0.9: its silhouette spans 0.2 m * f / 0.9 pixels.
    px_near = (res.instance == 7).sum()
    expected = (0.2 * 500 / 0.9) * (0.2 * 450 / 0.9)
    assert abs(px_near - expected) / expected < 0.05
    assert np.allclose(res.depth[res.instance == 7], 0.9)
    assert np.allclose(res.depth[res.instance == 3], 1.95)
    assert set(np.unique(res.instance)) == {0, 3, 7}


def test_render_model_depth_and_roi_agree_with_full_frame():
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    R, t = axis_rotation("x", 0.2), np.array([0.05, -0.02, 0.8])
    full = render_model_depth(mesh, K, R, t, W, H)
    roi = projected_bbox(K, R, t, mesh.vertices, W, H)
    part = render_model_depth(mesh, K, R, t, W, H, roi=roi)
    np.testing.assert_array_equal(full, part)  # the ROI contains the whole silhouette
    assert full.max() > 0 and np.isclose(full[full > 0].min(), 0.7, atol=2e-3)


def test_camera_pose_is_respected():
    box = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    scene = RaycastScene([box])
    T = look_at_opencv([0.0, 0.0, 1.0], [0.0, 0.0, 0.0])
    res = scene.render(K, T, W, H)
    assert np.isclose(res.depth[59, 79], 0.9) and res.instance[59, 79] == 1
