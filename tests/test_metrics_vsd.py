"""VSD against hand-derived values: a fronto-parallel plate whose pixel counts and depth
differences are known in closed form."""
import numpy as np
import pytest
import trimesh

from pipeline.metrics import VSD_TAUS, ModelRenderer, depth_to_distance, vsd, vsd_from_distances

K = np.array([[600.0, 0, 160], [0, 600, 120], [0, 0, 1]])
W, H = 320, 240
PLATE = trimesh.creation.box(extents=(100.0, 100.0, 10.0))  # mm, front face at z - 5 when facing the camera


def _pixels_covered(half_mm, z_mm, c):
    """Pixel centres u with |u - c| <= f * half / z (closed form for a fronto-parallel square)."""
    r = 600.0 * half_mm / z_mm
    return np.count_nonzero(np.abs(np.arange(W if c == 160 else H) - c) <= r)


def test_distance_image_of_a_plane():
    depth = np.full((H, W), 1000.0)
    d = depth_to_distance(depth, K)
    assert d[120, 160] == pytest.approx(1000.0)
    assert d[120, 160 + 60] == pytest.approx(1000.0 * np.sqrt(1 + 0.1**2))
    crop = depth_to_distance(depth[100:140, 150:200], K, roi=(150, 100, 200, 140))
    np.testing.assert_allclose(crop, d[100:140, 150:200])


def test_vsd_identity_far_and_depth_shift():
    R, t = np.eye(3), np.array([0.0, 0.0, 1000.0])
    rend = ModelRenderer(PLATE)
    depth_test = rend.depth(K, R, t, W, H)
    assert vsd(R, t, R, t, depth_test, K, rend, diameter=200.0) == pytest.approx(np.zeros(10))
    # an estimate that does not overlap at all: every pixel is in one mask only
    far = np.array([400.0, 0.0, 1000.0])
    assert vsd(R, far, R, t, depth_test, K, rend, diameter=200.0) == pytest.approx(np.ones(10))
    # 35 mm farther: hidden behind the test surface, yet counted visible where the GT is;
    # |D_e - D_g| is 35 mm x (1 .. 1.0013) on the overlap, so with diameter 200 mm the taus
    # 0.05 .. 0.15 (10 .. 30 mm) make every overlap pixel costly and 0.2 .. 0.5 none.
    shifted = t + [0.0, 0.0, 35.0]
    errs = vsd(R, shifted, R, t, depth_test, K, rend, diameter=200.0)
    n_gt = _pixels_covered(50, 995.0, 160) * _pixels_covered(50, 995.0, 120)
    n_est = _pixels_covered(50, 1030.0, 160) * _pixels_covered(50, 1030.0, 120)
    np.testing.assert_allclose(errs[:3], 1.0)
    np.testing.assert_allclose(errs[3:], (n_gt - n_est) / n_gt, atol=1e-12)
    # unnormalized taus are in mm
    errs_mm = vsd(R, shifted, R, t, depth_test, K, rend, taus=[20.0, 40.0], normalized_by_diameter=False)
    np.testing.assert_allclose(errs_mm, [1.0, (n_gt - n_est) / n_gt], atol=1e-12)


def test_vsd_occluded_gt_and_missing_depth():
    R, t = np.eye(3), np.array([0.0, 0.0, 1000.0])
    rend = ModelRenderer(PLATE)
    gt_depth = rend.depth(K, R, t, W, H)
    # an occluder covers the left half of the image 200 mm in front: the GT is visible only
    # on the right, an estimate covering exactly that part scores 0 wherever it matches
    test = gt_depth.copy()
    test[:, :160] = np.where(gt_depth[:, :160] > 0, 800.0, 0.0)
    d_t = depth_to_distance(test, K)
    d_g = depth_to_distance(gt_depth, K)
    only_right = d_g.copy()
    only_right[:, :160] = 0
    e = vsd_from_distances(d_t, only_right, d_g, 15.0, VSD_TAUS, 200.0)
    np.testing.assert_allclose(e, 0.0)
    # pixels without test depth count as visible (BOP19): the full GT is then expected
    test[:, :160] = 0.0
    e = vsd_from_distances(depth_to_distance(test, K), only_right, d_g, 15.0, VSD_TAUS, 200.0)
    left = np.count_nonzero(d_g[:, :160])
    np.testing.assert_allclose(e, left / np.count_nonzero(d_g), atol=1e-12)
    # nothing visible anywhere: error 1 at every tau (bop_toolkit's convention)
    z = np.zeros((H, W))
    np.testing.assert_allclose(vsd_from_distances(z, z, z, 15.0, VSD_TAUS, 200.0), 1.0)
